"""Benchmarks and diagnostics of the runtime (bench/README.md): ``smartswarm bench`` and the
``python -m bench.<module>`` tools."""
from __future__ import annotations

import argparse


def at_least(ap: argparse.ArgumentParser, args: argparse.Namespace,
             checks: tuple[tuple[str, str, int], ...]) -> None:
    """Exit with a usage error naming the flag unless every ``(attribute, label, low)`` of
    ``checks`` is an integer >= low in ``args``."""
    for name, label, low in checks:
        if getattr(args, name) < low:
            ap.error(f"{label} must be an integer >= {low}")
