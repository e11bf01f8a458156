"""`smartswarm world --bridge --mission FILE`: record a run of physical (or fake) robots.

The bridge world (``world.bridge``) has no physics: it waits for every robot process of the
mission, starts them together, records their poses (ground truth where a source publishes it,
else their odometry) and events in the usual recording, prints the progress line, and writes
the same ``summary.json`` as a simulated run. Exit code 0 when the mission completed, 1 when
not, 130 when interrupted, 2 on bad input.
"""
from __future__ import annotations

import argparse
import os
import time as _time

from deploy.cli import UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "world", help="the world of a physical run: --bridge records the robots' poses",
        description="Run the world of a deployment. With --bridge (the only mode: a simulated "
        "world is started by `smartswarm run`): no physics; wait for the mission's robot "
        "processes, record ground truth, compute the metrics, print progress. Units: m, s.")
    p.add_argument("--bridge", action="store_true", help="bridge to real robots (required)")
    p.add_argument("--mission", required=True, help="mission TOML file or shipped mission name")
    p.add_argument("--router", help="swarm router endpoint (default tcp/127.0.0.1:7447)")
    p.add_argument("--zenoh-config", help="zenoh JSON5 config file for this session")
    p.add_argument("--run", help="run id shared with the robots (default: from the mission name)")
    p.add_argument("--seed", help="run seed the robots use too (integer >= 0, default: the mission's)")
    p.add_argument("--out", help="output directory (default runs/<time>-<run id>)")
    p.add_argument("--lost-after", default="30", help="s without news before a robot is lost (default 30)")
    p.add_argument("--startup-timeout", default="300", help="s to wait for every robot (default 300)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=main)


def _seconds(name: str, raw: str) -> float:
    from deploy.cmd_run import _float

    return float(_float(name, raw, 0.0, open_lo=True))  # type: ignore[arg-type]


def main(args: argparse.Namespace) -> int:
    from agents.missions import MissionError
    from deploy.cli import int_arg
    from deploy.cmd_run import print_summary, progress_line
    from deploy.robot import mission_config
    from world.bridge import run_bridge
    from world.config import DEFAULT_CONNECT, ConfigError

    if not args.bridge:
        raise UsageError("--bridge: required (a simulated world runs under `smartswarm run`); "
                         "accepted: --bridge")
    from runtime.platform import auth

    lost_after = _seconds("lost-after", args.lost_after)
    startup = _seconds("startup-timeout", args.startup_timeout)
    seed = int_arg("seed", args.seed, 0)
    try:
        cfg = mission_config(args.mission, run=args.run, seed=seed)
    except (MissionError, ConfigError) as exc:
        raise UsageError(str(exc)) from None
    try:
        auth.key_from_env()  # the lab's secret: the bridge checks the robots' acts with it
    except auth.AuthError as exc:
        raise UsageError(f"{exc}; for a bridge, set it to the lab's secret (docs/robots.md)") from None
    connect = args.router or DEFAULT_CONNECT
    out_dir = args.out or os.path.join("runs", f"{_time.strftime('%Y%m%d-%H%M%S')}-{cfg['run']}")
    print(f"bridge {cfg['run']}: waiting for {len(cfg['robots'])} robots on {connect}, "
          f"out {out_dir}", flush=True)

    def show(info: dict) -> None:
        if not args.quiet:
            print(progress_line(info), flush=True)

    summary = run_bridge(cfg, out_dir, connect=connect, zenoh_config=args.zenoh_config,
                         startup_timeout=startup, lost_after=lost_after, progress=show)
    print_summary(summary, out_dir)
    if summary.get("reason") == "interrupted":
        return 130
    return 0 if summary.get("completed") else 1
