"""`smartswarm fake-robot --mission FILE [--ids LIST]`: fake Khepera IV robots for tests.

Starts the mission's robots (all, or ``--ids``) at their starting poses as fake robots
(``deploy.fakerobot``) on one zenoh session, speaking the ``zenoh`` drive keys or ``ros2``,
until SIGINT/SIGTERM. ``--listen`` opens a router of its own (a robot's local router: the
robot process's driver then connects there), else ``--connect`` joins one.
"""
from __future__ import annotations

import argparse
import signal
import threading

from deploy.cli import UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "fake-robot", help="simulate Khepera-like robots behind the zenoh/ros2 drive keys",
        description="Fake differential-drive robots (wheel speed limit --vmax m/s, Buzz goto "
        "wheel mapping) that take velocity commands and publish odometry with configurable "
        "noise, drift, latency and dropouts, plus their true pose. Units: m, s, rad.")
    p.add_argument("--mission", required=True, help="mission TOML file or shipped name (starting poses)")
    p.add_argument("--ids", default="all", help="comma-separated robot ids, or all (default)")
    p.add_argument("--protocol", default="zenoh", help="zenoh (default) or ros2")
    p.add_argument("--connect", help="router endpoint to join (default tcp/127.0.0.1:7447)")
    p.add_argument("--listen", help="open a router of its own on this endpoint instead")
    p.add_argument("--rate", default="20", help="steps and odometry messages per second (default 20)")
    p.add_argument("--vmax", default="0.10", help="wheel speed limit, m/s (default 0.10)")
    p.add_argument("--noise", default="0", help="wheel speed noise std, m/s (default 0)")
    p.add_argument("--drift", default="0", help="right wheel scale error, fraction (default 0)")
    p.add_argument("--latency", default="0", help="odometry delay, s (default 0)")
    p.add_argument("--dropout", default="0", help="odometry drop probability, 0..1 (default 0)")
    p.add_argument("--frame", default="world", help="odometry frame: world (default) or start")
    p.add_argument("--namespace", default="robot{id}", help="ros2: namespace per robot "
                   "(default robot{id})")
    p.add_argument("--seed", default="0", help="noise seed (integer >= 0)")
    p.set_defaults(func=main)


def _num(name: str, raw: str, lo: float, hi: float | None = None, open_lo: bool = False) -> float:
    from deploy.cmd_run import _float

    return float(_float(name, raw, lo, hi, open_lo))  # type: ignore[arg-type]


def main(args: argparse.Namespace) -> int:
    from agents.missions import MissionError
    from deploy.cli import int_arg
    from deploy.fakerobot import PROTOCOLS, FakeLab
    from deploy.robot import mission_config
    from runtime.platform import signals
    from world.config import DEFAULT_CONNECT, ConfigError

    nums = {n: _num(n, getattr(args, n), 0.0, open_lo=n in ("rate", "vmax"))
            for n in ("rate", "vmax", "noise", "drift", "latency")}
    dropout = _num("dropout", args.dropout, 0.0, 1.0)
    seed = int_arg("seed", args.seed, 0)
    if args.protocol not in PROTOCOLS:
        raise UsageError(f"--protocol: {args.protocol!r}; accepted: {', '.join(PROTOCOLS)}")
    if args.frame not in ("world", "start"):
        raise UsageError(f"--frame: {args.frame!r}; accepted: world, start")
    if args.listen and args.connect:
        raise UsageError("--listen/--connect: give one; accepted: --listen EP or --connect EP")
    try:
        cfg = mission_config(args.mission, run="fake")
    except (MissionError, ConfigError) as exc:
        raise UsageError(str(exc)) from None
    starts = {int(r["id"]): (float(r["x"]), float(r["y"]), float(r["theta"])) for r in cfg["robots"]}
    if args.ids != "all":
        try:
            ids = [int(x) for x in args.ids.split(",")]
        except ValueError:
            ids = [-1]
        bad = [i for i in ids if i not in starts]
        if bad:
            raise UsageError(f"--ids: {args.ids!r}; accepted: all or comma-separated ids of "
                             f"{', '.join(map(str, starts))}")
        starts = {i: starts[i] for i in ids}
    if args.protocol == "ros2":
        try:
            import deploy.ros2  # noqa: F401 - needs the [ros2] extra
        except ImportError as exc:
            raise UsageError(f"--protocol ros2: {exc}; install the extra: pip install "
                             "'smartswarm[ros2]'") from None
    stopping = threading.Event()
    for sig in signals.SIGNALS:  # see deploy.robot: a thread started before the mask
        signal.signal(sig, lambda *_: stopping.set())
    signals.block()
    from runtime.platform.transport import Transport

    tx = (Transport.router(args.listen) if args.listen
          else Transport.client(args.connect or DEFAULT_CONNECT))
    try:
        lab = FakeLab(tx, starts, protocol=args.protocol, dropout=dropout, frame=args.frame,
                      seed=seed, namespaces={i: args.namespace.format(id=i) for i in starts},
                      ros_connect=args.listen or args.connect or DEFAULT_CONNECT, **nums)
        watch = signals.SignalWatch(on_signal=stopping.set, poll=0.2)
        watch.start()
        where = f"listening on {args.listen}" if args.listen else f"on {args.connect or DEFAULT_CONNECT}"
        print(f"fake-robot: {len(starts)} robot(s) {sorted(starts)} ({args.protocol}) {where}",
              flush=True)
        try:
            lab.run(stopping)
        finally:
            lab.close()
        watch.stop()
        commands = sum(r.commands for r in lab.robots.values())
        print(f"fake-robot: stopped; odometry published {lab.published}, dropped {lab.dropped}, "
              f"commands {commands}, malformed commands {lab.malformed}", flush=True)
    finally:
        tx.close()
    return 0
