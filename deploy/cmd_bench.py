"""`smartswarm bench`: lockstep throughput and memory of local swarms.

For each robot count and mode (``process``: one robot per host process; ``packed``: ``--pack``
robots per host; ``inprocess``: no zenoh) it runs the aggregation example (or ``--script``) for
``--steps`` steps from the placement of SPEC.md section 6 and prints lockstep steps per wall
second, robot-steps per second (both measured from the first step, so process start-up is not
counted), and the memory per robot: the proportional set size (PSS, shared pages split between
processes) of the world and host processes, sampled during the run, divided by the robot count.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time as _time

from deploy.cli import UsageError

MODES = ("process", "packed", "inprocess")
DEFAULT_SCRIPT = "agents.examples.aggregate:Aggregate"


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("bench", help="measure lockstep steps/s and memory per robot",
                              description=__doc__.split("\n")[0])
    p.add_argument("--robots", default="50,300,1000", help="comma-separated robot counts (default 50,300,1000)")
    p.add_argument("--modes", default="process,packed", help=f"comma-separated, of {', '.join(MODES)}")
    p.add_argument("--pack", default="100", help="robots per host in packed mode (default 100)")
    p.add_argument("--steps", default="200", help="lockstep steps per run (default 200)")
    p.add_argument("--max-processes", default="300",
                   help="skip process mode above this many robots (default 300)")
    p.add_argument("--script", default=DEFAULT_SCRIPT, help=f"script on every robot (default {DEFAULT_SCRIPT})")
    p.set_defaults(func=main)


def _ints(name: str, raw: str, lo: int) -> list[int]:
    try:
        vals = [int(x) for x in raw.split(",") if x.strip()]
    except ValueError:
        vals = []
    if not vals or min(vals) < lo:
        raise UsageError(f"--{name}: {raw!r}; accepted: comma-separated integers >= {lo}")
    return vals


def pss_kib(marker: str) -> int:
    """Summed PSS (KiB) of the processes whose command line contains ``marker``."""
    total = 0
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                if marker.encode() not in f.read():
                    continue
            with open(f"/proc/{entry}/smaps_rollup") as f:
                for line in f:
                    if line.startswith("Pss:"):
                        total += int(line.split()[1])
                        break
        except OSError:
            continue  # gone meanwhile, or not ours to read
    return total


def bench_config(robots: int, steps: int, script: str) -> dict:
    from agents.placement import place

    poses, _ = place(robots, 0, seed=1)
    return {
        "seed": 1, "max_time": steps * 0.1, "finish_roles": [],
        "robots": [{"id": i, "role": "worker", "script": script, "x": float(x), "y": float(y),
                    "theta": float(t)} for i, (x, y, t) in enumerate(poses)],
        "world": {"model": "khepera", "record_every": 10},
    }


def bench_one(robots: int, mode: str, pack: int, steps: int, script: str) -> dict:
    """Run one configuration; returns steps/s, robot-steps/s and KiB per robot."""
    from deploy.supervisor import run
    from world.inprocess import run_inprocess

    cfg = bench_config(robots, steps, script)
    with tempfile.TemporaryDirectory(prefix="smartswarm-bench-") as out:
        peak = [0]

        def progress(info: dict) -> None:
            if info.get("t", 0) > 0:  # every process is up and stepping
                peak[0] = max(peak[0], pss_kib(out))

        if mode == "inprocess":
            summary = run_inprocess(cfg, out)
            peak[0] = 0
        else:
            summary = run(cfg, out, pack=1 if mode == "process" else pack, progress=progress)
    wall = summary.get("wall_seconds") or float("nan")
    return {"robots": robots, "mode": mode, "steps": summary.get("steps", 0),
            "steps_per_s": summary.get("steps", 0) / wall,
            "robot_steps_per_s": summary.get("robot_steps_per_second", 0.0),
            "kib_per_robot": peak[0] / robots if peak[0] else None,
            "reason": summary.get("reason")}


def main(args: argparse.Namespace) -> int:
    counts = _ints("robots", args.robots, 1)
    pack = _ints("pack", args.pack, 1)[0]
    steps = _ints("steps", args.steps, 1)[0]
    cap = _ints("max-processes", args.max_processes, 1)[0]
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    bad = [m for m in modes if m not in MODES]
    if bad or not modes:
        raise UsageError(f"--modes: {args.modes!r}; accepted: comma-separated of {', '.join(MODES)}")
    from runtime.hostcore import ScriptError, load_script

    try:
        load_script(args.script)
    except ScriptError as exc:
        raise UsageError(f"--{exc}") from None
    print(f"{'robots':>7} {'mode':>10} {'steps/s':>9} {'robot-steps/s':>14} {'MiB/robot':>10}")
    for n in counts:
        for mode in modes:
            if mode == "process" and n > cap:
                print(f"{n:>7} {mode:>10} {'skipped (> --max-processes)':>35}")
                continue
            t0 = _time.perf_counter()
            r = bench_one(n, mode, pack, steps, args.script)
            mem = "-" if r["kib_per_robot"] is None else f"{r['kib_per_robot'] / 1024:.1f}"
            print(f"{n:>7} {mode:>10} {r['steps_per_s']:>9.1f} {r['robot_steps_per_s']:>14.0f} "
                  f"{mem:>10}   ({r['reason']}, {_time.perf_counter() - t0:.0f} s total)", flush=True)
    return 0
