"""`smartswarm view DIR`: the web viewer of a recording, or of a live run with ``--router``.

Serves the viewer page on localhost (the URL is printed) until Ctrl-C. With ``--router`` it
attaches to a swarm running on that zenoh router (the run given by ``--run``, else the only one
there; DIR, optional, is then that run's out dir, for its config: roles and mission) and shows
it live. ``--screenshot FILE`` instead renders the recording at ``--time`` s in headless
Chromium, saves a PNG and exits.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time as _time

from deploy.cli import UsageError, int_arg

DEFAULT_PORT = 8765


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "view", help="web viewer of a recording, or of a live run (--router)",
        description="Serve the viewer page of a recording (DIR) on 127.0.0.1 until Ctrl-C, or "
        "with --router of a swarm running on that zenoh router; --screenshot saves a PNG of the "
        "recording at --time and exits. Positions in m, time in s (simulated).")
    p.add_argument("dir", nargs="?", default=None, help="a run's out dir (trajectory.csv, ...)")
    p.add_argument("--port", help=f"TCP port on 127.0.0.1 (default {DEFAULT_PORT}; 0: any free)")
    p.add_argument("--router", help="attach to the live run on this zenoh router, e.g. "
                   "tcp/127.0.0.1:7447")
    p.add_argument("--run", help="with --router: the run id (default: the only run there)")
    p.add_argument("--screenshot", metavar="FILE", help="save a PNG of the recording and exit")
    p.add_argument("--time", help="with --screenshot: simulated time to show, s (default: the end)")
    p.add_argument("--size", default="1280x800", help="with --screenshot: WIDTHxHEIGHT px")
    p.set_defaults(func=main)


def _read_config(path: str) -> dict:
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError) as exc:
        raise UsageError(f"DIR: cannot read {path}: {exc}") from None


def _size(raw: str) -> tuple[int, int]:
    w, x, h = raw.partition("x")
    try:
        out = int(w), int(h)
    except ValueError:
        out = (0, 0)
    if not x or min(out) < 100 or max(out) > 8000:
        raise UsageError(f"--size: {raw!r}; accepted: WIDTHxHEIGHT, 100..8000 px each")
    return out


def serve_forever(server: object, what: str) -> int:
    url = server.start()  # type: ignore[attr-defined]
    print(f"viewer: {url} ({what}); Ctrl-C to stop", flush=True)
    try:
        while True:
            _time.sleep(0.5)
    except KeyboardInterrupt:
        return 0
    finally:
        server.stop()  # type: ignore[attr-defined]


def main(args: argparse.Namespace) -> int:
    port = int_arg("port", args.port, 0, DEFAULT_PORT)
    if port > 65535:
        raise UsageError(f"--port: {port}; accepted: 0..65535")
    try:
        from deploy.viewer.server import ViewerServer
    except ModuleNotFoundError as exc:
        raise UsageError(f"the viewer needs {exc.name}: pip install 'smartswarm[view]'") from None
    if args.router:
        if args.screenshot:
            raise UsageError("--screenshot: only of a recording; accepted: DIR without --router")
        return _live(args, port, ViewerServer)
    if args.dir is None:
        raise UsageError("DIR: required (a run's out dir), or --router for a live run")
    if not os.path.isfile(os.path.join(args.dir, "trajectory.csv")):
        raise UsageError(f"DIR: {args.dir} holds no trajectory.csv (a run's out dir is expected)")
    from deploy.viewer.data import RecordingView
    from world.metrics import RecordingError

    try:
        source = RecordingView(args.dir)
    except RecordingError as exc:
        raise UsageError(f"DIR: {exc}") from None
    if args.screenshot:
        return _screenshot(args, source, ViewerServer)
    if args.time is not None:
        raise UsageError("--time: only with --screenshot (in the page: the timeline, or ?t=S)")
    return serve_forever(ViewerServer(source, port), f"recording {args.dir}")


def _screenshot(args: argparse.Namespace, source: object, server_cls: type) -> int:
    from deploy.viewer.browser import BrowserError, screenshot

    width, height = _size(args.size)
    t = None
    if args.time is not None:
        try:
            t = float(args.time)
        except ValueError:
            t = -1.0
        if not t >= 0:
            raise UsageError(f"--time: {args.time!r}; accepted: seconds >= 0")
    times = source.rec.times  # type: ignore[attr-defined]
    if len(times) == 0:
        raise UsageError(f"DIR: {args.dir} has an empty trajectory.csv")
    t = float(times[-1]) if t is None else t
    server = server_cls(source, 0)
    url = server.start()
    try:
        screenshot(f"{url}?t={t}", args.screenshot, width, height)
    except BrowserError as exc:
        raise UsageError(f"--screenshot: {exc}") from None
    finally:
        server.stop()
    print(f"screenshot: {args.screenshot} (t = {t:.1f} s)", file=sys.stderr)
    return 0


def _live(args: argparse.Namespace, port: int, server_cls: type) -> int:
    from deploy.viewer.live import EventsTail, LiveFeed, find_runs
    from runtime.platform.transport import Transport

    config = _read_config(os.path.join(args.dir, "config.json")) if args.dir else None
    try:
        tx = Transport.client(args.router)
    except Exception as exc:
        raise UsageError(f"--router: cannot connect to {args.router!r}: {str(exc).split('  at ')[0]}") from None
    try:
        run = args.run or (config or {}).get("run")
        if not run:
            runs = find_runs(tx)
            if len(runs) != 1:
                raise UsageError(f"--run: {'no run' if not runs else 'several runs'} on {args.router}"
                                 f"{': ' + ', '.join(runs) if runs else ''}; accepted: a run id")
            run = runs[0]
        events = os.path.join(args.dir, "events.jsonl") if args.dir else None
        tail = EventsTail(events) if events and os.path.isfile(events) else None
        feed = LiveFeed(tx, run, config, events=tail)
        if config is None:
            feed.seed()
        try:
            return serve_forever(server_cls(feed, port), f"live run {run} on {args.router}")
        finally:
            feed.close()
    finally:
        tx.close()


def live_bridge(args: argparse.Namespace, cfg: dict, out_dir: str) -> object | None:
    """`smartswarm run --view [--view-port P]`: the live viewer's bridge
    (``deploy.viewer.bridge.LiveBridge``) for run config ``cfg`` recorded in ``out_dir``, else
    None; raises UsageError on bad flags or a port in use."""
    if not getattr(args, "view", False):
        if getattr(args, "view_port", None) is not None:
            raise UsageError("--view-port: only with --view")
        return None
    if args.inprocess:
        raise UsageError("--view: not with --inprocess (the viewer reads the run's zenoh "
                         "traffic); accepted: a run over zenoh, or `smartswarm view DIR` after it")
    port = int_arg("view-port", args.view_port, 0, DEFAULT_PORT)
    if port > 65535:
        raise UsageError(f"--view-port: {port}; accepted: 0..65535")
    if port:
        import socket

        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                raise UsageError(f"--view-port: {port} is in use; accepted: a free port, "
                                 "or 0 for any") from None
    try:
        from deploy.viewer.bridge import LiveBridge
    except ModuleNotFoundError as exc:
        raise UsageError(f"--view needs {exc.name}: pip install 'smartswarm[view]'") from None
    return LiveBridge(cfg, port, out_dir, zenoh_config=args.zenoh_config)
