"""The radio medium: who hears whom, the only place that decides it.

``Medium.route`` takes every robot's position, heading and outgoing packet for one step and
returns, for each robot, its range-and-bearing neighbour table and its inbox. A robot
senses (neighbour table) every robot within ``range_m``; it receives each of their packets
independently with probability ``1 - loss``. Measured distances carry Gaussian noise of
standard deviation ``range_noise`` m (clipped at 0). Deterministic for a seed: each edge's
draws are a hash of (seed, step, receiver id, sender id), so they do not depend on which
robots are routed together. Neighbour search: ``scipy.spatial.cKDTree`` (one robot: its
distance to every robot, in numpy).

``Medium.routes`` gives the same as flat arrays (:class:`Routes`, one row per neighbour, no
Python loop over packets) for any subset of receivers: each host routes its own robots from
the world's state message (``runtime.platform.wire.StateBatch``), the in-process driver all of them.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np
from scipy.spatial import cKDTree


_TWO_PI = np.float32(2 * np.pi)
_INV_TWO_PI = np.float32(1 / (2 * np.pi))
_M64 = (1 << 64) - 1
_LOSS, _NOISE_A, _NOISE_B = 1, 2, 3  # random streams


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser on uint64 arrays (wrapping arithmetic)."""
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


class Delivery(NamedTuple):
    """One robot's view of a step: neighbours (sorted by id) and received packets."""

    nbr_ids: np.ndarray      # int32[k]
    nbr_dist: np.ndarray     # float32[k], m
    nbr_azi: np.ndarray      # float32[k], rad in [-pi, pi), receiver frame
    inbox: list              # packets (bytes), ordered by sender id


class Routes(NamedTuple):
    """Every robot's view of a step as flat arrays, robot i's rows ``off[i]:off[i + 1]``
    (ordered by receiver, then by sender id): the form the world ships to hosts."""

    off: np.ndarray          # int64[n + 1], row offsets per receiver
    nbr_ids: np.ndarray      # int32[m], neighbour (sender) ids
    nbr_dist: np.ndarray     # float32[m], m
    nbr_azi: np.ndarray      # float32[m], rad in [-pi, pi), receiver frame
    send: np.ndarray         # int64[m], the neighbour's index in the input
    heard: np.ndarray        # bool[m], its packet of last step is received


class Medium:
    """Range-limited broadcast radio with loss and range noise (see the module docs)."""

    def __init__(self, range_m: float = 4.0, loss: float = 0.0, range_noise: float = 0.0,
                 seed: int = 0) -> None:
        if not (isinstance(range_m, (int, float)) and range_m > 0):
            raise ValueError(f"Medium range_m: expected metres > 0, got {range_m!r}")
        if not (isinstance(loss, (int, float)) and 0.0 <= loss <= 1.0):
            raise ValueError(f"Medium loss: expected a probability in [0, 1], got {loss!r}")
        if not (isinstance(range_noise, (int, float)) and range_noise >= 0):
            raise ValueError(f"Medium range_noise: expected metres >= 0, got {range_noise!r}")
        self.range_m = float(range_m)
        self.loss = float(loss)
        self.range_noise = float(range_noise)
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise ValueError(f"Medium seed: expected an integer >= 0, got {seed!r}")
        self.seed = int(seed)

    @classmethod
    def of_run(cls, config: dict) -> "Medium":
        """The medium of a run config: its ``world`` range (m), loss, range noise (m), and
        its seed."""
        w = config["world"]
        return cls(range_m=float(w["range"]), loss=float(w["loss"]),
                   range_noise=float(w["range_noise"]), seed=int(config["seed"]))

    def routes(self, ids: np.ndarray, xy: np.ndarray, theta: np.ndarray,
               sending: np.ndarray, *, step: int = 0, rows: np.ndarray | None = None,
               alive: np.ndarray | None = None) -> Routes:
        """The neighbour tables of receivers ``rows`` and which neighbours each hears.

        ``ids``, ``xy`` (m, float64[n, 2]) and ``theta`` (rad) describe every robot;
        ``sending`` bool[n] says who sent a packet last step; ``rows`` (indices, default all)
        are the receivers, in that order (the result's row ``k`` is robot ``rows[k]``);
        ``alive`` bool[n] (default all) excludes lost robots as senders and receivers.
        ``step`` keys the random draws: loss and range noise of the edge receiver -> sender
        at a step are a hash of (seed, step, receiver id, sender id), so a host that routes
        only its own robots gets the same numbers as a world that routes them all.
        """
        ids = np.asarray(ids)
        xy = np.asarray(xy, dtype=np.float64)
        theta = np.asarray(theta, dtype=np.float64)
        sending = np.asarray(sending, dtype=bool)
        n = len(ids)
        if xy.shape != (n, 2) or theta.shape != (n,) or sending.shape != (n,):
            raise ValueError(f"Medium.route: expected ids[n], xy[n, 2], theta[n], packets[n]; "
                             f"got {ids.shape}, {xy.shape}, {theta.shape}, {sending.shape}")
        rows = np.arange(n) if rows is None else np.asarray(rows, dtype=np.int64)
        # Geometry in float32 (the tables are float32) as for the unordered pair: the higher
        # index seen from the lower; the other way round is the same distance and the
        # opposite direction (+pi, rounded in float32).
        if len(rows) == 1:  # one robot's host (the per-process default): no tree, no sort
            off, recv, send, dx, dy = self._one(ids, xy, int(rows[0]), alive)
        else:
            off, recv, send = self._edges(ids, xy, rows, alive)
            lo = np.minimum(recv, send)
            hi = np.maximum(recv, send)
            dx = (xy[hi, 0] - xy[lo, 0]).astype(np.float32)
            dy = (xy[hi, 1] - xy[lo, 1]).astype(np.float32)
        dist = np.sqrt(dx * dx + dy * dy)
        ang = np.arctan2(dy, dx)
        rev = recv > send
        ang[rev] += np.float32(np.pi)
        if self.range_noise > 0 and len(dist):
            noise = self._normal(step, ids[recv], ids[send]) * np.float32(self.range_noise)
            dist = np.maximum(dist + noise, np.float32(0.0))
        azi32 = ang - theta[recv].astype(np.float32)
        azi32 -= _TWO_PI * np.floor(azi32 * _INV_TWO_PI + np.float32(0.5))  # to [-pi, pi)
        heard = sending[send]
        if self.loss > 0 and len(heard):
            heard &= self._uniform(step, ids[recv], ids[send], _LOSS) >= self.loss
        return Routes(off, ids[send].astype(np.int32, copy=False), dist, azi32, send, heard)

    def _one(self, ids: np.ndarray, xy: np.ndarray, i: int, alive: np.ndarray | None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(off, recv, send, dx, dy)`` for the one receiver ``i``: its edges by sender id and
        each pair's higher index minus lower as float32 (what :meth:`routes` computes for
        every receiver; a - b is exactly -(b - a), so the sign flip gives the same bits)."""
        d = xy - xy[i]
        dx, dy = d[:, 0], d[:, 1]
        near = dx * dx + dy * dy <= self.range_m * self.range_m
        near[i] = False
        if alive is not None:
            near &= alive
            near &= bool(alive[i])
        send = np.flatnonzero(near)
        sid = ids[send]
        if len(sid) > 1 and not bool((sid[1:] > sid[:-1]).all()):
            send = send[np.argsort(sid, kind="stable")]
        fx = dx[send].astype(np.float32)
        fy = dy[send].astype(np.float32)
        rev = send < i  # the receiver has the higher index: the pair's vector is the opposite
        np.negative(fx, out=fx, where=rev)
        np.negative(fy, out=fy, where=rev)
        return (np.array([0, len(send)], np.int64), np.full(len(send), i, np.int64), send, fx, fy)

    def _edges(self, ids: np.ndarray, xy: np.ndarray, rows: np.ndarray,
               alive: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(off, recv, send)``: directed edges (receiver index, sender index) within range,
        by receiver in ``rows`` order, then by sender id; ``off`` the row offsets per receiver."""
        n, m = len(ids), len(rows)
        if m == 0 or n < 2:
            z = np.zeros(0, np.int64)
            return np.zeros(m + 1, np.int64), z, z
        by_id = None if bool((ids[1:] > ids[:-1]).all()) else np.argsort(ids, kind="stable")
        everyone = m == n and (m < 2 or bool((rows[1:] > rows[:-1]).all()))  # rows = 0..n-1
        if everyone:
            # every robot (the in-process driver): a k-d tree's pairs, both ways
            pairs = cKDTree(xy).query_pairs(self.range_m, output_type="ndarray")  # i < j
            k = np.concatenate((pairs[:, 0], pairs[:, 1]))  # = the receiver's place in rows
            send = np.concatenate((pairs[:, 1], pairs[:, 0]))
        else:  # a host's robots: a small tree of them against the tree of every robot
            found = cKDTree(xy[rows]).sparse_distance_matrix(
                cKDTree(xy), self.range_m, output_type="ndarray")
            k, send = found["i"].astype(np.int64), found["j"].astype(np.int64)
            keep = send != rows[k]  # not itself
            k, send = k[keep], send[keep]
        if alive is not None:
            keep = alive[rows[k]] & alive[send]
            k, send = k[keep], send[keep]
        # one sort of a key that encodes both ends (place in rows, sender id rank)
        rank = send if by_id is None else np.argsort(by_id)[send]
        dtype = np.int32 if m * n < 2**31 else np.int64
        key = k.astype(dtype) * dtype(n) + rank.astype(dtype)
        key.sort()
        k = key // dtype(n)
        rank = key - k * dtype(n)
        send = rank.astype(np.int64) if by_id is None else by_id[rank]
        recv = k.astype(np.int64) if everyone else rows[k]
        off = np.zeros(m + 1, np.int64)
        np.cumsum(np.bincount(k, minlength=m), out=off[1:])
        return off, recv.astype(np.int64, copy=False), send.astype(np.int64, copy=False)

    def _uniform(self, step: int, recv_ids: np.ndarray, send_ids: np.ndarray,
                 stream: int) -> np.ndarray:
        """float64 in [0, 1) per edge: a hash of (seed, step, stream, receiver, sender)."""
        with np.errstate(over="ignore"):
            base = _mix(np.array([(self.seed * 0x9E3779B97F4A7C15 + stream) & _M64], np.uint64))
            base = _mix(base ^ np.uint64(step & _M64))
            edge = (recv_ids.astype(np.uint64) << np.uint64(32)) | send_ids.astype(np.uint64)
            h = _mix(edge ^ base)
        return (h >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))

    def _normal(self, step: int, recv_ids: np.ndarray, send_ids: np.ndarray) -> np.ndarray:
        """float32 standard normals per edge (Box-Muller on two keyed uniforms)."""
        u1 = self._uniform(step, recv_ids, send_ids, _NOISE_A)
        u2 = self._uniform(step, recv_ids, send_ids, _NOISE_B)
        return (np.sqrt(-2.0 * np.log1p(-u1)) * np.cos(2 * np.pi * u2)).astype(np.float32)

    def route(self, ids: np.ndarray, xy: np.ndarray, theta: np.ndarray,
              packets: Sequence[bytes | None], step: int = 0) -> list[Delivery]:
        """Deliveries for robots ``ids`` at ``xy`` (m, float64[n, 2]) heading ``theta``
        (rad), in input order; ``packets[i]`` is what robot i sent last step (or None);
        ``step`` keys the random draws (see :meth:`routes`)."""
        n = len(packets)
        sending = np.fromiter((p is not None for p in packets), dtype=bool, count=n)
        r = self.routes(ids, xy, theta, sending, step=step)
        bounds = r.off.tolist()
        heard = np.flatnonzero(r.heard)
        hb = np.searchsorted(heard, r.off).tolist()  # heard edges of robot i: hb[i]:hb[i+1]
        senders = r.send[heard].tolist()
        return [Delivery(r.nbr_ids[bounds[i]:bounds[i + 1]], r.nbr_dist[bounds[i]:bounds[i + 1]],
                         r.nbr_azi[bounds[i]:bounds[i + 1]],
                         [packets[s] for s in senders[hb[i]:hb[i + 1]]]) for i in range(n)]
