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


# the WORKERS and GUIDES of a swarm_parser, for at_least
SWARM = (("workers", "WORKERS", 1), ("guides", "GUIDES", 1))


def swarm_parser(module: str, doc: str) -> argparse.ArgumentParser:
    """The parser of ``python -m bench.<module>``, a tool run on the bench's clover of WORKERS
    workers and GUIDES guides (check them with ``at_least(ap, args, SWARM + ...)``)."""
    ap = argparse.ArgumentParser(prog=f"python -m bench.{module}", description=doc.split("\n")[0])
    ap.add_argument("workers", type=int, help="workers (>= 1)")
    ap.add_argument("guides", type=int, help="guides (>= 1)")
    return ap
