"""`smartswarm run [MISSION] [options]`: spawn a local swarm and run one mission.

Without ``--script``, the mission (a TOML file, a shipped mission name, or the default demo)
gives the robots and their scripts (``agents.missions``); the options override its fields.
With ``--script [ROLE=]SPEC`` (repeatable), that script runs on every robot (or on the robots
of ROLE) instead; with no mission file the robots are then placed as docs/algorithm.md says
("Placement and experiments"),
``--workers`` workers and ``--guides`` guides. Everything is checked before any process starts:
bad input is a one-line error and exit code 2.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time as _time
from pathlib import Path

from deploy.cli import UsageError, int_arg

SHAPES = ("clover", "dumbbell", "circle")
ROBOTS = ("khepera", "holonomic")
MAX_ROUTERS = 16  # embedded routers of one run (--routers)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "run", help="run one mission on a local swarm of robot processes",
        description="Spawn the zenoh router, the world and one process per robot (or K per "
        "process with --pack), run the mission, record it in --out, print a summary. "
        "Units: m, s, rad.")
    p.add_argument("mission", nargs="?", default=None,
                   help="mission TOML file or shipped mission name (default: the demo)")
    p.add_argument("--shape", help=f"shape of every stage: {', '.join(SHAPES)}")
    p.add_argument("--workers", help="number of workers (integer >= 0)")
    p.add_argument("--guides", help="number of guides (integer >= 0)")
    p.add_argument("--seed", help="run seed (integer >= 0, default 1)")
    p.add_argument("--robot", help=f"robot model: {', '.join(ROBOTS)}")
    p.add_argument("--loss", help="packet drop probability per receiver, 0..1")
    p.add_argument("--max-time", help="simulated seconds before the run times out (> 0)")
    p.add_argument("--pack", help="robot VMs per host process (integer >= 1; default: one "
                   "process per robot up to 128 robots per core, else one packed host per core, "
                   "two in real time)")
    p.add_argument("--clock", help="lockstep (default: every robot steps on the world's tick, "
                   "deterministic) or realtime (every robot on its own 10 Hz wall clock)")
    p.add_argument("--out", help="output directory (default runs/<date>-<time>-<run id>)")
    p.add_argument("--script", action="append", default=[], metavar="[ROLE=]SPEC",
                   help="script 'module:Class' or file.py to run on every robot, or on ROLE's "
                   "robots (repeatable)")
    p.add_argument("--router", action="append", default=None, metavar="ENDPOINT",
                   help="use this external zenoh router endpoint, e.g. tcp/10.0.0.2:7447; "
                   "repeated: routers linked with each other, the hosts dealt to them in equal "
                   "contiguous groups, the world on the first")
    p.add_argument("--routers", help=f"embedded routers on loopback, each linked to the first "
                   f"(integer 1..{MAX_ROUTERS}, default 1); the hosts dealt to them in equal "
                   "contiguous groups, the world on the first")
    p.add_argument("--zenoh-config", help="zenoh JSON5 config file for the world and the hosts")
    p.add_argument("--inprocess", action="store_true",
                   help="run every robot inside this process, without zenoh (same results)")
    p.add_argument("--checkpoint-every", metavar="SECONDS",
                   help="simulated seconds between checkpoints (> 0; lockstep): the run's "
                   "state is saved in --out as checkpoint.pkl (a run of processes: each host "
                   "its share, the world the whole) and --resume goes on from it; the "
                   "trajectory is the same whether the run is interrupted or not")
    p.add_argument("--resume", metavar="DIR",
                   help="go on with the run recorded in DIR from its last checkpoint, as it "
                   "ran (processes or --inprocess; its config is the checkpoint's; no mission "
                   "or other options)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--view", action="store_true",
                   help="serve the live web viewer of the run on localhost (URL printed at start)")
    p.add_argument("--view-port", help="with --view: TCP port on 127.0.0.1 (default 8765; 0: any free)")
    p.set_defaults(func=main)


def _float(name: str, raw: str | None, lo: float, hi: float | None = None, open_lo: bool = False) -> float | None:
    if raw is None:
        return None
    try:
        v = float(raw)
    except ValueError:
        v = math.nan
    bad = not math.isfinite(v) or v < lo or (open_lo and v == lo) or (hi is not None and v > hi)
    if bad:
        rng = f"{'>' if open_lo else '>='} {lo}" + (f" and <= {hi}" if hi is not None else "")
        raise UsageError(f"--{name}: {raw!r}; accepted: numbers {rng}")
    return v


def _choice(name: str, raw: str | None, accepted: tuple[str, ...]) -> str | None:
    if raw is not None and raw not in accepted:
        raise UsageError(f"--{name}: {raw!r}; accepted: {', '.join(accepted)}")
    return raw


def _scripts(specs: list[str]) -> dict[str, str]:
    """``{"*" or role: spec}`` from ``--script [ROLE=]SPEC`` options, each checked to load."""
    from runtime.platform.hostcore import ScriptError, load_script

    out: dict[str, str] = {}
    for raw in specs:
        role, eq, spec = raw.partition("=")
        if not eq:
            role, spec = "*", raw
        if not role or not spec:
            raise UsageError(f"--script: {raw!r}; accepted: SPEC or ROLE=SPEC")
        if spec.endswith(".py") or ".py:" in spec:
            spec = os.path.abspath(spec.split(":")[0]) + (":" + spec.split(":", 1)[1] if ".py:" in spec else "")
        try:
            load_script(spec)
        except ScriptError as exc:
            raise UsageError(f"--{exc}") from None
        out[role] = spec
    return out


def _placed_config(workers: int, guides: int, seed: int, script_roles: dict[str, str]) -> dict:
    """Robots placed as docs/algorithm.md says ("Placement and experiments"), no mission: for
    ``--script`` runs."""
    from agents.placement import place

    wpose, gpose = place(workers, guides, seed)
    robots = []
    for role, poses, loc in (("worker", wpose, False), ("guide", gpose, True)):
        for x, y, th in poses:
            robots.append({"id": len(robots), "role": role, "localization": loc, "x": float(x),
                           "y": float(y), "theta": float(th), "params": {}, "script": ""})
    return {"seed": seed, "robots": robots, "finish_roles": [], "mission": {"name": "script"}}


def build_config(args: argparse.Namespace) -> tuple[dict, int]:
    """The (partial) run config and the pack size from the command line; raises UsageError."""
    from agents.missions import MissionError, load_mission
    from world.config import ConfigError, resolve

    shape = _choice("shape", args.shape, SHAPES)
    robot = _choice("robot", args.robot, ROBOTS)
    workers = int_arg("workers", args.workers, 0)
    guides = int_arg("guides", args.guides, 0)
    seed = int_arg("seed", args.seed, 0)
    pack = int_arg("pack", args.pack, 1)
    loss = _float("loss", args.loss, 0.0, 1.0)
    max_time = _float("max-time", args.max_time, 0.0, open_lo=True)
    every = _float("checkpoint-every", getattr(args, "checkpoint_every", None), 0.0, open_lo=True)
    from world.config import CLOCKS

    clock = _choice("clock", getattr(args, "clock", None), CLOCKS)
    if clock == "realtime" and getattr(args, "inprocess", False):
        raise UsageError("--clock realtime: not with --inprocess; accepted: --clock lockstep")
    scripts = _scripts(args.script)
    seed = 1 if seed is None else seed
    if scripts and args.mission is None:
        w = 12 if workers is None else workers
        g = 0 if guides is None else guides
        if w + g == 0:
            raise UsageError("--workers/--guides: no robots; accepted: at least one robot")
        cfg = _placed_config(w, g, seed, scripts)
        cfg["max_time"] = 60.0 if max_time is None else max_time
        cfg["world"] = {k: v for k, v in (("model", robot), ("loss", loss),
                                          ("checkpoint_every", every)) if v is not None}
    else:
        try:
            mission = load_mission(args.mission, shape=shape, workers=workers, guides=guides,
                                   robot=robot, loss=loss, max_time=max_time,
                                   checkpoint_every=every)
            cfg = mission.run_config(seed)
        except MissionError as exc:
            raise UsageError(str(exc)) from None
    if scripts:
        for r in cfg["robots"]:
            spec = scripts.get(r["role"], scripts.get("*"))
            if spec is not None:
                r["script"] = spec
            elif not r.get("script"):
                raise UsageError(f"--script: no script for role {r['role']!r}; accepted: SPEC or "
                                 f"{r['role']}=SPEC")
    if clock is not None:
        cfg["clock"] = clock
    if pack is None:
        from deploy.supervisor import default_pack

        pack = default_pack(len(cfg["robots"]), clock=cfg.get("clock") or "lockstep")
        if pack > 1 and not getattr(args, "inprocess", False):
            print(f"packing {pack} robots per host process ({len(cfg['robots'])} robots on "
                  f"{os.cpu_count()} cores; --pack 1 for one process per robot)", flush=True)
    try:
        resolve(cfg, pack=pack)  # full validation now, before any process starts
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    return cfg, pack


def progress_line(info: dict) -> str:
    def num(key: str) -> float:
        v = info.get(key)
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan

    st = info.get("states")
    states = ", ".join(f"{k} {v}" for k, v in sorted((st if isinstance(st, dict) else {}).items(),
                                                      key=str)) or "-"
    return (f"t = {num('time'):8.1f} s   robots {num('robots'):5.0f}   "
            f"{num('rsps'):9.0f} robot-steps/s   state: {states}")


# Exit codes of `smartswarm run` (docs/reliability.md, "Endings and exit codes").
EXIT_COMPLETED = 0      # every finishing robot done, none lost
EXIT_UNFINISHED = 1     # ended without completing: timeout, lost robots, stopped on request
EXIT_USAGE = 2          # bad input, nothing started
EXIT_DEGRADED = 3       # completed by the survivors: robots were lost
EXIT_FAILED = 4         # the run itself failed: a process crashed or was killed, hosts did not start
EXIT_INTERRUPTED = 130  # SIGINT or SIGTERM
FAILURES = ("world crashed", "world killed", "world exited", "world did not start",
            "supervisor", "hosts did not start", "host ", "the launcher")


def exit_code(summary: dict) -> int:
    """The exit code of a run with this summary (see the table above)."""
    reason = str(summary.get("reason", ""))
    if reason == "interrupted":
        return EXIT_INTERRUPTED
    if summary.get("completed"):
        return EXIT_DEGRADED if summary.get("degraded") else EXIT_COMPLETED
    return EXIT_FAILED if reason.startswith(FAILURES) else EXIT_UNFINISHED


def check_outputs(args: argparse.Namespace) -> None:
    """``--out``, ``--router`` and ``--zenoh-config`` usable, before anything starts; raises
    UsageError."""
    out = args.out
    if out is not None:
        if os.path.exists(out) and not os.path.isdir(out):
            raise UsageError(f"--out: {out!r} is a file; accepted: a directory (new or existing)")
        parent = out if os.path.isdir(out) else _existing_parent(out)
        if not os.access(parent, os.W_OK | os.X_OK):
            raise UsageError(f"--out: {out!r}: {parent!r} is not writable; accepted: a "
                             "directory you can write")
    routers = [args.router] if isinstance(args.router, str) else list(args.router or [])
    for endpoint in routers:
        from deploy.endpoints import EndpointError, check_endpoint

        try:
            check_endpoint(endpoint)
        except EndpointError as exc:
            raise UsageError(f"--router: {exc}") from None
    if len(set(routers)) < len(routers):
        raise UsageError(f"--router: {routers!r} names a router twice; accepted: distinct endpoints")
    n = int_arg("routers", getattr(args, "routers", None), 1, 1)
    if n > MAX_ROUTERS:
        raise UsageError(f"--routers: {n}; accepted: integers 1..{MAX_ROUTERS}")
    if n > 1 and (routers or getattr(args, "inprocess", False)):
        raise UsageError("--routers: embedded routers only; accepted: --routers without "
                         "--router and --inprocess (repeat --router for external ones)")
    if args.zenoh_config is not None:
        from deploy.endpoints import EndpointError, check_zenoh_config

        try:
            check_zenoh_config(args.zenoh_config)
        except EndpointError as exc:
            raise UsageError(f"--zenoh-config: {exc}") from None


def _existing_parent(path: str) -> str:
    """The nearest existing ancestor directory of ``path`` (the one a makedirs writes in)."""
    p = os.path.abspath(path)
    while not os.path.exists(p):
        p = os.path.dirname(p)
    if not os.path.isdir(p):
        raise UsageError(f"--out: {path!r}: {p!r} is a file; accepted: a directory path")
    return p


def print_summary(summary: dict, out_dir: str) -> None:
    keys = ("completed", "reason", "degraded", "lost", "clock", "sim_seconds", "steps",
            "wall_seconds", "cpu_seconds", "robots", "robot_steps_per_second", "missed_deadline_pct",
            "deadline_misses", "rejected", "resumed", "trajectory_sha256", "states", "distortion")
    print("summary:")
    for k in keys:
        if k in summary:
            print(f"  {k}: {summary[k]}")
    for line in formation_lines(summary, out_dir):
        print(f"  {line}")
    print(f"  recording: {out_dir}")


def formation_lines(summary: dict, out_dir: str) -> list[str]:
    """What the formation did, for a mission with guides: its arrival at the goals (m), its
    speed (m/s) and the shape check (agents.shapecheck) at the end of shaping and at the end."""
    lines = []
    arr = summary.get("arrival") or {}
    if arr.get("error") is not None:
        from world.metrics import arrival_way

        lines.append(f"arrival: the workers' centroid ended {arr['error']:.2f} m from its goal"
                     f"{arrival_way(arr.get('along'))} "
                     f"(largest over {len(arr.get('goals', []))} goal(s); tolerance "
                     f"{arr.get('tolerance')} m)")
    if summary.get("formation_speed") is not None:
        lines.append(f"formation_speed: {summary['formation_speed']:.4f} m/s")
    from agents.shapecheck import FORMED
    from deploy.experiments.table import left_behind, mission_shape, read_recording, shape_checks

    rec = read_recording(Path(out_dir))  # read once for both checks
    checks = shape_checks(rec)
    if all(math.isfinite(v) for v in checks.values()):
        shape = mission_shape(Path(out_dir)).split("/")[0]
        meaning = ("a circle's is about 1" if shape == "circle" else
                   f"a round cluster about 1, a {shape} formed above {FORMED}")
        lines.append(f"shape: lobe ratio {checks['lobes_shaped']:.2f} at the end of shaping, "
                     f"{checks['lobes_goal']:.2f} at the end ({meaning})")
    group = left_behind(rec)
    if group:
        n, sizes = sum(group["groups"]), group["groups"]
        lines.append(f"left_behind: {group['count']} of {n} workers outside the largest group at "
                     f"the end ({len(sizes)} group(s) linked within {group['link']:.2f} m, the "
                     f"bond reach; largest {sizes[0]})")
    return lines


def _resume(args: argparse.Namespace) -> int:
    """``--resume DIR``: the run in DIR from its checkpoint, to its end: in this process, or
    as processes if it ran so (``--inprocess``: in this process, its hosts kept apart)."""
    given = [f"--{k.replace('_', '-')}" for k in ("shape", "workers", "guides", "seed", "robot",
                                                  "loss", "max_time", "pack", "clock", "out",
                                                  "checkpoint_every", "router", "routers",
                                                  "zenoh_config")
             if getattr(args, k, None)] + (["MISSION"] if args.mission else []) + \
        (["--script"] if args.script else []) + (["--view"] if args.view else [])
    if given:
        raise UsageError(f"--resume: {given[0]} given; accepted: --resume DIR [--inprocess] "
                         "[--quiet] (the run's config is its checkpoint's)")
    from world import checkpoint
    from world.inprocess import run_inprocess

    out_dir = args.resume
    try:
        head = checkpoint.header(out_dir)
    except checkpoint.CheckpointError as exc:
        raise UsageError(f"--resume: {exc}") from None
    tty = sys.stdout.isatty()

    def show(info: dict) -> None:
        if not args.quiet:
            print(progress_line(info), end="\r" if tty else "\n", flush=True)

    cfg = head["config"]
    # a run of processes goes on as processes (its hosts as they were), unless --inprocess
    processes = head.get("mode") == checkpoint.PROCESSES and not args.inprocess
    where = (f"on {len(cfg['hosts'])} host process(es)" if processes else "in this process")
    print(f"run {cfg['run']}: {len(cfg['robots'])} robots {where}, resumed at "
          f"{head['step'] * cfg['dt']:.1f} s (step {head['step']}), out {out_dir}", flush=True)
    from world.environment import source

    before, now = (head.get("sources") or [{}])[-1], source()
    if before.get("sha256") != now["sha256"]:
        print(f"note: the code differs from the checkpoint's (git {before.get('git')} -> "
              f"{now['git']}); summary.json lists both under sources", flush=True)
    try:
        if processes:
            from deploy.supervisor import run

            # on one embedded router: the endpoints of the first session's routers are gone
            # (and the routers do not change the run)
            hosts = [{k: v for k, v in h.items() if k != "connect"} for h in cfg["hosts"]]
            summary = run({**cfg, "hosts": hosts}, out_dir, progress=show, resume=True)
        else:
            summary = run_inprocess(cfg, out_dir, progress=show, resume=True,
                                    split_hosts=head.get("mode") == checkpoint.PROCESSES)
    except checkpoint.CheckpointError as exc:
        raise UsageError(f"--resume: {exc}") from None
    except KeyboardInterrupt:
        with open(os.path.join(out_dir, "summary.json")) as f:
            summary = json.load(f)
    if tty and not args.quiet:
        print()
    print_summary(summary, out_dir)
    return exit_code(summary)


def main(args: argparse.Namespace) -> int:
    if getattr(args, "resume", None):
        return _resume(args)
    cfg, pack = build_config(args)
    check_outputs(args)
    from world.config import resolve

    resolved = resolve(cfg, pack=pack)
    out_dir = args.out or os.path.join("runs", f"{_time.strftime('%Y%m%d-%H%M%S')}-{resolved['run']}")
    tty = sys.stdout.isatty()

    def show(info: dict) -> None:
        if not args.quiet:
            print(progress_line(info), end="\r" if tty else "\n", flush=True)

    head = f"run {resolved['run']}: {len(resolved['robots'])} robots"

    from deploy.cmd_view import live_bridge

    view = live_bridge(args, resolved, out_dir)  # --view: checked before anything starts

    def announce(router: str) -> None:
        print(f"{head} on {len(resolved['hosts'])} host process(es), router {router}"
              + (f" (+ {len(args.router) - 1} more)" if args.router and len(args.router) > 1 else "")
              + (f" (+ {int(args.routers) - 1} embedded, linked)" if args.routers and int(args.routers) > 1 else "")
              + f", out {out_dir}", flush=True)
        if view is not None:
            print(f"viewer: {view.attach(router)}", flush=True)

    if args.inprocess:
        from world.inprocess import run_inprocess

        print(f"{head} in this process, out {out_dir}", flush=True)
        try:
            summary = run_inprocess(resolved, out_dir, progress=show)
        except KeyboardInterrupt:  # the driver has flushed the recording and summary.json
            with open(os.path.join(out_dir, "summary.json")) as f:
                summary = json.load(f)
    else:
        from deploy.supervisor import run

        try:
            routers = args.router or []
            summary = run(resolved, out_dir, router=routers[0] if routers else None,
                          host_routers=routers if len(routers) > 1 else None,
                          routers=int_arg("routers", args.routers, 1, 1),
                          zenoh_config=args.zenoh_config, progress=show, announce=announce)
        finally:
            if view is not None:
                view.close()
    if tty and not args.quiet:
        print()
    print_summary(summary, out_dir)
    return exit_code(summary)
