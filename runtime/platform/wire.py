"""The lockstep wire format (CONTRACTS.md section 4): tick (world -> hosts) and act (host -> world).

One msgpack map per step from the world to every host (:class:`StateBatch`: every robot's
pose and the packets sent last step) and one per host per step back (:class:`ActBatch`),
``"v": 1``. Arrays travel as packed little-endian bytes (int32 ids, float64 poses, float32
commands) so a host decodes a whole batch with a few ``numpy.frombuffer`` calls. Every decoder
validates its input and raises :class:`WireError` (a ``ValueError``) with a one-line message;
receivers count and drop such messages.

A host turns the state into its robots' :class:`TickBatch` (neighbour tables and inboxes, by
``runtime.medium``); the zenoh world and the in-process driver both go through this codec, so
a VM sees exactly the same numbers whichever way it runs: that is what makes per-process,
packed and in-process runs identical bit for bit.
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


class TickBatch:
    """One host's tick: what its robots sense and hear at step ``t`` (built by the host from the
    world's :class:`StateBatch`, ``runtime.platform.hostcore.HostCore.view``).

    ``pose`` is float32 (n, 3) x, y (m), theta (rad); a NaN row means no localization.
    Neighbour tables are flat: robot k's rows are ``nbr_off[k]:nbr_off[k + 1]`` of
    ``nbr_ids`` (int32), ``nbr_dist`` (float32 m) and ``nbr_azi`` (float32 rad). Each packet
    heard by any robot of the host is in ``packets`` once (ordered by sender id); robot k
    hears ``packets[j]`` for ``j`` in ``inbox_idx[inbox_off[k]:inbox_off[k + 1]]`` (ordered by
    sender id). So a tick costs one copy of each packet, not one per receiver.

    ``nbr`` (per robot ``(ids, dist, azi)``) and ``inbox`` (per robot a list of packets) may
    be given instead of the flat fields, and read back as properties.
    """

    def __init__(self, t: int, time: float, ids: np.ndarray, pose: np.ndarray,
                 nbr: list[tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None,
                 inbox: list[list[bytes]] | None = None, dead: list[int] | None = None,
                 stop: bool = False, *, nbr_off: np.ndarray | None = None,
                 nbr_ids: np.ndarray | None = None, nbr_dist: np.ndarray | None = None,
                 nbr_azi: np.ndarray | None = None, packets: list[bytes] | None = None,
                 inbox_off: np.ndarray | None = None, inbox_idx: np.ndarray | None = None) -> None:
        self.t = t
        self.time = time
        self.ids = ids
        self.pose = pose
        if nbr is not None:
            lens = [len(i) for i, _, _ in nbr]
            nbr_off = np.concatenate(([0], np.cumsum(lens, dtype=np.int64)))
            cat = (lambda k, dt: np.concatenate([np.asarray(e[k], dt) for e in nbr])
                   if nbr else np.zeros(0, dt))
            nbr_ids, nbr_dist, nbr_azi = cat(0, _I32), cat(1, _F32), cat(2, _F32)
        if inbox is not None:
            index: dict[bytes, int] = {}
            flat = [index.setdefault(p, len(index)) for pk in inbox for p in pk]
            packets = list(index)
            inbox_off = np.concatenate(([0], np.cumsum([len(pk) for pk in inbox], dtype=np.int64)))
            inbox_idx = np.array(flat, dtype=_I32)
        zero = np.zeros(len(ids) + 1, np.int64) if nbr_off is None or inbox_off is None else None
        self.nbr_off = zero if nbr_off is None else nbr_off
        self.nbr_ids = np.zeros(0, _I32) if nbr_ids is None else nbr_ids
        self.nbr_dist = np.zeros(0, _F32) if nbr_dist is None else nbr_dist
        self.nbr_azi = np.zeros(0, _F32) if nbr_azi is None else nbr_azi
        self.packets = [] if packets is None else packets
        self.inbox_off = zero if inbox_off is None else inbox_off
        self.inbox_idx = np.zeros(0, _I32) if inbox_idx is None else inbox_idx
        self.dead = [] if dead is None else dead
        self.stop = stop

    @property
    def nbr(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per robot ``(ids int32, dist float32, azi float32)`` (views of the flat arrays)."""
        o = self.nbr_off.tolist()
        return [(self.nbr_ids[a:b], self.nbr_dist[a:b], self.nbr_azi[a:b])
                for a, b in zip(o[:-1], o[1:])]

    @property
    def inbox(self) -> list[list[bytes]]:
        """Per robot the packets it hears, ordered by sender id."""
        o = self.inbox_off.tolist()
        idx = self.inbox_idx.tolist()
        pk = self.packets
        return [[pk[j] for j in idx[a:b]] for a, b in zip(o[:-1], o[1:])]

    def __repr__(self) -> str:
        return (f"TickBatch(t={self.t}, robots={len(self.ids)}, neighbours={len(self.nbr_ids)}, "
                f"packets={len(self.packets)}, heard={len(self.inbox_idx)}, stop={self.stop})")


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
    # Messages this host dropped so far, ``{kind: {why: count}}`` (``runtime.platform.auth.Rejects``);
    # on the wire only when not empty.
    rejected: dict[str, dict[str, int]] = field(default_factory=dict)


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
    return _fields(_unpack(data, what), what)


def _fields(msg: dict, what: str) -> tuple[dict, int, np.ndarray]:
    """Step and robot ids of an unpacked tick or act (with the map)."""
    t = _int(msg, "t", what)
    raw_ids = msg.get("ids")
    if not isinstance(raw_ids, bytes) or len(raw_ids) % 4:
        raise WireError(f"{what}.ids: expected int32 bytes")
    return msg, t, np.frombuffer(raw_ids, dtype=_I32)


class StateBatch:
    """The world's state at step ``t``, one message for every host (``tick``).

    ``ids`` int32[n] every robot, ascending; ``xy`` float64[n, 2] (m) and ``theta``
    float64[n] (rad) their poses; ``send`` int32[k] the indices (ascending) of the robots
    whose packet of the last step is ``packets[i]``; ``dead`` the lost robots' ids; ``stop``
    ends the run. Each host routes its own robots from it (``runtime.medium``), so a step costs
    the world one message of O(n) bytes, not one per host of O(neighbour pairs).
    """

    __slots__ = ("t", "time", "ids", "xy", "theta", "send", "packets", "dead", "stop")

    def __init__(self, t: int, time: float, ids: np.ndarray, xy: np.ndarray, theta: np.ndarray,
                 send: np.ndarray, packets: list[bytes], dead: list[int] | None = None,
                 stop: bool = False) -> None:
        self.t, self.time, self.ids, self.xy, self.theta = t, time, ids, xy, theta
        self.send, self.packets = send, packets
        self.dead = [] if dead is None else dead
        self.stop = stop

    def __repr__(self) -> str:
        return (f"StateBatch(t={self.t}, robots={len(self.ids)}, packets={len(self.packets)}, "
                f"dead={len(self.dead)}, stop={self.stop})")


_F64 = np.dtype("<f8")


def encode_state(b: StateBatch) -> bytes:
    """Pack the world's state of one step."""
    return msgpack.packb(
        {
            "v": VERSION,
            "t": int(b.t),
            "time": float(b.time),
            "ids": np.ascontiguousarray(b.ids, dtype=_I32).tobytes(),
            "xy": np.ascontiguousarray(b.xy, dtype=_F64).tobytes(),
            "theta": np.ascontiguousarray(b.theta, dtype=_F64).tobytes(),
            "send": np.ascontiguousarray(b.send, dtype=_I32).tobytes(),
            "pkts": b.packets if type(b.packets) is list else list(b.packets),
            "dead": [int(d) for d in b.dead],
            "stop": bool(b.stop),
        },
        use_bin_type=True,
    )


def decode_state(data: bytes) -> StateBatch:
    """Unpack and validate the world's state message; raises :class:`WireError`."""
    msg = _unpack(data, "tick")
    state = _fast_state(msg)
    return state if state is not None else _checked_state(msg)


_STATE_BYTES = ("ids", "xy", "theta", "send")


def _fast_state(msg: dict) -> StateBatch | None:
    """The state of a well-formed ``msg`` with :func:`_checked_state`'s checks in a few lookups
    and comparisons (every host decodes one per step; the field-by-field walk was most of a
    one-robot host's decode); None if anything is off (then the walk says what)."""
    try:
        t, tm, stop, pkts, dead = msg["t"], msg["time"], msg["stop"], msg["pkts"], msg["dead"]
        ids_b, xy_b, th_b, send_b = [msg[k] for k in _STATE_BYTES]
    except KeyError:
        return None
    if (type(t) is not int or type(tm) is not float or type(stop) is not bool
            or type(pkts) is not list or type(dead) is not list or type(ids_b) is not bytes
            or type(xy_b) is not bytes or type(th_b) is not bytes or type(send_b) is not bytes):
        return None
    n4, k4 = len(ids_b), len(send_b)
    if n4 % 4 or k4 % 4 or len(xy_b) != 4 * n4 or len(th_b) != 2 * n4 or len(pkts) != k4 // 4:
        return None
    if not all(type(p) is bytes for p in pkts) or not all(type(d) is int for d in dead):
        return None
    ids = np.frombuffer(ids_b, _I32)
    send = np.frombuffer(send_b, _I32)
    n, k = n4 // 4, k4 // 4
    if not (_ascending(ids) and _ascending(send)) or (k and (send[0] < 0 or send[-1] >= n)):
        return None
    xy, theta = np.frombuffer(xy_b, _F64).reshape(n, 2), np.frombuffer(th_b, _F64)
    if not (math.isfinite(tm) and _within(xy) and _within(theta)):
        return None
    return StateBatch(t, tm, ids, xy, theta, send, pkts, dead, stop)


def _ascending(a: np.ndarray) -> bool:
    return len(a) < 2 or bool((a[1:] > a[:-1]).all())


POSE_LIMIT = 1e9  # m, rad: no robot's pose is beyond it (and the float32 maths would overflow)


def _within(a: np.ndarray) -> bool:
    """Every value finite and within ±POSE_LIMIT (a NaN makes min and max NaN, which
    compares false)."""
    return not a.size or bool(-POSE_LIMIT <= a.min() and a.max() <= POSE_LIMIT)


def _checked_state(msg: dict) -> StateBatch:
    """The state of ``msg`` checked field by field: the first bad field's :class:`WireError`."""
    w = "tick"
    msg, t, ids = _fields(msg, w)
    n = len(ids)
    tm = msg.get("time")
    if type(tm) is not float or not math.isfinite(tm):
        raise WireError(f"{w}.time: expected a finite float (s)")
    if not _ascending(ids):
        raise WireError(f"{w}.ids: expected ascending robot ids")
    xy = _array(msg, "xy", _F64, (n, 2), w)
    if not _within(xy):
        raise WireError(f"{w}.xy: expected finite positions within ±{POSE_LIMIT:g} m")
    theta = _array(msg, "theta", _F64, (n,), w)
    if not _within(theta):
        raise WireError(f"{w}.theta: expected finite headings within ±{POSE_LIMIT:g} rad")
    send = _flat(msg, "send", _I32, w)
    k = len(send)
    if not _ascending(send) or (k and (int(send[0]) < 0 or int(send[-1]) >= n)):
        raise WireError(f"{w}.send: expected ascending robot indices in 0..{n - 1}")
    pkts = _list(msg, "pkts", k, w)
    if not all(type(p) is bytes for p in pkts):
        raise WireError(f"{w}.pkts: expected a list of packets (bytes)")
    dead = _list(msg, "dead", None, w)
    if not all(type(d) is int for d in dead):
        raise WireError(f"{w}.dead: expected robot ids")
    stop = msg.get("stop")
    if not isinstance(stop, bool):
        raise WireError(f"{w}.stop: expected true or false")
    return StateBatch(t, tm, ids, xy, theta, send, pkts, dead, stop)


def _flat(msg: dict, key: str, dtype: np.dtype, what: str) -> np.ndarray:
    raw = msg.get(key)
    if not isinstance(raw, bytes) or len(raw) % dtype.itemsize:
        raise WireError(f"{what}.{key}: expected {dtype.name} bytes")
    return np.frombuffer(raw, dtype=dtype)


def encode_act(b: ActBatch) -> bytes:
    """Pack one host's answer."""
    msg = {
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
    }
    if b.rejected:
        msg["rejected"] = b.rejected
    return msgpack.packb(msg, use_bin_type=True, default=_plain)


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
        if st is not None and (type(st) is not dict or not _str_keys(st)):
            raise WireError(f"{w}.status: expected a map with string keys or nil per robot")
    events = _list(msg, "events", None, w)
    if not all(type(e) is list and len(e) == 3 and type(e[0]) is int and type(e[1]) is str
               and type(e[2]) is dict and _str_keys(e[2]) for e in events):
        raise WireError(f"{w}.events: expected [robot id, kind, {{field: value}}] entries")
    done = _list(msg, "done", None, w)
    errors = _list(msg, "errors", None, w)
    for name, lst in (("done", done), ("errors", errors)):
        if not all(type(e) is list and len(e) == 2 and type(e[0]) is int and type(e[1]) is str
                   for e in lst):
            raise WireError(f"{w}.{name}: expected [robot id, text] entries")
    rejected = msg.get("rejected", {})
    if not (type(rejected) is dict and all(
            type(k) is str and type(v) is dict and all(
                type(why) is str and type(c) is int and c >= 0 for why, c in v.items())
            for k, v in rejected.items())):
        raise WireError(f"{w}.rejected: expected {{kind: {{reason: count}}}}")
    return ActBatch(t, host, ids, cmd, pkt, status, events, done, errors, rejected)


def _str_keys(d: dict) -> bool:
    return all(type(k) is str for k in d)


def pack(obj: dict) -> bytes:
    """msgpack for the small control-plane messages (progress, control, state)."""
    return msgpack.packb({"v": VERSION, **obj}, use_bin_type=True, default=_plain)


def unpack(data: bytes, what: str = "message") -> dict:
    """Inverse of :func:`pack`; raises :class:`WireError`."""
    return _unpack(data, what)
