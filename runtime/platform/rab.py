"""The deployment medium: range and bearing computed by each receiver from the sender's pose.

On physical robots there is no world that knows every position. Each robot broadcasts, every
control step, one *beacon* (:func:`encode_beacon`) on ``robot/<id>/radio``: its id, step, its
own pose estimate (odometry, world frame) and the script's packet of that step, if any (the
paper's [position, data] pairs). A receiver keeps the latest pose heard from every sender
(:meth:`RabMedium.hear`) and, before each of its own steps, computes each sender's distance and
azimuth in its own frame from its own pose estimate (:func:`range_bearing`), drops senders
beyond ``range_m`` or not heard for ``stale`` s, and hands the VM the neighbour table and the
packets heard since its last step (:meth:`RabMedium.deliver`), exactly the
``TickIn`` fields the simulated :class:`runtime.medium.Medium` fills. A script sees the same
``Robot``/``Script`` API either way; only the errors differ (odometry drift on both ends
instead of the simulated range noise).

Units: metres, radians, seconds (``time.monotonic()`` for receive times). Azimuths are in
[-pi, pi), counter-clockwise from the receiver's heading. A malformed beacon is counted
(:attr:`RabMedium.malformed`) and dropped.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import msgpack
import numpy as np

from runtime.platform.wire import VERSION, WireError, unpack
_POSE = np.dtype("<f4")
STALE = 0.5  # s: a sender not heard for longer is out of the neighbour table
BACKLOG = 8  # packets of one sender kept between two steps at most (then the oldest goes)


class BeaconError(WireError):
    """A malformed beacon (one-line message)."""


class Beacon(NamedTuple):
    """One decoded beacon: sender id, its step, pose (x m, y m, theta rad) or None, packet."""

    sender: int
    step: int
    pose: tuple[float, float, float] | None
    packet: bytes | None


def encode_beacon(sender: int, step: int, pose: tuple[float, float, float] | None,
                  packet: bytes | None) -> bytes:
    """``{"v": 1, "id", "k", "pose": 3 x float32 bytes or nil, "pkt": bytes or nil}``."""
    p = None if pose is None else np.asarray(pose, _POSE).tobytes()
    return msgpack.packb({"v": VERSION, "id": int(sender), "k": int(step), "pose": p,
                          "pkt": packet}, use_bin_type=True)


def decode_beacon(data: bytes) -> Beacon:
    """Inverse of :func:`encode_beacon`; raises :class:`BeaconError` naming the field."""
    try:
        msg = unpack(data, "beacon")  # the one msgpack + version check of every message
    except WireError as exc:
        raise BeaconError(str(exc)) from None
    sender, step = msg.get("id"), msg.get("k")
    if type(sender) is not int or not 0 <= sender < 2**31:
        raise BeaconError("beacon.id: expected a robot id (int)")
    if type(step) is not int:
        raise BeaconError("beacon.k: expected the sender's step (int)")
    raw = msg.get("pose")
    pose = None
    if raw is not None:
        if type(raw) is not bytes or len(raw) != 3 * _POSE.itemsize:
            raise BeaconError("beacon.pose: expected 3 float32 (x m, y m, theta rad) or nil")
        x, y, th = (float(v) for v in np.frombuffer(raw, _POSE))
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(th)):
            raise BeaconError("beacon.pose: expected finite numbers")
        pose = (x, y, th)
    pkt = msg.get("pkt")
    if pkt is not None and type(pkt) is not bytes:
        raise BeaconError("beacon.pkt: expected bytes or nil")
    return Beacon(sender, step, pose, pkt)


def range_bearing(me: tuple[float, float, float], other_x: float, other_y: float
                  ) -> tuple[float, float]:
    """Distance (m) and azimuth (rad in [-pi, pi), from my heading, counter-clockwise) of
    the point ``(other_x, other_y)`` seen from pose ``me`` = (x, y, theta), world frame."""
    dx, dy = other_x - me[0], other_y - me[1]
    azi = math.atan2(dy, dx) - me[2]
    azi -= 2 * math.pi * math.floor(azi / (2 * math.pi) + 0.5)
    return math.hypot(dx, dy), azi


class Delivery(NamedTuple):
    """A receiver's view before one step (the ``TickIn`` fields)."""

    nbr_ids: np.ndarray   # int32[k], ascending
    nbr_dist: np.ndarray  # float32[k], m
    nbr_azi: np.ndarray   # float32[k], rad, receiver frame
    inbox: list[bytes]    # packets heard since the last delivery, by sender id, then in order


class RabMedium:
    """One receiver's range-and-bearing view built from beacons (see the module doc).

    ``me`` is the receiver's id (its own beacons are ignored); ``range_m`` the communication
    range (m); ``stale`` (s) how long a sender's last pose stays in the table.
    """

    def __init__(self, me: int, range_m: float, stale: float = STALE) -> None:
        if not (isinstance(range_m, (int, float)) and range_m > 0):
            raise ValueError(f"RabMedium range_m: expected metres > 0, got {range_m!r}")
        if not (isinstance(stale, (int, float)) and stale > 0):
            raise ValueError(f"RabMedium stale: expected seconds > 0, got {stale!r}")
        self.me = int(me)
        self.range_m = float(range_m)
        self.stale = float(stale)
        self.poses: dict[int, tuple[tuple[float, float, float], float]] = {}  # id -> pose, at
        self.pending: dict[int, list[tuple[tuple[float, float, float], bytes]]] = {}
        self.malformed = 0
        self.heard = 0
        self.dropped = 0  # packets beyond the per-sender backlog
        self.out_of_range = 0  # packets heard from senders beyond range (not delivered)

    def hear(self, data: bytes, now: float) -> Beacon | None:
        """Take one beacon received at ``now`` (monotonic s); None if it was malformed."""
        try:
            b = decode_beacon(data)
        except BeaconError:
            self.malformed += 1
            return None
        if b.sender == self.me or b.pose is None:
            return b  # a sender without a position cannot be ranged (nor heard)
        self.heard += 1
        self.poses[b.sender] = (b.pose, now)
        if b.packet is not None:
            q = self.pending.setdefault(b.sender, [])
            if len(q) >= BACKLOG:
                q.pop(0)
                self.dropped += 1
            q.append((b.pose, b.packet))
        return b

    def deliver(self, me: tuple[float, float, float] | None, now: float) -> Delivery:
        """The neighbour table and inbox for a step at ``now`` from my pose ``me`` (None: no
        estimate, nobody can be ranged). Clears the packets heard so far."""
        pending, self.pending = self.pending, {}
        ids: list[int] = []
        dist: list[float] = []
        azi: list[float] = []
        inbox: list[bytes] = []
        if me is None:
            return Delivery(np.zeros(0, np.int32), np.zeros(0, np.float32),
                            np.zeros(0, np.float32), [])
        r = self.range_m
        for sid in sorted(self.poses):
            pose, at = self.poses[sid]
            if now - at > self.stale:
                continue
            d, a = range_bearing(me, pose[0], pose[1])
            if d <= r:
                ids.append(sid)
                dist.append(d)
                azi.append(a)
        for sid in sorted(pending):
            for pose, pkt in pending[sid]:
                # In range where it was when it sent (a packet travels at once).
                if range_bearing(me, pose[0], pose[1])[0] <= r:
                    inbox.append(pkt)
                else:
                    self.out_of_range += 1
        return Delivery(np.array(ids, np.int32), np.array(dist, np.float32),
                        np.array(azi, np.float32), inbox)
