"""``robot.neighbors``: the robots this one hears, and one-hop messages to them (Buzz's
``neighbors``).

The table is refreshed every step from the range-and-bearing data of the medium. Each entry
(``Neighbor``) gives ``id``, ``distance`` (m), ``azimuth`` (rad, robot frame, CCW from the
robot's x axis), ``x``, ``y`` (m, robot frame) and ``swarms`` (the swarm ids that neighbour
gossips). Queries (``filter``, ``kin``, ``nonkin``) return a ``NeighborView`` with the same
query methods; ``arrays()`` gives numpy views for vectorised control laws.

Messages: ``broadcast(topic, value)`` queues ``value`` for every robot in range, delivered
before their next step; ``listen(topic, fn)`` calls ``fn(topic, value, sender_id)`` for each
one heard. A second broadcast of a topic in the same step replaces the first (the latest
value wins, so a robot re-announcing its state every step cannot flood the queue).

The VM's side: ``runtime/vm.py`` refreshes the table (``vm_refresh``) and hands over what was
heard (``vm_deliver``); scripts do not call them.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, Hashable, Iterable, Iterator, NamedTuple

import numpy as np

from runtime.packet import Outbox, pack, unpack

if TYPE_CHECKING:
    from runtime.swarm import SwarmTable

Listener = Callable[[Hashable, Any, int], None]


def relative_xy(dist: np.ndarray, azi: np.ndarray) -> np.ndarray:
    """Relative positions (k, 2) m, robot frame, of range ``dist`` (m) and bearing ``azi``
    (rad); read-only. A host computes its robots' tables in one call (the same values, row by
    row, as one robot's)."""
    out = np.empty((len(azi), 2))
    np.multiply(dist, np.cos(azi), out=out[:, 0])
    np.multiply(dist, np.sin(azi), out=out[:, 1])
    out.flags.writeable = False
    return out


_EMPTY_I = np.zeros(0, dtype=np.int32)
_EMPTY_F = np.zeros(0, dtype=np.float32)


class Neighbor(NamedTuple):
    """One neighbour: ``id``, ``distance`` (m), ``azimuth`` (rad), ``x``, ``y`` (m, robot
    frame), ``swarms`` (frozenset of swarm ids it gossips)."""

    id: int
    distance: float
    azimuth: float
    x: float
    y: float
    swarms: frozenset


class NeighborView:
    """A set of neighbours (the whole table or a query result), Buzz's neighbour structure."""

    __slots__ = ("_ids", "_dist", "_azi", "_table", "_index", "_xy")

    def __init__(self, ids: np.ndarray, dist: np.ndarray, azi: np.ndarray,
                 table: "SwarmTable") -> None:
        self._ids = ids
        self._dist = dist
        self._azi = azi
        self._table = table
        self._index: dict[int, int] | None = None
        self._xy: np.ndarray | None = None

    def _entry(self, i: int) -> Neighbor:
        rid = int(self._ids[i])
        d = float(self._dist[i])
        a = float(self._azi[i])
        return Neighbor(rid, d, a, d * np.cos(a), d * np.sin(a), self._table.swarms_of(rid))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(ids int32[k], distance[k] m, azimuth[k] rad)``, read-only views."""
        return self._ids, self._dist, self._azi

    def xy(self) -> np.ndarray:
        """Relative positions, float64[k, 2] in m, robot frame (computed once per step,
        read-only)."""
        if self._xy is None:
            self._xy = relative_xy(self._dist, self._azi)
        return self._xy

    def count(self) -> int:
        """Number of neighbours."""
        return len(self._ids)

    def __len__(self) -> int:
        return len(self._ids)

    def __iter__(self) -> Iterator[Neighbor]:
        for i in range(len(self._ids)):
            yield self._entry(i)

    def __contains__(self, rid: int) -> bool:
        return self.get(rid) is not None

    def get(self, rid: int) -> Neighbor | None:
        """The entry of neighbour ``rid``, or ``None`` if it is not heard this step."""
        if self._index is None:
            self._index = {int(r): i for i, r in enumerate(self._ids.tolist())}
        i = self._index.get(rid)
        return None if i is None else self._entry(i)

    def foreach(self, fn: Callable[[Neighbor], Any]) -> None:
        """Call ``fn(entry)`` for every neighbour."""
        for e in self:
            fn(e)

    def map(self, fn: Callable[[Neighbor], Any]) -> dict[int, Any]:
        """``{id: fn(entry)}`` over the neighbours."""
        return {e.id: fn(e) for e in self}

    def reduce(self, fn: Callable[[Neighbor, Any], Any], acc: Any) -> Any:
        """Fold: ``acc = fn(entry, acc)`` for every neighbour; returns the final ``acc``."""
        for e in self:
            acc = fn(e, acc)
        return acc

    def _subset(self, mask: np.ndarray) -> "NeighborView":
        return NeighborView(self._ids[mask], self._dist[mask], self._azi[mask], self._table)

    def filter(self, fn: Callable[[Neighbor], bool]) -> "NeighborView":
        """The neighbours for which ``fn(entry)`` is true."""
        mask = np.fromiter((bool(fn(e)) for e in self), dtype=bool, count=len(self._ids))
        return self._subset(mask)

    def within(self, distance: float) -> "NeighborView":
        """The neighbours closer than ``distance`` m (vectorised filter)."""
        return self._subset(self._dist < distance)

    def in_swarm(self, sid: int) -> "NeighborView":
        """The neighbours that gossip membership of swarm ``sid``."""
        return self._subset(self.swarm_mask((sid,)))

    def swarm_mask(self, sids: Iterable[int]) -> np.ndarray:
        """Boolean mask over ``arrays()``: neighbours gossiping membership of any of ``sids``."""
        arrays = [self._table.member_array(s) for s in sids]
        if not arrays:
            return np.zeros(len(self._ids), dtype=bool)
        return np.isin(self._ids, arrays[0] if len(arrays) == 1 else np.concatenate(arrays))


class Neighbors(NeighborView):
    """``robot.neighbors``: the neighbour table of this step plus broadcast/listen."""

    __slots__ = ("_outbox", "_listeners", "_own_swarms")

    def __init__(self, outbox: Outbox, table: "SwarmTable",
                 own_swarms: Callable[[], set]) -> None:
        super().__init__(_EMPTY_I, _EMPTY_F, _EMPTY_F, table)
        self._outbox = outbox
        self._listeners: dict[Hashable, Listener] = {}
        self._own_swarms = own_swarms

    # -- the VM's side (runtime/vm.py calls these; scripts do not) --

    def vm_refresh(self, ids: np.ndarray, dist: np.ndarray, azi: np.ndarray,
                   xy: np.ndarray | None = None) -> None:
        """This step's table: ``ids`` int32[k], ``dist`` m, ``azi`` rad (robot frame), and
        ``xy`` (``relative_xy``'s rows for them) if the caller has it."""
        self._ids = ids
        self._dist = dist
        self._azi = azi
        self._index = None
        self._xy = xy

    def broadcast(self, topic: int | str, value: Any) -> None:
        """Send ``value`` (msgpack-able) on ``topic`` to every robot in range, once.

        Raises ``PayloadTooLarge`` if it cannot fit in one packet, ``TypeError`` if the value
        is not msgpack-able.
        """
        if not isinstance(topic, (int, str)):
            raise TypeError(f"broadcast topic must be int or str, not {type(topic).__name__}")
        self._outbox.push("broadcast", topic, "b", pack([topic, value]),
                          f"broadcast {topic!r}")

    def listen(self, topic: int | str, fn: Listener) -> None:
        """Call ``fn(topic, value, sender_id)`` for each broadcast heard on ``topic``."""
        self._listeners[topic] = fn

    def ignore(self, topic: int | str) -> None:
        """Stop listening to ``topic``."""
        self._listeners.pop(topic, None)

    def vm_deliver(self, topic: Hashable, value: Any, sender: int) -> None:
        """Hand a broadcast heard from ``sender`` to the listener of ``topic``, if any."""
        fn = self._listeners.get(topic)
        if fn is not None:
            if isinstance(value, (list, dict)):
                value = unpack(pack(value))  # decoded packets are shared between receivers
            fn(topic, value, sender)

    def kin(self) -> NeighborView:
        """Neighbours sharing at least one swarm with this robot."""
        return self._subset(self.swarm_mask(self._own_swarms()))

    def nonkin(self) -> NeighborView:
        """Neighbours sharing no swarm with this robot."""
        return self._subset(~self.swarm_mask(self._own_swarms()))
