"""Wall time to a formed shape: ``python -m bench.formed WORKERS GUIDES [--max-time S]``.

Runs the bench's clover (``bench.suite.mission_config``, seed 1) in this process
(``world.inprocess.run_inprocess``, the swarm in one host core, one core) until every guide
is in ``movement`` (the shape is formed and the guides set off), and prints the wall time
to then, the simulated time, the seconds per guide state and the mean cost per robot-step
over the whole run so far. A progress line every ``--every`` wall seconds says how many
guides are in each state, and Ctrl-C (SIGINT, also in a background job, or SIGTERM) stops
it at the next step with the same summary, so a run stopped early tells how far it got.
``--json FILE`` writes the figures with the machine and versions (``world.environment``), as
the other bench records. A run longer than a sitting: ``--out DIR --checkpoint-every S``
records into DIR and checkpoints every S simulated seconds (``world.checkpoint``); the same
command again goes on from DIR's last checkpoint, and the wall time adds the sessions'. Once
formed, DIR keeps the figures (``formed.json``) and the same command again reports them instead
of forming the shape a second time.
Units: s; steps of 0.1 s; ms of wall time per robot-step.
"""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from typing import Any

from bench import SWARM, at_least, swarm_parser

MOVEMENT = "movement"
FORMED_FILE = "formed.json"  # in --out DIR: the figures of a run that formed its shape


def run(workers: int, guides: int, max_time: float, every: float = 60.0,
        out: Any = None, stop: Any = None, out_dir: str | None = None,
        checkpoint_every: float = 0.0) -> dict[str, Any]:
    """Run to the formed shape (or ``max_time`` simulated s, or until ``stop()`` is true);
    the figures (module docs). Progress lines go to ``out`` (default: stdout at the call).
    ``out_dir``: record there, and go on from its checkpoint if it holds one of this run."""
    from bench.scenarios import Scenario
    from bench.suite import mission_config
    from world.inprocess import resumable, run_inprocess

    out = sys.stdout if out is None else out
    done = _formed_before(out_dir, workers, guides)
    if done is not None:
        print(f"  formed before in {out_dir} ({FORMED_FILE}): not run again", file=out, flush=True)
        return done
    cfg = mission_config(Scenario("formed", "inprocess", workers, guides), 0, 0)
    cfg["max_time"] = float(max_time)
    cfg["world"] = {**cfg.get("world", {}), "checkpoint_every": float(checkpoint_every)}
    for r in cfg["robots"]:
        # thousands of workers take the guides longer than the default barrier timeout (900 s)
        # to surround: the formed shape is every guide's, so no guide may be forgotten
        if "timeouts" in r.get("params", {}):
            r["params"]["timeouts"]["barrier"] = float(max_time)
    resume = out_dir is not None and resumable(cfg, out_dir)
    if resume:
        print(f"  resuming from {out_dir}'s checkpoint", file=out, flush=True)
    n = workers + guides
    seen: dict[str, Any] = {"formed": False}
    t0 = time.perf_counter()

    def progress(info: dict) -> None:
        states = info.get("states") or {}
        # states counts robots by status "state": only guides report one
        if states.get(MOVEMENT, 0) >= guides:
            seen["formed"] = True
        wall = time.perf_counter() - t0
        if wall - seen.get("printed", -every) >= every:
            seen["printed"] = wall
            print(f"  wall {wall:7.0f} s, simulated {info['time']:7.1f} s, step {info['t']}, "
                  f"{info['rsps']:.0f} robot-steps/s, guides: {states}", file=out, flush=True)

    # progress every step: the formed shape is seen on the step it happens
    summary = run_inprocess(cfg, out_dir, progress=progress, progress_every=0.0, resume=resume,
                            should_stop=lambda: seen["formed"] or (stop is not None and stop()))
    wall = float(summary["wall_seconds"])
    steps = int(summary["steps"])
    r = {"robots": n, "formed": seen["formed"], "reason": summary["reason"], "wall_seconds": wall,
            "sim_seconds": float(summary["sim_seconds"]), "steps": steps,
            "states": summary.get("states"), "checkpoint_every": float(checkpoint_every),
            "resumed": int(summary.get("resumed", 0)),
            "ms_per_robot_step": 1e3 * wall / max(1, steps * n),
            "cpu_seconds": float(summary["cpu_seconds"]),
            "cpu_ms_per_robot_step": 1e3 * float(summary["cpu_seconds"]) / max(1, steps * n)}
    if out_dir is not None and r["formed"]:
        with open(os.path.join(out_dir, FORMED_FILE), "w") as f:
            json.dump({"workers": workers, "guides": guides, **r}, f, indent=1)
    return r


def _formed_before(out_dir: str | None, workers: int, guides: int) -> dict[str, Any] | None:
    """The figures of this swarm's run that formed its shape in ``out_dir``, else None (the
    checkpoint it keeps is from before the shape was formed: going on would form it again)."""
    if out_dir is None:
        return None
    try:
        with open(os.path.join(out_dir, FORMED_FILE)) as f:
            rec = json.load(f)
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or (rec.get("workers"), rec.get("guides")) != (workers, guides):
        return None
    return {k: v for k, v in rec.items() if k not in ("workers", "guides")}


def main(argv: list[str] | None = None) -> int:
    ap = swarm_parser("formed", __doc__)
    ap.add_argument("--max-time", type=float, default=20000.0,
                    help="simulated seconds before giving up (> 0, default 20000)")
    ap.add_argument("--every", type=float, default=60.0,
                    help="wall seconds between progress lines (> 0, default 60)")
    ap.add_argument("--json", metavar="FILE", help="write the figures and the machine here")
    ap.add_argument("--out", metavar="DIR", help="record the run here (default: not kept); "
                    "a checkpoint of this run in DIR is gone on from")
    ap.add_argument("--checkpoint-every", type=float, default=0.0, metavar="S",
                    help="simulated seconds between checkpoints into --out (default 0: none)")
    args = ap.parse_args(argv)
    at_least(ap, args, SWARM)
    for flag, v in (("--max-time", args.max_time), ("--every", args.every)):
        if not v > 0:
            ap.error(f"{flag}: {v:g}; accepted: a number > 0")
    if args.checkpoint_every < 0 or (args.checkpoint_every > 0 and not args.out):
        ap.error(f"--checkpoint-every: {args.checkpoint_every:g}; accepted: 0, or a number > 0 "
                 "with --out DIR")
    print(f"clover {args.workers}+{args.guides} in-process, seed 1, to the formed shape "
          f"(every guide in {MOVEMENT}):", flush=True)
    stopped: list[int] = []
    # a background job inherits SIGINT ignored: handle it (and SIGTERM) here, restored after
    before = {sig: signal.signal(sig, lambda signum, _frame: stopped.append(signum))
              for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        r = run(args.workers, args.guides, args.max_time, args.every, stop=lambda: bool(stopped),
                out_dir=args.out, checkpoint_every=args.checkpoint_every)
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)
    what = ("formed" if r["formed"] else "NOT formed: interrupted" if stopped
            else f"NOT formed within {args.max_time:g} simulated s")
    print(f"{what}: wall {r['wall_seconds']:.0f} s, simulated {r['sim_seconds']:.1f} s "
          f"({r['steps']} steps), {r['ms_per_robot_step']:.3f} ms per robot-step over the run "
          f"(CPU {r['cpu_seconds']:.0f} s, {r['cpu_ms_per_robot_step']:.3f} ms); "
          f"seconds per guide state: {r['states']}")
    if args.json:
        from world.environment import environment

        record = {"scenario": f"formed-{args.workers}+{args.guides}", "workers": args.workers,
                  "guides": args.guides, "seed": 1, "interrupted": bool(stopped), **r,
                  "environment": environment()}
        with open(args.json, "w") as f:
            json.dump(record, f, indent=1)
        print(f"record: {args.json}")
    return 0 if r["formed"] else 1


if __name__ == "__main__":
    from deploy.pipes import run_tool

    raise SystemExit(run_tool(main))
