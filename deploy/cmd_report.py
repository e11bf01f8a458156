"""`smartswarm report DIR`: PNG figures and a Markdown report of a sweep's out dir."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from deploy.cli import UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "report", help="figures (PNG) and a Markdown report of a sweep",
        description="Draw trajectories per shape, time per state and distortion per "
        "configuration, CP propagation time vs workers, and write DIR/report.md.")
    p.add_argument("dir", help="a sweep's out dir (and/or one holding cpprop.csv)")
    p.add_argument("--cp", help="CP propagation table (default DIR/cpprop.csv)")
    p.add_argument("--title", help="the report's title (default: from DIR's name)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    # Imported here, not at module level: every `smartswarm` command imports this module to
    # register its parser, and pandas + matplotlib cost seconds of start-up.
    from deploy.experiments.report import ReportError, write_report

    out = Path(args.dir)
    if not out.is_dir():
        raise UsageError(f"DIR: {out} is not a directory")
    cp = Path(args.cp) if args.cp else None
    if cp is not None and not cp.is_file():
        raise UsageError(f"--cp: {cp} is not a file")
    try:
        path = write_report(out, cp, args.title)
    except ReportError as exc:
        raise UsageError(str(exc)) from None
    print(f"report: {path}", file=sys.stderr)
    return 0
