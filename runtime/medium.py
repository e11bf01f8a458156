"""The radio medium: who hears whom, the only place that decides it.

``Medium.route`` takes every robot's position, heading and outgoing packet for one step and
returns, for each robot, its range-and-bearing neighbour table and its inbox. A robot
senses (neighbour table) every robot within ``range_m``; it receives each of their packets
independently with probability ``1 - loss``. Measured distances carry Gaussian noise of
standard deviation ``range_noise`` m (clipped at 0). Deterministic for a seed: the random
draws happen in a fixed order per call. Neighbour search uses ``scipy.spatial.cKDTree``.

``Medium.routes`` gives the same as flat arrays (:class:`Routes`, one row per heard
neighbour, no Python loop over robots or packets): the world ships those to the hosts.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np
from scipy.spatial import cKDTree


_TWO_PI = np.float32(2 * np.pi)
_INV_TWO_PI = np.float32(1 / (2 * np.pi))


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
        self.rng = np.random.default_rng(seed)

    def routes(self, ids: np.ndarray, xy: np.ndarray, theta: np.ndarray,
               sending: np.ndarray) -> Routes:
        """Every robot's neighbour table and which neighbours it hears, as flat arrays.

        ``ids``, ``xy`` (m, float64[n, 2]) and ``theta`` (rad) as in :meth:`route`;
        ``sending`` bool[n] says who sent a packet last step. The random draws are the same,
        in the same order, as :meth:`route`'s, so both give the same result for a seed.
        """
        ids = np.asarray(ids)
        xy = np.asarray(xy, dtype=np.float64)
        theta = np.asarray(theta, dtype=np.float64)
        sending = np.asarray(sending, dtype=bool)
        n = len(ids)
        if xy.shape != (n, 2) or theta.shape != (n,) or sending.shape != (n,):
            raise ValueError(f"Medium.route: expected ids[n], xy[n, 2], theta[n], packets[n]; "
                             f"got {ids.shape}, {xy.shape}, {theta.shape}, {sending.shape}")
        if n == 0:
            z = np.zeros(0, np.int64)
            return Routes(np.zeros(1, np.int64), z.astype(np.int32), z.astype(np.float32),
                          z.astype(np.float32), z, np.zeros(0, bool))
        pairs = cKDTree(xy).query_pairs(self.range_m, output_type="ndarray")  # i < j
        a, b = pairs[:, 0], pairs[:, 1]
        recv = np.concatenate((a, b))
        send = np.concatenate((b, a))
        if n < 2 or bool((ids[1:] > ids[:-1]).all()):
            # Ids ascending with the index (the world's order): sort the directed edges by a
            # key that encodes both ends, and read them back from it (no permutation to
            # gather by: the gathers from edge-sized arrays were the cost).
            dtype = np.int32 if n * n < 2**31 else np.int64
            key = recv.astype(dtype) * dtype(n) + send.astype(dtype)
            key.sort()
            recv = key // dtype(n)
            send = key - recv * dtype(n)
        else:  # one argsort of a unique int64 key: by receiver, then by sender id
            key = recv.astype(np.int64) * (int(ids.max()) + 1) + ids[send]
            order = np.argsort(key)
            recv = recv[order]
            send = send[order]
        # Geometry in float32 (the tables are float32) as for the unordered pair: the higher
        # index seen from the lower; the other way round is the same distance and the
        # opposite direction (+pi, rounded in float32).
        lo = np.minimum(recv, send)
        hi = np.maximum(recv, send)
        dx = (xy[hi, 0] - xy[lo, 0]).astype(np.float32)
        dy = (xy[hi, 1] - xy[lo, 1]).astype(np.float32)
        dist = np.sqrt(dx * dx + dy * dy)
        ang = np.arctan2(dy, dx)
        rev = recv > send
        ang[rev] += np.float32(np.pi)
        if self.range_noise > 0 and len(dist):
            noise = self.rng.normal(0.0, self.range_noise, len(dist)).astype(np.float32)
            dist = np.maximum(dist + noise, np.float32(0.0))
        azi32 = ang - theta.astype(np.float32)[recv]
        azi32 -= _TWO_PI * np.floor(azi32 * _INV_TWO_PI + np.float32(0.5))  # to [-pi, pi)
        off = np.searchsorted(recv, np.arange(n + 1))
        heard = sending[send]
        if self.loss > 0 and len(heard):
            heard &= self.rng.random(len(heard)) >= self.loss
        return Routes(off, ids[send].astype(np.int32), dist, azi32, send.astype(np.int64), heard)

    def route(self, ids: np.ndarray, xy: np.ndarray, theta: np.ndarray,
              packets: Sequence[bytes | None]) -> list[Delivery]:
        """Deliveries for robots ``ids`` at ``xy`` (m, float64[n, 2]) heading ``theta``
        (rad), in input order; ``packets[i]`` is what robot i sent last step (or None)."""
        n = len(packets)
        sending = np.fromiter((p is not None for p in packets), dtype=bool, count=n)
        r = self.routes(ids, xy, theta, sending)
        bounds = r.off.tolist()
        heard = np.flatnonzero(r.heard)
        hb = np.searchsorted(heard, r.off).tolist()  # heard edges of robot i: hb[i]:hb[i+1]
        senders = r.send[heard].tolist()
        return [Delivery(r.nbr_ids[bounds[i]:bounds[i + 1]], r.nbr_dist[bounds[i]:bounds[i + 1]],
                         r.nbr_azi[bounds[i]:bounds[i + 1]],
                         [packets[s] for s in senders[hb[i]:hb[i + 1]]]) for i in range(n)]
