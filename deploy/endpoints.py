"""Checks of the zenoh options of the CLI (``--router``, ``--zenoh-config``) before anything starts.

A zenoh endpoint is ``<protocol>/<address>``; for the IP protocols the address is
``host:port`` with a port in 1..65535. zenoh itself parses the endpoint and the JSON5 file, so
what passes here is what the world and the hosts will be able to open.
"""
from __future__ import annotations

import json
import os
import re

IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
OTHER_PROTOCOLS = ("unixsock-stream", "unixpipe", "serial", "vsock")
_HOST_PORT = re.compile(r"^(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9_.-]+):(\d+)$")


class EndpointError(ValueError):
    """An unusable endpoint or zenoh config file (one-line message)."""


def _zenoh_message(exc: Exception) -> str:
    """zenoh's error text, first line, without the location in zenoh's sources."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return re.sub(r" at \S+\.rs:\d+\.?", "", text)


def check_endpoint(endpoint: str) -> None:
    """Raise :class:`EndpointError` unless ``endpoint`` is a zenoh endpoint we can connect to."""
    accepted = (f"accepted: <protocol>/<address>, protocol one of "
                f"{', '.join(IP_PROTOCOLS + OTHER_PROTOCOLS)}, e.g. tcp/127.0.0.1:7447")
    proto, slash, addr = endpoint.partition("/")
    if not slash or not addr or proto not in IP_PROTOCOLS + OTHER_PROTOCOLS:
        raise EndpointError(f"{endpoint!r}; {accepted}")
    if proto in IP_PROTOCOLS:
        m = _HOST_PORT.match(addr.split("?", 1)[0].split("#", 1)[0])
        if m is None or not 1 <= int(m.group(2)) <= 65535:
            raise EndpointError(f"{endpoint!r}: expected {proto}/<host>:<port 1..65535>; "
                                f"{accepted}")
    import zenoh

    try:
        zenoh.Config().insert_json5("connect/endpoints", json.dumps([endpoint]))
    except Exception as exc:  # zenoh.ZError
        raise EndpointError(f"{endpoint!r}: {_zenoh_message(exc)}; {accepted}") from None


def check_zenoh_config(path: str) -> None:
    """Raise :class:`EndpointError` unless ``path`` is a readable zenoh JSON5 config."""
    if not os.path.isfile(path):
        raise EndpointError(f"{path!r}: no such file; accepted: a zenoh JSON5 config file")
    if not os.access(path, os.R_OK):
        raise EndpointError(f"{path!r}: not readable; accepted: a zenoh JSON5 config file")
    import zenoh

    try:
        zenoh.Config.from_file(path)
    except Exception as exc:  # zenoh.ZError
        raise EndpointError(f"{path!r}: not a zenoh config ({_zenoh_message(exc)})") from None
