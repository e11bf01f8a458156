"""Wall time to a formed shape: ``python -m bench.formed WORKERS GUIDES [--mode packed]``.

Runs the bench's clover (``bench.suite.mission_config``, seed 1) until every guide is in
``movement`` (the shape is formed and the guides set off), and prints the wall time to then,
the simulated time, the seconds per guide state and the mean cost per robot-step over the
whole run so far. ``--mode inprocess`` (the default) runs the swarm in this process
(``world.inprocess.run_inprocess``, one host core, one core) and sees the formed shape on the
step it happens; ``--mode packed`` runs it as processes (``deploy.supervisor.run``: the world,
host processes of ``--pack`` VMs each in lockstep, an embedded zenoh router) and sees it in the
world's progress messages (about two a second: the wall time is the first such message's, the
step the recorded guide states', the same step as in-process; the run stops a few steps
later). A packed run waits for a late host's step (``world.deadline`` = :data:`PACKED_DEADLINE`
s, the lease twice that): with the default 2.5 s, a host slowed by a burst of work (the
guides' allocation at 5,128 robots) or by a loaded machine missed the deadline, its robots
held still and sent nothing that step, and the run was no longer the in-process one (the
record's ``deadline_misses`` says whether that happened). CPU time is this process's
(in-process), or this process's and all its children's (packed: the router runs here). A
progress line every ``--every`` wall seconds says how many guides are in each state, and Ctrl-C (SIGINT, also in a background job, or SIGTERM) stops
it at the next step with the same summary, so a run stopped early tells how far it got.
``--json FILE`` writes the figures with the machine and versions (``world.environment``), as
the other bench records. A run longer than a sitting: ``--out DIR --checkpoint-every S``
records into DIR and checkpoints every S simulated seconds (``world.checkpoint``); the same
command again goes on from DIR's last checkpoint, and the wall time adds the sessions' (a
packed run's: the earlier sessions' stepping to their last checkpoint, this one's from the
command). Once
formed, DIR keeps the figures (``formed.json``) and the same command again reports them instead
of forming the shape a second time.
Units: s; steps of 0.1 s; ms of wall time per robot-step.
"""
from __future__ import annotations

import json
import os
import resource
import signal
import sys
import tempfile
import time
from typing import Any

from bench import SWARM, at_least, swarm_parser

MOVEMENT = "movement"
PACKED_DEADLINE = 60.0  # s: world.deadline of a packed run (module docs)
FORMED_FILE = "formed.json"  # in --out DIR: the figures of a run that formed its shape
MODES = ("inprocess", "packed")


def run(workers: int, guides: int, max_time: float, every: float = 60.0,
        out: Any = None, stop: Any = None, out_dir: str | None = None,
        checkpoint_every: float = 0.0, mode: str = "inprocess",
        pack: int | None = None) -> dict[str, Any]:
    """Run to the formed shape (or ``max_time`` simulated s, or until ``stop()`` is true);
    the figures (module docs). Progress lines go to ``out`` (default: stdout at the call).
    ``out_dir``: record there, and go on from its checkpoint if it holds one of
    this run. ``mode``: one of :data:`MODES`; ``pack``: VMs per host process in packed mode
    (default ``bench.scenarios.default_pack``)."""
    from bench.scenarios import Scenario, default_pack
    from bench.suite import mission_config
    from world.inprocess import resumable, run_inprocess

    if mode not in MODES:
        raise ValueError(f"mode: {mode!r}; accepted: {', '.join(MODES)}")
    out = sys.stdout if out is None else out
    done = _formed_before(out_dir, workers, guides, mode)
    if done is not None:
        print(f"  formed before in {out_dir} ({FORMED_FILE}): not run again", file=out, flush=True)
        return done
    cfg = mission_config(Scenario("formed", mode, workers, guides), 0, 0)
    cfg["max_time"] = float(max_time)
    cfg["world"] = {**cfg.get("world", {}), "checkpoint_every": float(checkpoint_every)}
    for r in cfg["robots"]:
        # thousands of workers take the guides longer than the default barrier timeout (900 s)
        # to surround: the formed shape is every guide's, so no guide may be forgotten
        if "timeouts" in r.get("params", {}):
            r["params"]["timeouts"]["barrier"] = float(max_time)
    n = workers + guides
    seen: dict[str, Any] = {"formed": False}
    t0 = time.perf_counter()

    def progress(info: dict) -> None:
        states = info.get("states") or {}
        wall = time.perf_counter() - t0
        # states counts robots by status "state": only guides report one
        if states.get(MOVEMENT, 0) >= guides and not seen["formed"]:
            seen.update(formed=True, at=(wall, float(info["time"]), int(info["t"])))
        if wall - seen.get("printed", -every) >= every:
            seen["printed"] = wall
            print(f"  wall {wall:7.0f} s, simulated {info['time']:7.1f} s, step {info['t']}, "
                  f"{info['rsps']:.0f} robot-steps/s, guides: {states}", file=out, flush=True)

    def should_stop() -> bool:
        return seen["formed"] or (stop is not None and stop())

    r: dict[str, Any] = {"robots": n, "mode": mode}
    if mode == "inprocess":
        resume = out_dir is not None and resumable(cfg, out_dir)
        if resume:
            print(f"  resuming from {out_dir}'s checkpoint", file=out, flush=True)
        # progress every step: the formed shape is seen on the step it happens
        summary = run_inprocess(cfg, out_dir, progress=progress, progress_every=0.0,
                                resume=resume, should_stop=should_stop)
        wall, sim, steps = (float(summary["wall_seconds"]), float(summary["sim_seconds"]),
                            int(summary["steps"]))
        cpu = float(summary["cpu_seconds"])
    else:
        from bench.suite import DT
        from deploy.supervisor import resumable as packed_resumable, run as supervised
        from world import checkpoint
        from world.metrics import all_in_state_time, load_recording

        cfg["world"].update(deadline=PACKED_DEADLINE, lease=2 * PACKED_DEADLINE)
        pack = pack or default_pack(n)
        r.update(pack=pack, hosts=-(-n // pack))
        resume = out_dir is not None and packed_resumable(cfg, out_dir, pack)
        wall0 = cpu0 = 0.0
        if resume:
            print(f"  resuming from {out_dir}'s checkpoint", file=out, flush=True)
            # the earlier sessions' stepping up to the checkpoint (world and hosts' CPU)
            head = checkpoint.header(out_dir)
            wall0, cpu0 = float(head["wall"]), float(head.get("cpu", 0.0))
        c0 = _cpu_with_children()
        with tempfile.TemporaryDirectory(prefix="smartswarm-formed-") as tmp:
            summary = supervised(cfg, out_dir or tmp, pack=pack, progress=progress,
                                 should_stop=should_stop, resume=resume,
                                 startup_timeout=max(120.0, 0.05 * n))
            cpu = cpu0 + _cpu_with_children() - c0
            wall = wall0 + (seen["at"][0] if seen["formed"] else time.perf_counter() - t0)
            sim, steps = float(summary.get("sim_seconds") or 0.0), int(summary.get("steps") or 0)
            t = all_in_state_time(load_recording(out_dir or tmp, trajectory=False), MOVEMENT)
            if seen["formed"] and t is not None:
                # the steps done to the formed shape, from the recorded guide states (the
                # status event of step k is the (k+1)-th step's, as in-process counts); the
                # progress message that showed it came up to half a second of wall later
                steps = int(round(t / DT)) + 1
                sim = round(steps * DT, 6)
    r.update({"formed": seen["formed"], "reason": summary["reason"], "wall_seconds": wall,
              "sim_seconds": sim, "steps": steps, "states": summary.get("states"),
              "checkpoint_every": float(checkpoint_every),
              "resumed": int(summary.get("resumed", 0)),
              "deadline_misses": int(summary.get("deadline_misses") or 0),
              "ms_per_robot_step": 1e3 * wall / max(1, steps * n),
              "cpu_seconds": round(cpu, 3),
              "cpu_ms_per_robot_step": 1e3 * cpu / max(1, steps * n)})
    if summary.get("sources"):  # resumed with other code than it started with
        r["sources"] = summary["sources"]
    if out_dir is not None and r["formed"]:
        with open(os.path.join(out_dir, FORMED_FILE), "w") as f:
            json.dump({"workers": workers, "guides": guides, **r}, f, indent=1)
    return r


def _cpu_with_children() -> float:
    """CPU s of this process and of its children that were waited for (theirs included)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _formed_before(out_dir: str | None, workers: int, guides: int,
                   mode: str = "inprocess") -> dict[str, Any] | None:
    """The figures of this swarm's run that formed its shape in ``out_dir``, else None (the
    checkpoint it keeps is from before the shape was formed: going on would form it again)."""
    if out_dir is None:
        return None
    try:
        with open(os.path.join(out_dir, FORMED_FILE)) as f:
            rec = json.load(f)
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or (rec.get("workers"), rec.get("guides"),
                                     rec.get("mode", "inprocess")) != (workers, guides, mode):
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
    ap.add_argument("--mode", choices=MODES, default="inprocess",
                    help="inprocess: the swarm in this process, one core (default); packed: "
                    "the world and host processes over an embedded zenoh router, in lockstep")
    ap.add_argument("--pack", type=int, metavar="N",
                    help="packed: VMs per host process (>= 1; default: one host per core)")
    args = ap.parse_args(argv)
    at_least(ap, args, SWARM)
    for flag, v in (("--max-time", args.max_time), ("--every", args.every)):
        if not v > 0:
            ap.error(f"{flag}: {v:g}; accepted: a number > 0")
    if args.checkpoint_every < 0 or (args.checkpoint_every > 0 and not args.out):
        ap.error(f"--checkpoint-every: {args.checkpoint_every:g}; accepted: 0, or a number > 0 "
                 "with --out DIR")
    if args.pack is not None and (args.pack < 1 or args.mode != "packed"):
        ap.error(f"--pack: {args.pack}; accepted: an integer >= 1 with --mode packed")
    how = "in-process" if args.mode == "inprocess" else "packed"
    print(f"clover {args.workers}+{args.guides} {how}, seed 1, to the formed shape "
          f"(every guide in {MOVEMENT}):", flush=True)
    stopped: list[int] = []
    # a background job inherits SIGINT ignored: handle it (and SIGTERM) here, restored after
    before = {sig: signal.signal(sig, lambda signum, _frame: stopped.append(signum))
              for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        r = run(args.workers, args.guides, args.max_time, args.every, stop=lambda: bool(stopped),
                out_dir=args.out, checkpoint_every=args.checkpoint_every, mode=args.mode,
                pack=args.pack)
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

        name = f"formed-{args.workers}+{args.guides}" + ("-packed" if args.mode == "packed" else "")
        record = {"scenario": name, "workers": args.workers,
                  "guides": args.guides, "seed": 1, "interrupted": bool(stopped), **r,
                  "environment": environment()}
        with open(args.json, "w") as f:
            json.dump(record, f, indent=1)
        print(f"record: {args.json}")
    return 0 if r["formed"] else 1


if __name__ == "__main__":
    from deploy.pipes import run_tool

    raise SystemExit(run_tool(main))
