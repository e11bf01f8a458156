"""`smartswarm tap [KEYEXPR]`: print live zenoh traffic, decoded from msgpack.

Subscribes to KEYEXPR (default ``smartswarm/**``: every run on the router) and prints one
line per sample: the key and the decoded payload, with packed arrays shown as their length in
bytes (``<48 B>``) and long lists shortened. Stops on Ctrl-C, after ``--count`` samples or
after ``--timeout`` seconds.
"""
from __future__ import annotations

import argparse
import sys
import time as _time
from typing import Any

import msgpack

from deploy.cli import UsageError

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
MAX_ITEMS = 8  # list entries shown before "..."


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("tap", help="print live traffic of a run, decoded from msgpack",
                              description=__doc__.split("\n")[0])
    p.add_argument("keyexpr", nargs="?", default="smartswarm/**",
                   help="zenoh key expression (default smartswarm/**)")
    p.add_argument("--router", default=DEFAULT_ROUTER, help=f"router endpoint (default {DEFAULT_ROUTER})")
    p.add_argument("--count", type=str, default=None, help="stop after this many samples")
    p.add_argument("--timeout", type=str, default=None, help="stop after this many seconds")
    p.set_defaults(func=main)


def shorten(obj: Any) -> Any:
    """A printable view: bytes as their size, long lists cut, maps recursively."""
    if isinstance(obj, (bytes, bytearray)):
        return f"<{len(obj)} B>"
    if isinstance(obj, dict):
        return {k: shorten(v) for k, v in obj.items()}
    if isinstance(obj, list):
        head = [shorten(v) for v in obj[:MAX_ITEMS]]
        return head + ([f"... {len(obj) - MAX_ITEMS} more"] if len(obj) > MAX_ITEMS else [])
    return obj


def render(key: str, payload: bytes) -> str:
    """One line for a sample."""
    tag = ""
    try:
        body: Any = shorten(msgpack.unpackb(payload, raw=False, strict_map_key=False))
    except msgpack.ExtraData as extra:  # a sealed message: the body, then its tag
        body = shorten(extra.unpacked)
        tag = f" +{len(extra.extra)} B tag"
    except Exception:
        body = f"<{len(payload)} B, not msgpack>"
    return f"{key}: {body}{tag}"


def _positive(name: str, raw: str | None, kind: type) -> Any:
    if raw is None:
        return None
    try:
        v = kind(raw)
    except ValueError:
        v = -1
    if v <= 0:
        raise UsageError(f"--{name}: {raw!r}; accepted: a number > 0")
    return v


def main(args: argparse.Namespace) -> int:
    count = _positive("count", args.count, int)
    timeout = _positive("timeout", args.timeout, float)
    if not args.keyexpr or args.keyexpr.startswith("/") or args.keyexpr.endswith("/"):
        raise UsageError(f"keyexpr: {args.keyexpr!r}; accepted: a zenoh key expression like smartswarm/**")
    from runtime.platform.transport import Transport

    try:
        tx = Transport.client(args.router)
    except Exception as exc:
        raise UsageError(f"--router: cannot connect to {args.router!r}: {str(exc).split('  at ')[0]}") from None
    seen = 0
    end = None if timeout is None else _time.monotonic() + timeout
    try:
        sub = tx.subscribe(args.keyexpr)
        while count is None or seen < count:
            left = None if end is None else end - _time.monotonic()
            if left is not None and left <= 0:
                break
            got = sub.recv(timeout=0.2 if left is None else min(left, 0.2))
            if got is None:
                continue
            seen += 1
            print(render(*got), flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        tx.close()
    print(f"{seen} samples", file=sys.stderr)
    return 0
