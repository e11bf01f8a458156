"""`smartswarm robot --id ID --mission FILE ...`: run one robot's script on a robot's computer.

The mission (the same file every robot and the bridge world get) gives the robot its role,
script, parameters and starting pose; ``--config FILE`` (TOML) gives the robot computer's
settings, and flags override it. See ``deploy.robot`` for what the process does, and
docs/robots.md for a deployment step by step.

Config file keys (all optional; SI units): ``run`` (run id, letters and digits; default: the
mission name's), ``router`` (endpoint, default ``tcp/127.0.0.1:7447``), ``zenoh_config`` (a
zenoh JSON5 file for the swarm session: TLS, ...), ``driver`` (sim, zenoh, ros2),
``driver_connect`` (the robot stack's router endpoint; default: the swarm router),
``driver_zenoh_config``, ``frame`` (world, start: the odometry frame), ``namespace`` (ros2),
``router_grace`` (s), ``odom_timeout`` (s), ``start`` (world, now), ``status_every`` (s),
``stale`` (s a neighbour's beacon stays), ``seed``.
"""
from __future__ import annotations

import argparse
import math
import tomllib
from dataclasses import fields

from deploy.cli import UsageError, int_arg

_NUMS = {"router_grace": 0.0, "odom_timeout": 0.0, "status_every": 0.0, "stale": 0.0}


def register(subparsers: argparse._SubParsersAction) -> None:
    from deploy.drivers import DRIVERS

    p = subparsers.add_parser(
        "robot", help="run one robot's script on this computer (a physical or fake robot)",
        description="Run one robot of a mission: its script as the only VM of this process, "
        "stepping on its own 10 Hz clock, pose from the driver, commands (m/s, robot frame) to "
        "it; state printed once a second; exits on SIGINT/SIGTERM, at the run's end or when "
        "the router is gone longer than router_grace s (wheels stopped first).")
    p.add_argument("--id", required=True, help="this robot's id in the mission (integer >= 0)")
    p.add_argument("--mission", required=True, help="mission TOML file or shipped mission name")
    p.add_argument("--role", help="expected role (worker, guide): refuse to start if the "
                   "mission gives this id another role")
    p.add_argument("--router", help="swarm router endpoint, e.g. tcp/192.0.2.1:7447")
    p.add_argument("--driver", help=f"robot driver: {', '.join(DRIVERS)} (default zenoh)")
    p.add_argument("--config", help="robot computer settings (TOML; keys in `pydoc deploy.cmd_robot`)")
    p.add_argument("--run", help="run id shared by the swarm (default: from the mission name)")
    p.add_argument("--start", help="world (default: wait for the bridge world) or now")
    p.set_defaults(func=main)


def load_options(path: str | None) -> dict:
    """The settings of a robot config file, checked; raises UsageError naming the key."""
    from deploy.drivers import DRIVERS, FRAMES
    from deploy.robot import STARTS, RobotOptions

    if path is None:
        return {}
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except OSError as exc:
        raise UsageError(f"--config: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"--config: {path} is not valid TOML: {exc}") from None
    known = [f.name for f in fields(RobotOptions)] + ["seed"]
    for key, value in raw.items():
        if key not in known:
            raise UsageError(f"--config {path}: {key}: unknown key; accepted: {', '.join(known)}")
        if key in _NUMS:
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not math.isfinite(value) or value <= 0):
                raise UsageError(f"--config {path}: {key}: {value!r}; accepted: seconds > 0")
            raw[key] = float(value)
        elif key == "seed":
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise UsageError(f"--config {path}: seed: {value!r}; accepted: integers >= 0")
        elif not isinstance(value, str):
            raise UsageError(f"--config {path}: {key}: expected a string, got {value!r}")
    for key, accepted in (("driver", DRIVERS), ("frame", FRAMES), ("start", STARTS)):
        if key in raw and raw[key] not in accepted:
            raise UsageError(f"--config {path}: {key}: {raw[key]!r}; accepted: {', '.join(accepted)}")
    return raw


def main(args: argparse.Namespace) -> int:
    from agents.missions import MissionError
    from deploy.drivers import DRIVERS
    from deploy.robot import STARTS, RobotOptions, mission_config, run_robot
    from world.config import DEFAULT_CONNECT, ConfigError

    from runtime.platform import auth

    rid = int_arg("id", args.id, 0)
    raw = load_options(args.config)
    for flag, accepted in (("driver", DRIVERS), ("start", STARTS)):
        v = getattr(args, flag)
        if v is not None and v not in accepted:
            raise UsageError(f"--{flag}: {v!r}; accepted: {', '.join(accepted)}")
        if v is not None:
            raw[flag] = v
    if args.router is not None:
        raw["router"] = args.router
    if args.run is not None:
        raw["run"] = args.run
    seed = raw.pop("seed", None)
    try:
        cfg = mission_config(args.mission, run=raw.get("run"), seed=seed)
    except (MissionError, ConfigError) as exc:
        raise UsageError(str(exc)) from None
    raw["run"] = cfg["run"]
    raw.setdefault("router", DEFAULT_CONNECT)
    entry = next((r for r in cfg["robots"] if int(r["id"]) == rid), None)
    if entry is None:
        ids = ", ".join(str(r["id"]) for r in cfg["robots"])
        raise UsageError(f"--id: {rid} is not a robot of the mission; accepted: {ids}")
    if args.role is not None and args.role != entry["role"]:
        raise UsageError(f"--role: {args.role!r}, but the mission makes robot {rid} a "
                         f"{entry['role']!r}; accepted: {entry['role']}")
    if raw.get("driver") == "ros2":
        try:
            import deploy.ros2  # noqa: F401 - needs the [ros2] extra
        except ImportError as exc:
            raise UsageError(f"--driver ros2: {exc}; install the extra: pip install "
                             "'smartswarm[ros2]'") from None
    try:
        auth.key_from_env()  # the lab's secret: the robot seals its acts with it
    except auth.AuthError as exc:
        raise UsageError(f"{exc}; on a robot, set it to the lab's secret (docs/robots.md)") from None
    return run_robot(cfg, rid, RobotOptions(**raw))

