"""The radio packet: one msgpack map per robot per control step, and the outbox that fills it.

Wire format (version 1), a msgpack map; every field but ``v`` and ``s`` is optional::

    {"v": 1,                      # format version; any other value is malformed
     "s": <sender robot id>,
     "w": [swarm ids],            # swarm membership gossip
     "b": [[topic, value], ...],  # neighbour broadcasts
     "g": [[sid, rule, key, stamp, writer, base, dtime, raw], ...]   # stigmergy entries
     "z": [count, hash],          # summary of all stigmergy replicas (anti-entropy)
     "d": [[sid, rule, count, hash, clock(, salt, filter)], ...],    # stigmergy digests
     "q": [[sid, key], ...]}      # stigmergy queries (answered, never forwarded)

``raw`` is the entry's value as msgpack bytes (so relays forward it without re-encoding);
``dtime`` is the deletion time (s) of a tombstone, nil for a live value. A digest's optional
``filter`` is a bit set of the versions held (a Bloom filter with one hash, salted by
``salt``, a uint32), little-endian, a power of two from 8 to 8192 bytes long (see
``stigmergy.Stigmergy.repair_missing``).

The outbox keeps one bounded queue per traffic class (broadcast, stigmergy, swarm, barrier)
and fills the packet round-robin between the classes, one item at a time, so no class can
starve the others. Items are encoded once, when queued: the packet is the concatenation of
pre-encoded items, and an item too large for the packet budget raises ``PayloadTooLarge`` at
the call that queued it.
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Any, Hashable

import msgpack

PACKET_VERSION = 1
# Bytes reserved for the map header, "v", "s" and the per-field array headers.
HEADER_RESERVE = 48

# Traffic classes; each packet starts the round-robin one class further along.
CLASSES = ("swarm", "barrier", "stigmergy", "broadcast")
FIELDS = ("w", "b", "g", "z", "d", "q")
WHOLE = ("w", "z")   # fields queued as one pre-encoded value, not as a list of items


class PayloadTooLarge(ValueError):
    """A message does not fit in one packet (``VMConfig.packet_budget`` bytes)."""


class MalformedPacket(ValueError):
    """An incoming packet that does not follow the wire format (counted and dropped)."""


_packer = msgpack.Packer(use_bin_type=True)


def pack(obj: Any) -> bytes:
    """Encode ``obj`` as msgpack; a ``TypeError`` names the offending type."""
    try:
        return _packer.pack(obj)
    except TypeError as exc:
        raise TypeError(f"value is not msgpack-able (int, float, str, bytes, bool, None, "
                        f"list, dict): {exc}") from None


def unpack(data: bytes) -> Any:
    return msgpack.unpackb(data, raw=False, strict_map_key=False, use_list=True)


class _Queue:
    """A bounded, de-duplicating FIFO of pre-encoded items of one traffic class.

    Queuing an item under a key already waiting replaces it in place (the newest version of
    a stigmergy entry, the latest value of a broadcast topic); when the queue is full the
    oldest item is dropped and counted.
    """

    __slots__ = ("items", "cap", "dropped")

    def __init__(self, cap: int) -> None:
        self.items: OrderedDict[Hashable, tuple[str, bytes]] = OrderedDict()
        self.cap = cap
        self.dropped = 0

    def push(self, key: Hashable, field: str, data: bytes) -> None:
        items = self.items
        if key in items:
            items[key] = (field, data)
            return
        if len(items) >= self.cap:
            items.popitem(last=False)
            self.dropped += 1
        items[key] = (field, data)


class Outbox:
    """The per-robot outgoing queues and the packet builder."""

    def __init__(self, sender: int, budget: int, caps: dict[str, int]) -> None:
        self.sender = sender
        self.budget = budget
        self.queues: dict[str, _Queue] = {c: _Queue(caps[c]) for c in CLASSES}
        self._order = [self.queues[c] for c in CLASSES]
        self._rr = 0  # class the next packet starts with, so leftovers rotate fairly
        self.sent_bytes = 0
        self.sent_packets = 0
        self.oversize_dropped = 0

    @property
    def max_item(self) -> int:
        """The largest item (bytes) that fits in a packet on its own."""
        return self.budget - HEADER_RESERVE

    def push(self, cls: str, key: Hashable, field: str, data: bytes, what: str) -> None:
        """Queue one pre-encoded item; ``what`` names it in the oversize error."""
        if len(data) > self.budget - HEADER_RESERVE:
            raise PayloadTooLarge(
                f"{what} is {len(data)} bytes encoded; a packet holds at most "
                f"{self.budget - HEADER_RESERVE} bytes of payload (VMConfig.packet_budget="
                f"{self.budget})")
        self.queues[cls].push(key, field, data)

    def relay(self, cls: str, key: Hashable, field: str, data: bytes) -> None:
        """Queue an item this robot forwards for others: one too large for our budget (a
        sender with a larger one) is dropped and counted, not raised."""
        if len(data) > self.budget - HEADER_RESERVE:
            self.oversize_dropped += 1
            return
        self.queues[cls].push(key, field, data)

    def build(self) -> bytes | None:
        """Take items round-robin from the classes until the budget is full; ``None`` if idle."""
        queues = self._order
        for q in queues:
            if q.items:
                break
        else:
            return None  # the idle step: nothing queued, no packet
        n = len(queues)
        start = self._rr
        self._rr = (start + 1) % n
        active = [queues[(start + i) % n] for i in range(n) if queues[(start + i) % n].items]
        room = self.budget - HEADER_RESERVE
        out: dict[str, list[bytes]] = {}
        while active:
            still = []
            for q in active:
                key, (field, data) = next(iter(q.items.items()))
                if len(data) > room:
                    continue  # this class waits for the next packet
                del q.items[key]
                room -= len(data)
                out.setdefault(field, []).append(data)
                if q.items:
                    still.append(q)
            active = still
        if not out:
            return None
        pkt = assemble(self.sender, out)
        self.sent_bytes += len(pkt)
        self.sent_packets += 1
        return pkt


def assemble(sender: int, fields: dict[str, list[bytes]]) -> bytes:
    """Concatenate pre-encoded items into a version-1 packet."""
    p = msgpack.Packer(use_bin_type=True)
    parts = [p.pack_map_header(2 + len(fields)), p.pack("v"), p.pack(PACKET_VERSION),
             p.pack("s"), p.pack(sender)]
    for name, items in fields.items():
        parts.append(p.pack(name))
        if name in WHOLE:
            parts.append(items[-1])
            continue
        parts.append(p.pack_array_header(len(items)))
        parts.extend(items)
    return b"".join(parts)


def encode(sender: int, **fields: list) -> bytes:
    """Encode a whole packet from Python lists (for tests and tools)."""
    return assemble(sender, {k: [pack(v)] if k in WHOLE else [pack(i) for i in v]
                             for k, v in fields.items() if v is not None})


# --- decoding ---------------------------------------------------------------------------

_KEY_TYPES = (int, str)
_NAMES = frozenset(("v", "s") + FIELDS)


def _check(cond: bool, what: str) -> None:
    if not cond:
        raise MalformedPacket(what)


def decode(data: bytes) -> dict[str, Any]:
    """Decode and validate a packet; raises ``MalformedPacket`` on any deviation.

    Validation is complete before anything is applied, so a bad packet has no effect.
    """
    try:
        msg = unpack(data)
    except Exception as exc:  # msgpack raises several types for garbage
        raise MalformedPacket(f"not msgpack: {type(exc).__name__}") from None
    if type(msg) is not dict:
        raise MalformedPacket("packet is not a map")
    v = msg.get("v")
    if type(v) is not int or v != PACKET_VERSION:
        raise MalformedPacket(f"packet version {v!r} != {PACKET_VERSION}")
    s = msg.get("s")
    if type(s) is not int or not 0 <= s < 2**31:
        raise MalformedPacket("sender id 's' missing or not an int32")
    # the checks below raise only on failure: the common packet (v, s, w, b) is on every
    # robot's path for every neighbour, every step
    if not _NAMES.issuperset(msg):
        name = next(n for n in msg if n not in _NAMES)
        raise MalformedPacket(f"unknown field {name!r}")
    z = msg.get("z")
    if z is not None:
        _check(isinstance(z, list) and len(z) == 2 and type(z[0]) is int and type(z[1]) is int,
               "'z' is not [count, hash]")
    w = msg.get("w")
    if w is not None:
        if type(w) is not list or not all(type(x) is int for x in w):
            raise MalformedPacket("'w' is not a list of ints")
        msg["w"] = frozenset(w)  # decoded once, shared read-only by every receiver
    b = msg.get("b")
    if b is not None:
        if type(b) is not list:
            raise MalformedPacket("'b' is not a list")
        for it in b:
            if type(it) is not list or len(it) != 2 or not isinstance(it[0], _KEY_TYPES):
                raise MalformedPacket("'b' item is not [topic, value]")
    g = msg.get("g")
    if g is not None:
        _check(isinstance(g, list), "'g' is not a list")
        for it in g:
            _check(isinstance(it, list) and len(it) == 8, "'g' item has not 8 fields")
            sid, rule, key, stamp, writer, base, dtime, raw = it
            _check(isinstance(sid, _KEY_TYPES) and isinstance(key, _KEY_TYPES),
                   "'g' sid/key not int or str")
            _check(rule is None or isinstance(rule, str), "'g' rule not str or nil")
            _check(type(stamp) is int and 0 < stamp < 2**63, "'g' stamp not in [1, 2**63)")
            _check(type(writer) is int and 0 <= writer < 2**31, "'g' writer not an int32")
            _check(type(base) is int and 0 <= base < 2**63, "'g' base not in [0, 2**63)")
            _check(dtime is None or isinstance(dtime, (int, float)), "'g' dtime not a number")
            _check(isinstance(raw, bytes), "'g' raw value not bytes")
        msg["g"] = Items(g)
    d = msg.get("d")
    if d is not None:
        _check(isinstance(d, list), "'d' is not a list")
        for it in d:
            _check(isinstance(it, list) and len(it) in (5, 7) and isinstance(it[0], _KEY_TYPES)
                   and (it[1] is None or isinstance(it[1], str))
                   and type(it[2]) is int and type(it[3]) is int and type(it[4]) is int,
                   "'d' item malformed")
            if len(it) == 7:
                _check(type(it[5]) is int and 0 <= it[5] < 2**32, "'d' salt not a uint32")
                f = it[6]
                _check(isinstance(f, bytes) and 8 <= len(f) <= 8192 and not len(f) & (len(f) - 1),
                       "'d' filter not bytes of a power of two from 8 to 8192")
                # (bits, int): once per process, shared by every receiver
                it[6] = (8 * len(f), int.from_bytes(f, "little"))
    q = msg.get("q")
    if q is not None:
        _check(isinstance(q, list), "'q' is not a list")
        for it in q:
            _check(isinstance(it, list) and len(it) == 2 and isinstance(it[0], _KEY_TYPES)
                   and isinstance(it[1], _KEY_TYPES), "'q' item malformed")
    return msg


class Items(list):
    """A decoded packet's "g" list, with ``ids``: the frozenset of its versions' identities
    ``(sid, key, stamp, writer)``, so a receiver holding all of them (a dense swarm's common
    case: the same versions relayed by every neighbour) skips the packet's entries with one
    set comparison (``StigmergyHub.on_entries``)."""

    __slots__ = ("idl", "ids", "pos")

    def __init__(self, items: list) -> None:
        super().__init__(items)
        self.idl = [(it[0], it[2], it[3], it[4]) for it in items]   # in item order
        self.pos = {ident: i for i, ident in enumerate(self.idl)}   # identity -> index
        self.ids = frozenset(self.pos)


# One broadcast packet reaches every neighbour: in a process that runs many VMs (a packed
# host, LocalSwarm) the same bytes are decoded once and the read-only result shared. The
# cache keeps two steps' packets: this step's and the last one's (a packet sent unchanged
# step after step moves forward and stays). Two steps, not until full: where most packets
# are new every step, a cache kept until full is cleared all at once every few hundred
# steps, in the same step in every host of a swarm, and the collector scans it meanwhile.
_CACHE: dict[bytes, Any] = {}   # this step's packets
_LAST: dict[bytes, Any] = {}    # the previous step's
_CACHE_MAX = 16384          # entries in one step's cache
_CACHE_BYTES = 8 << 20      # bytes of packets one step's cache holds at most
_cached_bytes = 0
_cache_step: int | None = None


def decode_shared(data: bytes, step: int | None = None) -> dict[str, Any]:
    """``decode`` with a per-process cache; the result must be treated as read-only.
    ``step``: the receiver's control step; a new one retires the step before last (None:
    the current step's)."""
    global _CACHE, _LAST, _cached_bytes, _cache_step
    if step is not None and step != _cache_step:
        _LAST, _CACHE, _cached_bytes, _cache_step = _CACHE, {}, 0, step
    msg = _CACHE.get(data)
    if msg is None:
        msg = _LAST.get(data)
        if msg is None:
            try:
                msg = decode(data)
            except MalformedPacket as exc:
                msg = exc
        if len(_CACHE) >= _CACHE_MAX or _cached_bytes > _CACHE_BYTES:
            _CACHE.clear()
            _cached_bytes = 0
        _CACHE[data] = msg
        _cached_bytes += len(data)
    if isinstance(msg, MalformedPacket):
        raise msg
    return msg
