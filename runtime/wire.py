"""The lockstep wire format (CONTRACTS.md section 4): tick (world -> host) and act (host -> world).

One msgpack map per host per step each way, ``"v": 1``. Arrays travel as packed little-endian
bytes (int32 ids, float32 poses, distances, azimuths and commands) so a host decodes a whole
batch with a few ``numpy.frombuffer`` calls. Every decoder validates its input and raises
:class:`WireError` (a ``ValueError``) with a one-line message; receivers count and drop such
messages.

Both the zenoh world and the in-process driver go through this codec, so a VM sees exactly the
same (float32-rounded) numbers whichever way it runs: that is what makes per-process, packed
and in-process runs identical bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import math

import msgpack
import numpy as np

VERSION = 1
_I32 = np.dtype("<i4")
_F32 = np.dtype("<f4")


class WireError(ValueError):
    """A malformed lockstep message."""


@dataclass
class TickBatch:
    """One host's tick: what the world tells its robots at step ``t``.

    ``pose`` is float32 (n, 3) x, y (m), theta (rad); a NaN row means no localization.
    ``nbr`` holds per robot (ids int32, dist float32 m, azi float32 rad), ``inbox`` per robot
    the raw packets heard (ordered by sender id).
    """

    t: int
    time: float
    ids: np.ndarray
    pose: np.ndarray
    nbr: list[tuple[np.ndarray, np.ndarray, np.ndarray]]
    inbox: list[list[bytes]]
    dead: list[int] = field(default_factory=list)
    stop: bool = False


@dataclass
class ActBatch:
    """One host's answer for step ``t``; ``cmd`` is float32 (n, 2) robot-frame m/s."""

    t: int
    host: str
    ids: np.ndarray
    cmd: np.ndarray
    pkt: list[bytes | None]
    status: list[dict | None]
    events: list[list[Any]] = field(default_factory=list)
    done: list[list[Any]] = field(default_factory=list)
    errors: list[list[Any]] = field(default_factory=list)


def _unpack(data: bytes, what: str) -> dict:
    try:
        msg = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated types
        raise WireError(f"{what}: not msgpack ({type(exc).__name__})") from None
    if not isinstance(msg, dict):
        raise WireError(f"{what}: expected a map, got {type(msg).__name__}")
    if msg.get("v") != VERSION:
        raise WireError(f"{what}.v: {msg.get('v')!r}, accepted: {VERSION}")
    return msg


def _array(msg: dict, key: str, dtype: np.dtype, shape: tuple[int, ...], what: str) -> np.ndarray:
    raw = msg.get(key)
    if not isinstance(raw, (bytes, bytearray)):
        raise WireError(f"{what}.{key}: expected bytes")
    n = math.prod(shape)
    if len(raw) != n * dtype.itemsize:
        raise WireError(f"{what}.{key}: {len(raw)} bytes, expected {n * dtype.itemsize}")
    return np.frombuffer(raw, dtype=dtype).reshape(shape)


def _list(msg: dict, key: str, n: int | None, what: str) -> list:
    val = msg.get(key)
    if not isinstance(val, list) or (n is not None and len(val) != n):
        raise WireError(f"{what}.{key}: expected a list" + (f" of {n}" if n is not None else ""))
    return val


def _int(msg: dict, key: str, what: str) -> int:
    val = msg.get(key)
    if not isinstance(val, int) or isinstance(val, bool):
        raise WireError(f"{what}.{key}: expected an integer")
    return val


def _header(data: bytes, what: str) -> tuple[dict, int, np.ndarray]:
    """The map, step and robot ids common to ticks and acts."""
    msg = _unpack(data, what)
    t = _int(msg, "t", what)
    raw_ids = msg.get("ids")
    if not isinstance(raw_ids, bytes) or len(raw_ids) % 4:
        raise WireError(f"{what}.ids: expected int32 bytes")
    return msg, t, np.frombuffer(raw_ids, dtype=_I32)


def encode_tick(b: TickBatch) -> bytes:
    """Pack one host's tick."""
    return msgpack.packb(
        {
            "v": VERSION,
            "t": int(b.t),
            "time": float(b.time),
            "ids": np.ascontiguousarray(b.ids, dtype=_I32).tobytes(),
            "pose": np.ascontiguousarray(b.pose, dtype=_F32).tobytes(),
            "nbr": [
                [
                    np.ascontiguousarray(i, dtype=_I32).tobytes(),
                    np.ascontiguousarray(d, dtype=_F32).tobytes(),
                    np.ascontiguousarray(a, dtype=_F32).tobytes(),
                ]
                for i, d, a in b.nbr
            ],
            "inbox": [list(pk) for pk in b.inbox],
            "dead": [int(d) for d in b.dead],
            "stop": bool(b.stop),
        },
        use_bin_type=True,
    )


def decode_tick(data: bytes) -> TickBatch:
    """Unpack and validate one host's tick; raises :class:`WireError`."""
    w = "tick"
    msg, t, ids = _header(data, w)
    n = len(ids)
    tm = msg.get("time")
    if not isinstance(tm, float):
        raise WireError(f"{w}.time: expected a float (s)")
    pose = _array(msg, "pose", _F32, (n, 3), w)
    nbr = []
    for entry in _list(msg, "nbr", n, w):
        if not (isinstance(entry, list) and len(entry) == 3):
            raise WireError(f"{w}.nbr: expected [ids, dist, azi] per robot")
        i, d, a = entry
        if not all(isinstance(x, bytes) for x in entry) or len(i) % 4 or not len(i) == len(d) == len(a):
            raise WireError(f"{w}.nbr: arrays of unequal or odd length")
        nbr.append((np.frombuffer(i, _I32), np.frombuffer(d, _F32), np.frombuffer(a, _F32)))
    inbox = _list(msg, "inbox", n, w)
    for pk in inbox:
        if not isinstance(pk, list) or not all(isinstance(p, bytes) for p in pk):
            raise WireError(f"{w}.inbox: expected a list of packets (bytes) per robot")
    dead = _list(msg, "dead", None, w)
    if not all(isinstance(d, int) for d in dead):
        raise WireError(f"{w}.dead: expected robot ids")
    stop = msg.get("stop")
    if not isinstance(stop, bool):
        raise WireError(f"{w}.stop: expected true or false")
    return TickBatch(t, tm, ids, pose, nbr, inbox, dead, stop)


def encode_act(b: ActBatch) -> bytes:
    """Pack one host's answer."""
    return msgpack.packb(
        {
            "v": VERSION,
            "t": int(b.t),
            "host": b.host,
            "ids": np.ascontiguousarray(b.ids, dtype=_I32).tobytes(),
            "cmd": np.ascontiguousarray(b.cmd, dtype=_F32).tobytes(),
            "pkt": b.pkt,
            "status": b.status,
            "events": b.events,
            "done": b.done,
            "errors": b.errors,
        },
        use_bin_type=True,
        default=_plain,
    )


def _plain(obj: Any) -> Any:
    """msgpack fallback: numpy scalars and arrays, sets and tuples as plain values."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    return str(obj)


def decode_act(data: bytes) -> ActBatch:
    """Unpack and validate one host's answer; raises :class:`WireError`."""
    w = "act"
    msg, t, ids = _header(data, w)
    n = len(ids)
    host = msg.get("host")
    if not isinstance(host, str):
        raise WireError(f"{w}.host: expected a string")
    cmd = _array(msg, "cmd", _F32, (n, 2), w)
    pkt = _list(msg, "pkt", n, w)
    for p in pkt:
        if p is not None and type(p) is not bytes:
            raise WireError(f"{w}.pkt: expected bytes or nil per robot")
    status = _list(msg, "status", n, w)
    for st in status:
        if st is not None and type(st) is not dict:
            raise WireError(f"{w}.status: expected a map or nil per robot")
    events = _list(msg, "events", None, w)
    if not all(isinstance(e, list) and len(e) == 3 and isinstance(e[2], dict) for e in events):
        raise WireError(f"{w}.events: expected [robot, kind, fields] entries")
    done = _list(msg, "done", None, w)
    errors = _list(msg, "errors", None, w)
    for name, lst in (("done", done), ("errors", errors)):
        if not all(isinstance(e, list) and len(e) == 2 for e in lst):
            raise WireError(f"{w}.{name}: expected [robot, text] entries")
    return ActBatch(t, host, ids, cmd, pkt, status, events, done, errors)


def pack(obj: dict) -> bytes:
    """msgpack for the small control-plane messages (progress, control, state)."""
    return msgpack.packb({"v": VERSION, **obj}, use_bin_type=True, default=_plain)


def unpack(data: bytes, what: str = "message") -> dict:
    """Inverse of :func:`pack`; raises :class:`WireError`."""
    return _unpack(data, what)
