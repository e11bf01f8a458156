"""`smartswarm reproduce DIR ...`: rerun recorded runs with this code and compare trajectories."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from deploy.cli import UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "reproduce", help="rerun recorded runs and compare their trajectories byte for byte",
        description="Rerun each recorded lockstep run (a run's out dir, or every finished run "
        "of a sweep dir) in this process from its config.json, with the code installed now, "
        "and compare trajectory.csv row by row with the recording. Exit 0 when every run is "
        "identical, 1 when one differs (the first differing row is printed), 2 on bad input. "
        "Identical trajectories are expected on the machine and library versions that recorded "
        "them.")
    p.add_argument("dirs", nargs="+", metavar="DIR", help="a run's out dir or a sweep dir")
    p.add_argument("--until", type=float, metavar="S",
                   help="rerun and compare only the simulated seconds before S (> 0): a quick "
                   "check of a long run")
    p.add_argument("--only", action="append", default=[], metavar="FIELD=V1,V2",
                   help="of a sweep dir, only the runs whose parameter FIELD (run.json) is one "
                   "of the values, e.g. mission=clover-50 (repeatable)")
    p.set_defaults(func=main)


def _params(run_dir: Path) -> dict:
    import json

    try:
        data = json.loads((run_dir / "run.json").read_text())
    except (OSError, ValueError):
        return {}
    return data.get("params", {}) if isinstance(data, dict) else {}


def main(args: argparse.Namespace) -> int:
    from deploy.experiments.reproduce import ReproduceError, reproduce, run_dirs

    if args.until is not None and not args.until > 0:
        raise UsageError(f"--until: {args.until:g}; accepted: seconds > 0")
    from deploy.cmd_sweep import matching

    try:
        dirs = run_dirs([Path(d) for d in args.dirs])
    except ReproduceError as exc:
        raise UsageError(str(exc)) from None
    if args.only:
        dirs = [dirs[i] for i in matching([_params(d) for d in dirs], args.only)]
    differ = 0
    for k, d in enumerate(dirs, 1):
        t0 = time.perf_counter()
        head = f"[{k}/{len(dirs)}] {d.name}:"

        def progress(now: float, end: float, head: str = head) -> None:
            print(f"{head} rerun at {now:.0f} s of at most {end:g} s", file=sys.stderr, flush=True)

        try:
            r = reproduce(d, args.until, progress=progress)
        except ReproduceError as exc:
            raise UsageError(str(exc)) from None
        wall = time.perf_counter() - t0
        if r.identical:
            print(f"{head} identical, {r.rows} rows to {r.time:g} s ({wall:.0f} s wall); "
                  f"recorded with code {r.recorded_code}, now {r.code}", flush=True)
        else:
            differ += 1
            print(f"{head} DIFFERS at row {r.row} (after {r.rows} identical rows to "
                  f"{r.time:g} s); recorded with code {r.recorded_code}, now {r.code}\n"
                  f"  recorded: {r.recorded if r.recorded is not None else '(ends here)'}\n"
                  f"  now:      {r.now if r.now is not None else '(ends here)'}", flush=True)
    print(f"reproduce: {len(dirs) - differ} of {len(dirs)} run(s) identical", file=sys.stderr)
    return 1 if differ else 0
