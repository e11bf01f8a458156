"""`smartswarm bench [SCENARIO ...] [--json FILE] [--list] [--steps N]`: the benchmark suite.

``smartswarm bench realtime-capacity [--range LOW:HIGH] [--duration S] [--threshold PCT]``:
the largest number of one-process-per-robot robots at 10 Hz with fewer than PCT % of
deadlines missed, by bisection (``bench.capacity``).

Fixed scenarios with fixed seeds (``bench.scenarios``): the clover with 50+4 robots one process
per robot, 300+16 per process and packed, 1000+32 packed, the CP propagation experiment with
5000 workers, real time with 300 robot processes at 10 Hz, and a scaling table (group
``scale``: 50 to 2000 workers, per mode). Names may be scenario names or groups (``main``,
``scale``, ``all``, the default).

Each mission scenario runs a warm-up and then ``--steps`` lockstep steps (dt = 0.1 s), not a
whole mission, and prints: steps per wall second, robot-steps per second, the ratio to real
time (simulated seconds per wall second), peak memory (PSS of the world and host processes,
summed, sampled during the run) per robot and in all, world, host and transport (zenoh) time
per step, and the start-up time. ``--json FILE`` writes the list of records (one per
scenario), so two commits can be compared.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time as _time

from deploy.cli import UsageError, int_arg


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "bench", help="benchmark fixed scenarios: steps/s, real-time ratio, memory per robot",
        description="Run fixed benchmark scenarios (fixed seeds) and print steps per wall "
        "second, robot-steps per second, the ratio to real time, PSS memory per robot and "
        "where the time goes. Units: s, MiB, ms per step.")
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                   help="scenario or group names (main, scale, all; default all); see --list")
    p.add_argument("--list", action="store_true", help="name the scenarios and groups, then exit")
    p.add_argument("--compare", nargs=2, metavar=("OLD", "NEW"), help="compare two --json files "
                   "scenario by scenario (only records of the same machine and versions), then exit")
    p.add_argument("--json", metavar="FILE", help="write the records (a JSON list) to FILE")
    p.add_argument("--steps", default=None, help="measured steps per mission scenario "
                   "(integer >= 10, default 200); periods of the real-time scenario (default "
                   "600: 60 s)")
    p.add_argument("--warmup", default=None, help="steps before the measured ones (integer >= 0, "
                   "default 20)")
    p.add_argument("--pack", default=None, help="VMs per host in packed mode (integer >= 1; "
                   "default: one host process per core, two in real time)")
    p.add_argument("--robots", default=None, help="instead of the scenarios: ad-hoc swarms of "
                   "these robot counts (comma list) running --script")
    p.add_argument("--modes", default=None, help="modes of the --robots swarms, "
                   "comma list of process, packed, inprocess (default process,packed)")
    p.add_argument("--script", default=None, help="script of the --robots swarms (default "
                   "the aggregation example agents.examples.aggregate:Aggregate)")
    p.add_argument("--routers", default=None, help="embedded zenoh routers of the process "
                   "modes, linked, the hosts dealt to them in groups (integer 1..16, default 1)")
    p.add_argument("--range", default=None, metavar="LOW:HIGH",
                   help="realtime-capacity: robot counts to bisect between (default 50:400)")
    p.add_argument("--duration", default=None, help="realtime-capacity: seconds of each probe "
                   "run (number >= 1, default 60)")
    p.add_argument("--threshold", default=None, help="realtime-capacity: a probe passes below "
                   "this %% of robot periods missed (number > 0, default 1)")
    p.add_argument("--resolution", default=None, help="realtime-capacity: stop when the capacity "
                   "is known to this many robots (integer >= 1, default 10)")
    p.add_argument("--floor-ms", default=None, help="realtime-capacity: CPU ms per zenoh message "
                   "of the floor reported against (number > 0, default 0.45)")
    p.add_argument("--max-processes", default="400",
                   help="skip one-process-per-robot scenarios above this many robots (default 400)")
    p.set_defaults(func=main)


ADHOC_MODES = ("process", "packed", "inprocess")
CAPACITY = "realtime-capacity"
CAPACITY_FLAGS = ("range", "duration", "threshold", "resolution", "floor-ms")
DEFAULT_SCRIPT = "agents.examples.aggregate:Aggregate"


def _ints(name: str, raw: str, lo: int) -> list[int]:
    try:
        vals = [int(x) for x in raw.split(",") if x.strip()]
    except ValueError:
        vals = []
    if not vals or min(vals) < lo:
        raise UsageError(f"--{name}: {raw!r}; accepted: comma-separated integers >= {lo}")
    return vals


def _adhoc(args: argparse.Namespace) -> list:
    """Scenarios from --robots/--modes/--script, checked; [] without --robots."""
    from bench.scenarios import adhoc

    raw_modes = args.modes if args.modes is not None else "process,packed"
    modes = [m.strip() for m in raw_modes.split(",") if m.strip()]
    if not modes or any(m not in ADHOC_MODES for m in modes):
        raise UsageError(f"--modes: {raw_modes!r}; accepted: comma-separated of {', '.join(ADHOC_MODES)}")
    script = args.script or DEFAULT_SCRIPT
    if args.script is not None:
        from runtime.platform.hostcore import ScriptError, load_script

        try:
            load_script(script)
        except ScriptError as exc:
            raise UsageError(f"--{exc}") from None
    if args.robots is None:
        for flag, given in (("--modes", args.modes), ("--script", args.script)):
            if given is not None:
                raise UsageError(f"{flag}: only with --robots; accepted: --robots N[,M] {flag} ...")
        return []
    return adhoc(_ints("robots", args.robots, 1), modes, script)


def _write(path: str, records: list[dict]) -> None:
    from bench.suite import jsonable

    with open(path, "w") as f:
        json.dump(jsonable(records), f, indent=1)
        f.write("\n")


def _raise_interrupt(*_: object) -> None:
    raise KeyboardInterrupt


def list_lines() -> list[str]:
    from bench.scenarios import GROUPS, SCENARIOS

    lines = [f"{s.name:<24} {s.group:<6} {s.mode:<10} {s.robots:>5} robots  {s.description}"
             for s in SCENARIOS.values()]
    lines.append(f"{CAPACITY:<24} {'-':<6} {'realtime':<10} {'N':>5} robots  the largest N of "
                 "robot processes at 10 Hz with < 1 % of deadlines missed (bisection; runs alone)")
    lines.append("groups: " + ", ".join(f"{g} ({len(n)})" for g, n in GROUPS.items()))
    return lines


def main(args: argparse.Namespace) -> int:
    from bench import scenarios as scn
    from bench import suite

    if args.list:
        print("\n".join(list_lines()))
        return 0
    if args.compare:
        from bench.compare import CompareError, lines, load

        try:
            old, new = (load(p) for p in args.compare)
        except CompareError as exc:
            raise UsageError(f"--compare: {exc}") from None
        print("\n".join(lines(old, new)))
        return 0
    if CAPACITY in (args.scenarios or []):
        return _capacity(args)
    for flag in CAPACITY_FLAGS:
        if getattr(args, flag.replace("-", "_"), None) is not None:
            raise UsageError(f"--{flag}: only with {CAPACITY}; accepted: smartswarm bench "
                             f"{CAPACITY} --{flag} ...")
    steps = int_arg("steps", args.steps, 10, scn.STEPS)
    rt_steps = int_arg("steps", args.steps, 10, scn.REALTIME_STEPS)
    warmup = int_arg("warmup", args.warmup, 0, scn.WARMUP_STEPS)
    pack = int_arg("pack", args.pack, 1, None)
    cap = int_arg("max-processes", args.max_processes, 1, 400)
    from deploy.cmd_run import MAX_ROUTERS

    routers = int_arg("routers", args.routers, 1, 1)
    if routers > MAX_ROUTERS:
        raise UsageError(f"--routers: {routers}; accepted: integers 1..{MAX_ROUTERS}")
    args.routers = routers
    chosen = _adhoc(args)
    try:
        chosen += scn.select(args.scenarios) if args.scenarios or not chosen else []
    except scn.UnknownScenario as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        try:
            open(args.json, "a").close()  # fail now, not after minutes of benchmarking
        except OSError as exc:
            raise UsageError(f"--json: cannot write {args.json!r}: {exc.strerror}") from None
    # SIGTERM unwinds like Ctrl-C, so the children of the scenario under way are stopped.
    old = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        return _run(args, chosen, steps, warmup, pack, cap, rt_steps)
    finally:
        signal.signal(signal.SIGTERM, old)


def _run(args: argparse.Namespace, chosen: list, steps: int, warmup: int, pack: int | None,
         cap: int, rt_steps: int = 600) -> int:
    from bench import scenarios as scn
    from bench import suite

    from world.environment import environment

    commit = suite.git_commit()
    env = environment()
    print(f"smartswarm bench: {len(chosen)} scenario(s), seed {scn.SEED}, {warmup} warm-up + "
          f"{steps} measured steps, dt {scn.DT} s, {os.cpu_count()} cores"
          + (f", commit {commit}" if commit else ""), flush=True)
    print(suite.header(), flush=True)
    records: list[dict] = []
    done: dict[tuple, dict] = {}  # the same measurement listed in two groups runs once
    try:
        for sc in chosen:
            key = sc.key(pack)
            t0 = _time.perf_counter()
            if key in done and sc.mode != "localsim" and not sc.mode.startswith("realtime"):
                rec = {**done[key], "scenario": sc.name, "group": sc.group, "description": sc.description}
                rec["same_as"] = done[key]["scenario"]
                rec["note"] = "; ".join(x for x in (rec.get("note"), f"same run as {rec['same_as']}") if x)
                suite.apply_target(rec, sc.name)
            else:
                rec = suite.run_scenario(sc, steps=steps, warmup=warmup, pack=pack, max_processes=cap,
                                         realtime_steps=rt_steps, routers=getattr(args, "routers", 1))
                done[key] = rec
            rec["commit"] = commit
            rec["environment"] = env  # a figure compares only with records of the same one
            rec["bench_seconds"] = round(_time.perf_counter() - t0, 1)
            records.append(rec)
            print(suite.row(rec), flush=True)
            if args.json:  # after every scenario: an interrupted suite keeps what it measured
                _write(args.json, records)
    except KeyboardInterrupt:
        print(f"interrupted after {len(records)} of {len(chosen)} scenario(s)", file=sys.stderr)
        return 130
    lines = [ln for r in records if "same_as" not in r
             for ln in suite.breakdown_lines(r)]
    if lines:
        print("where the time goes (world = world process main thread, host = all hosts' main "
              "threads, zenoh = zenoh runtime threads incl. the router; in-process: wall ms):")
        print("\n".join(lines))
    if args.json:
        _write(args.json, records)
        print(f"records: {args.json}")
    failed = [r["scenario"] for r in records if r["status"] == "error"]
    if failed:
        print(f"errors in: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


def _number(name: str, raw: str | None, default: float, lo: float, open_lo: bool) -> float:
    from deploy.cmd_run import _float

    v = _float(name, raw, lo, open_lo=open_lo)
    return default if v is None else v


def capacity_options(args: argparse.Namespace) -> dict:
    """The checked options of ``bench realtime-capacity``; raises UsageError."""
    if args.scenarios != [CAPACITY]:
        raise UsageError(f"SCENARIO: {CAPACITY} runs alone; accepted: smartswarm bench {CAPACITY} "
                         "[--range LOW:HIGH] [--duration S] [--threshold PCT] ...")
    for flag, given in (("robots", args.robots), ("modes", args.modes), ("script", args.script),
                        ("pack", args.pack), ("steps", args.steps), ("warmup", args.warmup)):
        if given is not None:
            raise UsageError(f"--{flag}: not with {CAPACITY}; accepted: --range, --duration, "
                             "--threshold, --resolution, --floor-ms, --json")
    raw = args.range if args.range is not None else "50:400"
    lo_s, colon, hi_s = raw.partition(":")
    try:
        lo, hi = int(lo_s), int(hi_s)
    except ValueError:
        lo = hi = 0
    if not colon or not 1 <= lo <= hi:
        raise UsageError(f"--range: {raw!r}; accepted: LOW:HIGH, integers 1 <= LOW <= HIGH")
    return {"lo": lo, "hi": hi,
            "duration": _number("duration", args.duration, 60.0, 1.0, False),
            "threshold_pct": _number("threshold", args.threshold, 1.0, 0.0, True),
            "resolution": int_arg("resolution", args.resolution, 1, 10),
            "floor_ms": _number("floor-ms", args.floor_ms, 0.45, 0.0, True)}


def _capacity(args: argparse.Namespace) -> int:
    """``smartswarm bench realtime-capacity``: bisect, print progress lines and a summary,
    write the record."""
    from bench import capacity
    from bench import suite
    from world.environment import environment

    opts = capacity_options(args)
    if args.json:
        try:
            open(args.json, "a").close()
        except OSError as exc:
            raise UsageError(f"--json: cannot write {args.json!r}: {exc.strerror}") from None
    cores = os.cpu_count() or 1
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"smartswarm bench {CAPACITY}: largest N of robot processes at {capacity.RATE_HZ:g} Hz "
          f"for {opts['duration']:g} s with < {opts['threshold_pct']:g} % of deadlines missed, "
          f"N in {opts['lo']}..{opts['hi']} to {opts['resolution']} robots; {cores} cores, load "
          f"average {load} (the figure needs a quiet machine)", flush=True)
    t0 = _time.perf_counter()
    old = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        probe = capacity.realtime_probe(opts["duration"])
        done: list[dict] = []

        def recorded(n: int) -> dict:
            rec = probe(n)
            done.append(rec)
            if args.json:  # after every probe: an interrupted bisection keeps its probes
                _write(args.json, [{"scenario": CAPACITY, "complete": False, "trials": done,
                                    "environment": environment()}])
            return rec

        result = capacity.bisect(recorded, opts["lo"], opts["hi"], opts["threshold_pct"],
                                 opts["resolution"], log=lambda s: print(s, flush=True))
    except KeyboardInterrupt:
        print("interrupted: no capacity figure" + (f"; the probes so far are in {args.json}"
                                                   if args.json else ""), file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, old)
    rec = capacity.capacity_record(result, lo=opts["lo"], hi=opts["hi"], duration=opts["duration"],
                                   threshold_pct=opts["threshold_pct"],
                                   resolution=opts["resolution"], floor_ms=opts["floor_ms"],
                                   cores=cores, started=t0)
    rec["commit"] = suite.git_commit()
    rec["environment"] = environment()
    rec["complete"] = True
    for line in capacity.summary_lines(rec):
        print(line, flush=True)
    if args.json:
        _write(args.json, [rec])
        print(f"record: {args.json}")
    return 0 if rec["capacity"] is not None else 1
