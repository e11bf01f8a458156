"""`smartswarm export DIR --mcap FILE`: a recording as MCAP with Foxglove schemas.

Poses as ``foxglove.PosesInFrame`` and a ``foxglove.SceneUpdate`` per recorded frame, each
robot's status changes as JSON messages, events as ``foxglove.Log`` (topics:
``deploy.viewer.mcapexport``). Times are simulated seconds since the run's start.
"""
from __future__ import annotations

import argparse
import os
import sys

from deploy.cli import UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("export", help="export a recording (MCAP for Foxglove)",
                              description="Write a recording as MCAP with Foxglove schemas: "
                              "poses (PosesInFrame, SceneUpdate), per-robot status (JSON), events "
                              "(Log). Log times: simulated seconds since the run's start.")
    p.add_argument("dir", help="a run's out dir (trajectory.csv, events.jsonl, ...)")
    p.add_argument("--mcap", required=True, metavar="FILE", help="the MCAP file to write")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    if not os.path.isfile(os.path.join(args.dir, "trajectory.csv")):
        raise UsageError(f"DIR: {args.dir} holds no trajectory.csv (a run's out dir is expected)")
    if not args.mcap.endswith(".mcap"):
        raise UsageError(f"--mcap: {args.mcap!r}; accepted: a file name ending in .mcap")
    try:
        from deploy.viewer.mcapexport import export
    except ModuleNotFoundError as exc:
        raise UsageError(f"export needs {exc.name}: pip install 'smartswarm[view]'") from None
    from world.metrics import RecordingError

    try:
        counts = export(args.dir, args.mcap)
    except RecordingError as exc:
        raise UsageError(f"DIR: {exc}") from None
    total = sum(counts.values())
    print(f"mcap: {args.mcap} ({total} messages on {len(counts)} topics)", file=sys.stderr)
    return 0
