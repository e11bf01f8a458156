"""`smartswarm router [--listen EP] [--config FILE] [--connect EP ...]`: a zenoh router for a swarm.

The same embedded router ``smartswarm run`` opens, as a process of its own: on a base station
for robots on a LAN (``deploy/zenoh/lan-router.json5``, or TLS: ``secure-router.json5``), or in
tests; ``--connect`` links it to other routers (a swarm split over machines, each group of
hosts on its own router). A ``zenohd`` with the same config file is interchangeable. Runs until SIGINT/SIGTERM.
"""
from __future__ import annotations

import argparse
import signal
import threading


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "router", help="run a zenoh router for robots (base station, tests)",
        description="Open a zenoh router (multicast scouting off) and serve until "
        "SIGINT/SIGTERM. With --config, the JSON5 file decides everything but --listen.")
    p.add_argument("--listen", help="endpoint, e.g. tcp/0.0.0.0:7447 (default tcp/127.0.0.1:7447; "
                   "with --config: the file's listen/endpoints)")
    p.add_argument("--config", help="zenoh JSON5 config file (deploy/zenoh/*.json5)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="link to the router at ENDPOINT (repeatable): linked routers route "
                   "every key between their clients, for a swarm split over machines")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from deploy.cli import UsageError
    from deploy.endpoints import EndpointError, check_endpoint

    for endpoint in args.connect:
        try:
            check_endpoint(endpoint)
        except EndpointError as exc:
            raise UsageError(f"--connect: {exc}") from None
    from runtime.platform import signals
    from world.config import DEFAULT_CONNECT

    stopping = threading.Event()
    for sig in signals.SIGNALS:  # see deploy.robot: a thread started before the mask
        signal.signal(sig, lambda *_: stopping.set())
    signals.block()
    from runtime.platform.transport import Transport

    listen = args.listen or ("" if args.config else DEFAULT_CONNECT)
    tx = Transport.router(listen, args.config, peers=args.connect)
    try:
        watch = signals.SignalWatch(on_signal=stopping.set, poll=0.2)
        watch.start()
        print(f"router: listening on {listen or 'the config file endpoints'}"
              + (f", linked to {', '.join(args.connect)}" if args.connect else ""), flush=True)
        while not stopping.wait(0.2):  # wakes so a handler in this thread can run
            pass
        watch.stop()
    finally:
        tx.close()
    print("router: stopped", flush=True)
    return 0
