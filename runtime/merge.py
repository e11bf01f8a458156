"""Versions of a stigmergy key and the merge rules that order them.

An ``Entry`` is one version: the value (as msgpack bytes, so it is stored by copy), a 64-bit
Lamport stamp, the writer's robot id, the ``base`` (stamp of the tombstone it was written
over, used by the min/max rules) and, for a tombstone, the deletion time. A ``Rule`` is a
total order on versions: the larger one survives a merge, so replicas converge whatever the
order, loss or duplication of messages (see ``runtime.stigmergy`` for the rules a script
can choose).
"""
from __future__ import annotations

import hashlib
from typing import Any, Callable

from runtime.packet import pack, unpack

Key = int | str
_SCALARS = (int, float, str, bool, bytes, type(None))
_MISSING = object()


class Entry:
    """One version of a key: ``value``, ``robot`` (writer id), ``stamp``, ``deleted``."""

    __slots__ = ("key", "stamp", "writer", "base", "dtime", "raw", "_value", "hash", "_wire",
                 "sent")

    def __init__(self, key: Key, stamp: int, writer: int, base: int, dtime: float | None,
                 raw: bytes) -> None:
        self.key = key
        self.stamp = stamp
        self.writer = writer
        self.base = base          # stamp of the tombstone this version was written over
        self.dtime = dtime        # deletion time (s) for a tombstone, None when live
        self.raw = raw            # value as msgpack bytes
        self._value: Any = _MISSING
        self._wire: tuple[Key, str | None, bytes] | None = None
        self.hash = 0             # set when stored (see _version_hash)
        self.sent = -(1 << 62)    # step this robot last queued it for sending

    # Pickled without the decoded value: the "not decoded" marker is this module's own
    # object, which an unpickled copy would not be (world.checkpoint pickles whole runs).
    def __getstate__(self) -> tuple:
        return tuple(getattr(self, s) for s in self.__slots__ if s != "_value")

    def __setstate__(self, state: tuple) -> None:
        for s, v in zip((s for s in self.__slots__ if s != "_value"), state):
            setattr(self, s, v)
        self._value = _MISSING

    @property
    def value(self) -> Any:
        """The stored value (a fresh copy for lists and dicts); ``None`` for a tombstone."""
        v = self._value
        if v is _MISSING:
            v = None if self.dtime is not None else unpack(self.raw)
            if isinstance(v, _SCALARS):
                self._value = v
            return v
        return v

    @property
    def robot(self) -> int:
        return self.writer

    @property
    def deleted(self) -> bool:
        return self.dtime is not None

    def wire(self, sid: Key, rule: str | None) -> bytes:
        """The packet item for this version (encoded once: relays and repairs reuse it)."""
        w = self._wire
        if w is None or w[0] != sid or w[1] != rule:
            w = self._wire = (sid, rule, pack([sid, rule, self.key, self.stamp, self.writer,
                                               self.base, self.dtime, self.raw]))
        return w[2]

    def __repr__(self) -> str:
        return (f"Entry({self.key!r}, value={self.value!r}, stamp={self.stamp}, "
                f"robot={self.writer}{', deleted' if self.deleted else ''})")


_HASHES: dict[tuple, int] = {}   # per process: the robots of a packed host store the same versions
_HASHES_MAX = 1 << 16


def version_hash(e: Entry) -> int:
    """64-bit hash of a version's identity. Digests xor these, so the hash must not be
    linear over GF(2) (a CRC is: sets of versions would cancel out and collide)."""
    ident = (type(e.key), e.key, e.stamp, e.writer)   # True and 1 pack differently
    h = _HASHES.get(ident)
    if h is None:
        b = pack([e.key, e.stamp, e.writer])
        h = int.from_bytes(hashlib.blake2b(b, digest_size=8).digest(), "little")
        if len(_HASHES) >= _HASHES_MAX:
            _HASHES.clear()
        _HASHES[ident] = h
    return h


# --- merge rules ------------------------------------------------------------------------

MergeFn = Callable[[Key, Entry, Entry], Entry]


def _newer(a: Entry, b: Entry) -> bool:
    return (a.stamp, a.writer) > (b.stamp, b.writer)


class Rule:
    """A merge rule: ``wins(key, new, cur)`` is True if version ``new`` replaces ``cur``."""

    def __init__(self, name: str | None, fn: MergeFn | None = None) -> None:
        self.name = name          # sent on the wire (None = "lww", custom rules send None)
        self.fn = fn
        self.sign = 0
        self.field: str | None = None
        if name is not None:
            kind, _, field = name.partition(":")
            if kind not in ("min", "max") or (kind != name and not field):
                raise ValueError(f"stigmergy merge rule {name!r}: expected 'lww', 'min', "
                                 f"'max', 'min:<field>', 'max:<field>' or a callable")
            self.sign = -1 if kind == "min" else 1
            self.field = field or None

    def _metric(self, e: Entry) -> Any:
        v = e.value
        return v.get(self.field) if self.field is not None and isinstance(v, dict) else v

    def wins(self, key: Key, new: Entry, cur: Entry) -> bool:
        if self.fn is not None:
            return self.fn(key, cur, new) is new
        if self.sign == 0:
            return _newer(new, cur)
        if new.base != cur.base:
            return new.base > cur.base
        nlive, clive = new.dtime is None, cur.dtime is None
        if nlive != clive:
            return nlive
        if nlive:
            a, b = self._metric(new), self._metric(cur)
            try:
                if a != b:
                    return (a > b) if self.sign > 0 else (a < b)
            except TypeError:
                pass  # incomparable values: fall back to the stamp order
        return _newer(new, cur)


LWW = Rule(None)


def make_rule(merge: str | MergeFn | None) -> Rule:
    """The rule for a script's ``merge=`` argument (None and "lww" share one instance)."""
    if merge is None or merge == "lww":
        return LWW
    if callable(merge):
        return Rule(None, merge)
    if isinstance(merge, str):
        return Rule(merge)
    raise TypeError(f"stigmergy merge rule must be a str or a callable, not "
                    f"{type(merge).__name__}")
