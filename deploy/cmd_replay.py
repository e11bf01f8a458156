"""`smartswarm replay DIR`: an animation (GIF or MP4) of a recorded run."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from deploy.cli import UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "replay", help="animate a recorded run (GIF or MP4)",
        description="Animate a run's recording: workers and guides coloured by role and state.")
    p.add_argument("dir", help="a run's out dir (trajectory.csv, events.jsonl, ...)")
    p.add_argument("--out", help="output file, .gif or .mp4 (default DIR/replay.gif)")
    p.add_argument("--fps", type=int, default=10, help="frames per second (default 10)")
    p.add_argument("--max-frames", type=int, default=300,
                   help="subsample the recorded steps to at most this many frames (default 300)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from deploy.experiments.replay import ReplayError, render  # not at registration (start-up)
    from world.metrics import RecordingError

    run_dir = Path(args.dir)
    if not (run_dir / "trajectory.csv").is_file():
        raise UsageError(f"DIR: {run_dir} holds no trajectory.csv (a run's out dir is expected)")
    out = Path(args.out) if args.out else run_dir / "replay.gif"
    try:
        path = render(run_dir, out, fps=args.fps, max_frames=args.max_frames)
    except (ReplayError, RecordingError) as exc:
        raise UsageError(str(exc)) from None
    print(f"replay: {path}", file=sys.stderr)
    return 0
