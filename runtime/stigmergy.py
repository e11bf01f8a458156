"""``robot.stigmergy(sid)``: virtual stigmergy, a key-value table every robot replicates.

Buzz's virtual stigmergy, made a convergent replicated data type::

    cps = robot.stigmergy(7)
    cps.put("density", 0.7)            # -> True if stored (and flooded)
    cps.get("density")                 # -> 0.7, or None (local read, never blocks)
    cps.delete("density")              # a tombstone, garbage-collected later
    cps.size(); cps.foreach(lambda key, value, robot: ...)

    bids = robot.stigmergy(8, merge="min")   # "keep the smaller bid"

Semantics:

- Every entry carries a 64-bit Lamport stamp and its writer's id. A put stamps
  ``max(stamps seen in this stigmergy) + 1``, so a write made after seeing another wins it.
- The merge rule decides which of two versions of a key survives. It must be a total order
  on versions so that replicas converge whatever the order, loss or duplication of messages.
  Built in: ``"lww"`` (default: the larger ``(stamp, writer)``), ``"min"`` / ``"max"``
  (smaller / larger value, ties by stamp), ``"min:<field>"`` / ``"max:<field>"`` (compare
  ``value[field]`` of dict values). Under min/max, a delete beats every earlier value and a
  put made after seeing the delete beats the delete, so an auction can be re-run. A callable
  ``fn(key, local, remote) -> Entry`` (returning one of its arguments) is also accepted, but
  a robot relaying a stigmergy it never opened only knows the built-in rules.
- A put is merged like a remote update: under "min" a larger bid than the one held is refused
  (``put`` returns False). A put of the value already held does nothing (no re-flood).
- Values are stored by copy (as msgpack bytes): mutating a dict after ``put`` or after
  ``get`` does not change the replica.
- Every robot relays every stigmergy it hears, whether its script opened it or not, once;
  if fewer than ``VMConfig.digest_redundancy`` neighbours echo a new version within
  ``VMConfig.echo_delay`` steps it resends it (twice at most): cheap insurance on lossy,
  sparse links, silent in dense swarms. A stigmergy this robot never opened (one it only
  relays, such as the guides' auction for a worker) is relayed at once by about
  ``VMConfig.relay_fanout`` robots of each neighbourhood (chosen by a hash of the version
  and the robot id, in proportion to the neighbour count); the others relay it at the echo
  check only if fewer than ``digest_redundancy`` copies reached them by then. So a flood
  through a dense swarm costs each robot a few receptions per version, not one per
  neighbour, and still reaches every robot (and the digests repair what it missed). The
  same draw picks who answers a stale version and who re-sends a version when a
  neighbour's digest differs: a digest is heard by the whole neighbourhood at once.
- In a dense swarm every version is heard from every neighbour that relayed it: a packet
  holding only versions this robot already has costs one set comparison (the decoded
  packet carries its items' identities, see ``packet.Items``), a loser heard again is
  answered without running the merge rule again, and a version queued in this step or the
  last is not queued again however many neighbours' digests ask for it (their packets were
  built before our copy reached them: ``StigmergyHub.send``).
- Anti-entropy: robots exchange small digests (entry count, hash and Lamport clock per
  replica, and a summary over all replicas) on a Trickle timer, between ``VMConfig.digest_period`` and
  ``digest_period_max`` steps apart; on a mismatch both sides re-send what the other lacks, so
  late joiners and robots that lost packets still learn every key (see ``StigmergyHub``). A
  digest of a replica small enough (``StigmergyHub.filter_max`` entries) carries a filter of
  the versions it holds (one bit per version in 16 or more bits per version, salted by the
  sender's step over ``SALT_STEPS``, so neighbours share a salt and each robot keeps its
  filter up to date as it stores): a neighbour sends the versions whose bits are clear, the
  ones its sender lacks. A version whose bit another one set is hidden from that
  neighbour's digests until the salt changes, ``SALT_STEPS`` steps at most (about one
  version in 16 of those it lacks; the flood and the echo check still send it). A robot
  answers a differing digest with its own (so the sender re-sends what this robot lacks)
  only if the sender may hold a version it lacks (its count exceeds the versions of ours
  its filter holds), and then only if drawn, about ``relay_fanout`` robots of the
  neighbourhood in a step: what the sender re-sends reaches them all. A digest
  without a filter (a larger replica) gets the versions stamped above its clock, or, if there
  are none, the whole replica at most once per ``digest_period`` steps.
- ``get`` of an unknown key asks the neighbours, then again after ``VMConfig.query_backoff``
  steps and at doubling intervals; a query is answered by robots holding the key and never
  forwarded.
- Tombstones are kept ``VMConfig.tombstone_ttl`` seconds after the delete, then dropped; a
  robot partitioned away for longer than that may bring a deleted value back.

``onconflict(fn)`` sets the merge rule (Buzz's conflict handler, as a total order);
``onconflictlost(fn(key, entry))`` is called when an entry this robot wrote is replaced by
another robot's.
"""
from __future__ import annotations

import hashlib
from collections import deque
from typing import Any, Callable, Iterator

from runtime.merge import LWW, Entry, Key, MergeFn, Rule, make_rule, version_hash
from runtime.packet import HEADER_RESERVE, Items, Outbox, pack
from runtime.trickle import Trickle

__all__ = ["Entry", "Stigmergy", "StigmergyHub"]

ECHO_ROUNDS = 2   # resends of a version that too few neighbours echoed
SALT_STEPS = 16   # a digest filter's salt is the sender's step over this: robots share it
_M64 = 0xFFFFFFFFFFFFFFFF


def filter_mix(salt: int) -> int:
    """The 64-bit value a digest's salt xors into every version hash it filters."""
    return (salt * 0x9E3779B97F4A7C15 + 0x632BE59BD9B4E019) & _M64


def filter_bit(h: int, mix: int, bits: int) -> int:
    """A version's bit in a digest's filter of ``bits`` bits (a power of two <= 2**16): the
    top bits of its mixed 64-bit hash."""
    return ((((h ^ mix) * 0x2545F4914F6CDD1D) & _M64) >> 48) & (bits - 1)


def filter_bits(count: int) -> int:
    """The bits of a digest's filter of ``count`` versions: a power of two, 16 a version at
    least (one version in about 16 shares its bit with another), 64 at least."""
    return max(64, 1 << (16 * count - 1).bit_length())


class _Filter:
    """A replica's filter under one salt and size: the bit set, and the keys of each bit."""

    __slots__ = ("salt", "bits", "mix", "set", "keys")

    def __init__(self, salt: int, bits: int, entries: dict[Key, Entry]) -> None:
        self.salt, self.bits, self.mix = salt, bits, filter_mix(salt)
        self.set = 0
        self.keys: dict[int, list[Key]] = {}
        for k, e in entries.items():
            self.add(k, e)

    def add(self, key: Key, e: Entry) -> None:
        i = filter_bit(e.hash, self.mix, self.bits)
        keys = self.keys.get(i)
        if keys is None:
            self.keys[i] = [key]
            self.set |= 1 << i
        else:
            keys.append(key)   # two versions held share a bit

    def remove(self, key: Key, e: Entry) -> None:
        i = filter_bit(e.hash, self.mix, self.bits)
        keys = self.keys[i]
        keys.remove(key)
        if not keys:
            del self.keys[i]
            self.set &= ~(1 << i)


class Stigmergy:
    """This robot's replica of one virtual stigmergy (see the module docs)."""

    # see _filtered(), kept up to date by _store; a class default, so a replica unpickled
    # from an older checkpoint has it too
    _filter: _Filter | None = None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_filter", None)   # a cache: rebuilt when next asked
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.__dict__.pop("_filter", None)   # a checkpoint's of older code is another shape

    def __init__(self, hub: "StigmergyHub", sid: Key, rule: Rule, cls: str) -> None:
        self._hub = hub
        self.id = sid
        self.rule = rule
        self.cls = cls             # outbox traffic class: "stigmergy" or "barrier"
        self.entries: dict[Key, Entry] = {}
        self.clock = 0             # largest stamp seen
        self.digest_hash = 0       # xor of the entries' hashes
        self.live = 0
        self.opened = False        # opened by the script (else: only relayed)
        self.changes = 0           # counts stores and collections, so readers can cache
        self._lost: Callable[[Key, Entry], Any] | None = None
        self._last_repair = -(10**9)
        self._part: int | None = None   # this replica's share of the summary hash
        # versions stored lately: key -> [stamp, writer, copies heard, resends left]
        self._echo: dict[Key, list[int]] = {}

    # -- script API --

    def put(self, key: Key, value: Any) -> bool:
        """Store ``value`` under ``key`` and flood it; False if the merge rule refuses it."""
        if not isinstance(key, (int, str)):
            raise TypeError(f"stigmergy key must be int or str, not {type(key).__name__}")
        raw = pack(value)
        cur = self.entries.get(key)
        if cur is not None and cur.dtime is None and cur.raw == raw:
            return True
        return self._local(key, raw, None, cur, f"stigmergy {self.id!r} key {key!r}")

    def delete(self, key: Key) -> bool:
        """Delete ``key`` (a tombstone that floods like a put); False if absent."""
        cur = self.entries.get(key)
        if cur is None or cur.dtime is not None:
            return False
        return self._local(key, b"\xc0", float(self._hub.time), cur, f"delete {key!r}")

    def get(self, key: Key) -> Any:
        """The value under ``key`` in this replica, or ``None``."""
        e = self.entries.get(key)
        if e is None:
            self._hub.query(self, key)
            return None
        return e.value

    def entry(self, key: Key) -> Entry | None:
        """The full version held for ``key`` (value, robot, stamp, deleted), or ``None``."""
        return self.entries.get(key)

    def size(self) -> int:
        """Number of live keys."""
        return self.live

    def keys(self) -> list[Key]:
        return [k for k, e in self.entries.items() if e.dtime is None]

    def foreach(self, fn: Callable[[Key, Any, int], Any]) -> None:
        """Call ``fn(key, value, robot)`` for each live key."""
        for k, e in list(self.entries.items()):
            if e.dtime is None:
                fn(k, e.value, e.writer)

    def __iter__(self) -> Iterator[Key]:
        return iter(self.keys())

    def onconflict(self, fn: MergeFn) -> None:
        """Set the merge rule: ``fn(key, local, remote)`` returns the version to keep."""
        self.rule = Rule(None, fn)
        self._hub.answered.clear()

    def onconflictlost(self, fn: Callable[[Key, Entry], Any]) -> None:
        """Call ``fn(key, entry)`` when a version this robot wrote is replaced by another's."""
        self._lost = fn

    # -- machinery --

    def _local(self, key: Key, raw: bytes, dtime: float | None, cur: Entry | None,
               what: str) -> bool:
        stamp = self.clock + 1
        if cur is None:
            base = 0
        else:
            base = cur.stamp if cur.dtime is not None else cur.base
            if dtime is not None:
                base = stamp
        e = Entry(key, stamp, self._hub.robot_id, base, dtime, raw)
        if cur is not None and not self.rule.wins(key, e, cur):
            return False
        wire = e.wire(self.id, self.rule.name)
        self._hub.outbox.push(self.cls, ("g", self.id, key), "g", wire, what)  # may raise
        e.sent = self._hub.step
        self.clock = stamp
        self._store(key, e, cur)
        return True

    def _store(self, key: Key, e: Entry, cur: Entry | None) -> None:
        hub = self._hub
        hub.changed(self)
        hub.echo_later(self, key, e)
        held = hub.held
        if cur is not None:
            self.digest_hash ^= cur.hash
            self.live -= cur.dtime is None
            held.discard((self.id, key, cur.stamp, cur.writer))
        held.add((self.id, key, e.stamp, e.writer))
        self.entries[key] = e
        e.hash = version_hash(e)
        self.digest_hash ^= e.hash
        self.live += e.dtime is None
        f = self._filter
        if f is not None:
            if cur is None and filter_bits(len(self.entries)) != f.bits:
                self._filter = None   # a new key changed the filter's size: rebuilt when asked
            else:
                if cur is not None:
                    f.remove(key, cur)
                f.add(key, e)

    def merge(self, key: Key, stamp: int, writer: int, base: int, dtime: float | None,
              raw: bytes) -> bool:
        """Merge a remote version; True if it changed the replica (and was relayed)."""
        hub = self._hub
        cur = self.entries.get(key)
        if cur is not None and cur.stamp == stamp and cur.writer == writer:
            hub.stats["duplicates"] += 1
            hub.echoed((self.id, key, stamp, writer))
            return False
        if stamp > self.clock:
            self.clock = stamp
        if dtime is not None and hub.time - dtime > hub.tombstone_ttl:
            return False  # an expired tombstone: already collected elsewhere
        rule = self.rule
        if cur is not None and rule is LWW and (stamp, writer) < (cur.stamp, cur.writer):
            hub.answer(self, key, cur)   # the sender is behind (the case below, without an Entry)
            return False
        e = Entry(key, stamp, writer, base, dtime, raw)
        try:
            keep_ours = cur is not None and not rule.wins(key, e, cur)
        except Exception:
            hub.on_error()  # a script's merge rule raised: keep what we hold
            return False
        if keep_ours:
            # The sender is behind: send it (and everyone around) the version we hold.
            # Remember the loser: the neighbours that relayed it are heard again (and
            # ``on_entries`` then answers without decoding its value for the rule).
            hub.beaten_by(self, key, stamp, writer, cur)
            hub.answer(self, key, cur)
            return False
        hub.stats["merges"] += 1
        self._store(key, e, cur)
        if self.opened or hub.relays_now(self, key, e):
            hub.send(self, key, e)
        if cur is not None and cur.writer == hub.robot_id and writer != hub.robot_id \
                and self._lost is not None:
            try:
                self._lost(key, cur)
            except Exception:
                hub.on_error()
        return True

    def repair_missing(self, salt: int, theirs: tuple[int, int], step: int) -> int:
        """A neighbour's digest differs and carries its filter ``theirs`` (bits, bit set;
        salted with ``salt``): send the versions whose bits are clear, which it lacks. Of a
        replica this robot only relays, only the versions it is chosen for, as in
        :meth:`repair`. Returns how many versions held here it lacks (sent or not)."""
        bits, their_set = theirs
        f = self._filtered(salt, bits)
        missing = f.set & ~their_set
        if not missing:
            return 0
        by_bit = f.keys
        hub = self._hub
        send = hub.send
        chosen = None if self.opened else hub.chosen
        entries = self.entries
        recent = hub.step - 1
        lacked = 0
        while missing:
            low = missing & -missing
            missing ^= low
            keys = by_bit[low.bit_length() - 1]
            lacked += len(keys)
            for k in keys:
                e = entries[k]
                # queued in this step or the last: on its way (send() would not queue it)
                if e.sent < recent and (chosen is None or chosen(e, step)):
                    send(self, k, e)
        return lacked

    def _filtered(self, salt: int, bits: int) -> _Filter:
        """The filter of the versions held, a ``bits``-bit set under ``salt``. Kept while the
        salt (the sender's step over ``SALT_STEPS``) and the size hold: a store updates it."""
        f = self._filter
        if f is None or f.salt != salt or f.bits != bits:
            f = self._filter = _Filter(salt, bits, self.entries)
        return f

    def repair(self, their_clock: int, step: int, period: int) -> None:
        """A neighbour's digest differs: send what it cannot have seen (stamps above its
        clock); if that is nothing, re-send every entry, at most once per ``period`` steps.
        Versions sent in this step or the last are on their way already (``StigmergyHub.send``):
        a digest heard while a flood passes does not send the replica again. Of a replica this
        robot only relays, it sends only the entries it is chosen for (``StigmergyHub.chosen``),
        as it relays and answers: the whole neighbourhood hears the same digest."""
        hub = self._hub
        send = hub.send
        newer = False
        # a replica this robot only relays: the robots chosen for a version (a new draw each
        # step, so every robot is chosen some time) answer for the neighbourhood
        chosen = None if self.opened else hub.chosen
        if self.clock > their_clock:   # else no entry is newer (clock >= every stamp held)
            for k, e in self.entries.items():
                if e.stamp > their_clock:
                    if chosen is None or chosen(e, step):
                        send(self, k, e)
                    newer = True
        if newer or step - self._last_repair < period:
            return
        self._last_repair = step
        for k, e in self.entries.items():
            if chosen is None or chosen(e, step):
                send(self, k, e)

    def collect(self, now: float, ttl: float) -> None:
        """Drop tombstones older than ``ttl`` seconds."""
        if self.live == len(self.entries):
            return  # no tombstone: nothing to scan (a swarm's replicas hold O(guides) keys)
        dead = [k for k, e in self.entries.items() if e.dtime is not None and now - e.dtime > ttl]
        held = self._hub.held
        if dead:
            self._filter = None
        for k in dead:
            e = self.entries.pop(k)
            self.digest_hash ^= e.hash
            held.discard((self.id, k, e.stamp, e.writer))
        if dead:
            self._hub.changed(self, news=False)
            self._hub.answered.clear()   # a collected key takes any version again

    def part(self) -> int:
        """Hash of (sid, count, digest): the summary xors these over the replicas."""
        if self._part is None:
            b = pack([self.id, len(self.entries), self.digest_hash])
            self._part = int.from_bytes(hashlib.blake2b(b, digest_size=8).digest(), "little")
        return self._part

    def digest(self, salt: int | None = None) -> bytes:
        """``[sid, rule, count, hash, clock]`` as sent in the packet's "d" field; with a
        ``salt``, followed by it and the filter of the versions held (see
        :meth:`repair_missing`)."""
        head = [self.id, self.rule.name, len(self.entries), self.digest_hash, self.clock]
        if salt is None:
            return pack(head)
        bits = filter_bits(len(self.entries))
        return pack(head + [salt, self._filtered(salt, bits).set.to_bytes(bits // 8, "little")])

    def snapshot(self) -> dict:
        return {"rule": self.rule.name or ("custom" if self.rule.fn else "lww"),
                "clock": self.clock,
                "entries": {str(k): {"value": e.value, "robot": e.writer, "stamp": e.stamp,
                                     "deleted": e.deleted} for k, e in self.entries.items()}}


# --- all replicas of one robot ------------------------------------------------------------

class StigmergyHub:
    """Every stigmergy replica of one robot, and the digest / query / GC machinery.

    Anti-entropy: one Trickle timer per robot for a *summary* of all its replicas (number
    of non-empty replicas and a hash over their digests). When the timer fires the robot
    sends the summary and the digests of up to ``digest_max`` replicas (rotating). A
    neighbour whose summary differs restarts its timer and answers with its own digests; a
    per-replica digest that differs makes both sides re-send what the other lacks (told by
    the digest's filter when the replica has at most ``filter_max`` entries; the answering
    digest comes from a few drawn robots of the neighbourhood, and with a filter only when
    the sender holds something the receiver lacks). A robot
    holding nothing takes part too (its summary is empty), so a late joiner is noticed even
    where its neighbours' timers are suppressed by their other neighbours.
    """

    def __init__(self, robot_id: int, outbox: Outbox, *, digest_period: int, digest_max: int,
                 query_backoff: int, tombstone_ttl: float, digest_period_max: int | None = None,
                 digest_redundancy: int = 2, on_error: Callable[[], None] | None = None,
                 echo_delay: int = 2, relay_fanout: int = 0) -> None:
        self.robot_id = robot_id
        self.outbox = outbox
        # called inside ``except`` when a script callback (merge rule, onconflictlost) raised
        self.on_error = on_error or _nothing
        self.digest_period = digest_period
        self.digest_max = digest_max
        self.query_backoff = query_backoff
        self.tombstone_ttl = tombstone_ttl
        self.trickle = Trickle(digest_period,
                               max(digest_period, digest_period_max or 8 * digest_period),
                               digest_redundancy, robot_id + 1)
        self.stigs: dict[Key, Stigmergy] = {}
        self.step = 0
        self.time = 0.0
        self._summary: tuple[int, int] | None = None
        self._queried: dict[tuple, tuple[int, int]] = {}   # (sid, key) -> (step, gap)
        self._digest_sent: dict[Key, int] = {}
        self._digest_rr = 0
        self._nbrs: set[int] = set()
        self.echo_delay = echo_delay
        self.relay_fanout = relay_fanout
        self._salt = ((robot_id + 1) * 0x9E3779B97F4A7C15) & 0xFFFFFFFFFFFFFFFF
        self._nbr_count = 0
        self._echoes: deque[tuple[int, Stigmergy, Key]] = deque()   # (due step, replica, key)
        # echo checks still waiting for echoes: identity (sid, key, stamp, writer) -> the
        # record in its replica's _echo dict, so a packet is matched against them in one
        # set operation rather than item by item
        self._waiting: dict[tuple, list[int]] = {}
        # identities (sid, key, stamp, writer) of every version held, for on_entries
        self.held: set[tuple] = set()
        # versions lately refused by the merge rule: identity -> (replica, key, the version
        # that beat it, rule); valid while that version is held under that rule
        self._beaten: dict[tuple, tuple] = {}
        # versions refused (by a built-in rule) whose answer, the version held, was queued at
        # step t: {t: identities}, for t in (step - 1, step). Heard again, they are skipped:
        # their answer is on its way (``send`` would not queue it again) and the rule, a
        # total order, refuses them again whatever replaced the version held since.
        self.answered: dict[int, set[tuple]] = {}
        self.stats = {"merges": 0, "duplicates": 0, "digest_mismatch": 0,
                      "summary_mismatch": 0, "queries": 0, "resends": 0}

    @property
    def filter_max(self) -> int:
        """Entries of the largest replica whose digest carries a filter: one of at most a
        quarter of a packet (:func:`filter_bits`)."""
        room = (self.outbox.budget - HEADER_RESERVE) // 4 * 8   # bits
        if room < 64:
            return 0
        return (1 << (room.bit_length() - 1)) // 16   # the largest power of two that fits

    # -- replicas --

    def open(self, sid: Key, merge: str | MergeFn | None = None, *, cls: str = "stigmergy"
             ) -> Stigmergy:
        """The replica ``sid``, created if needed; a ``merge`` given replaces the rule."""
        if not isinstance(sid, (int, str)):
            raise TypeError(f"stigmergy id must be int or str, not {type(sid).__name__}")
        s = self.stigs.get(sid)
        if s is None:
            s = self.stigs[sid] = Stigmergy(self, sid, make_rule(merge), cls)
        elif merge is not None:
            s.rule = make_rule(merge)
            self.answered.clear()
        s.opened = True
        return s

    def _replica(self, sid: Key, rule: str | None) -> Stigmergy:
        s = self.stigs.get(sid)
        if s is None:
            cls = "barrier" if isinstance(sid, str) and sid.startswith("!bar:") else "stigmergy"
            try:
                r = make_rule(rule)
            except ValueError:
                r = LWW
            s = self.stigs[sid] = Stigmergy(self, sid, r, cls)
        return s

    def changed(self, s: Stigmergy, news: bool = True) -> None:
        """Replica ``s`` changed; with ``news``, neighbours will want to compare soon."""
        s.changes += 1
        s._part = None
        self._summary = None
        if news:
            self.trickle.reset(self.step)

    @property
    def _open(self) -> int:
        """Echo checks still waiting for echoes."""
        return len(self._waiting)

    def echo_later(self, s: Stigmergy, key: Key, e: Entry) -> None:
        """Check in ``echo_delay`` steps that neighbours echoed version ``e`` (flooding sends
        each version once; on a lossy sparse link one resend saves a digest round trip).
        Alone, there is nobody to resend to: the digests serve whoever comes."""
        if self.echo_delay <= 0 or not self._nbr_count:
            return
        old = s._echo.get(key)
        if old is not None:
            self._waiting.pop((s.id, key, old[0], old[1]), None)
        ec = s._echo[key] = [e.stamp, e.writer, 0, ECHO_ROUNDS]
        self._waiting[(s.id, key, e.stamp, e.writer)] = ec
        self._echoes.append((self.step + self.echo_delay, s, key))

    def chosen(self, e: Entry, salt: int = 0) -> bool:
        """Whether this robot is among the about ``relay_fanout`` of its neighbourhood that
        relay and answer with version ``e`` of a replica they never opened (a hash of the
        version and the robot id against the neighbour count)."""
        return self._drawn(e.hash ^ salt)

    def _drawn(self, h: int) -> bool:
        """Whether this robot is among the about ``relay_fanout`` of its neighbourhood drawn
        for the 64-bit value ``h`` (every neighbour draws the same ``h`` against its own id)."""
        fan = self.relay_fanout
        n = self._nbr_count
        if not fan or n <= fan:
            return True
        mix = ((h ^ self._salt) * 0x2545F4914F6CDD1D) & 0xFFFFFFFFFFFFFFFF
        return (mix >> 32) % n < fan

    def relays_now(self, s: Stigmergy, key: Key, e: Entry) -> bool:
        """Whether this robot relays version ``e`` (just stored, of a replica it never
        opened) at once, or leaves it to its echo check (``VMConfig.relay_fanout``)."""
        if s._echo.get(key) is None:
            return True   # no echo check to fall back on
        return self.chosen(e)

    def _unwait(self, s: Stigmergy, key: Key, ec: list[int]) -> None:
        del s._echo[key]
        self._waiting.pop((s.id, key, ec[0], ec[1]), None)

    def echoed(self, ident: tuple) -> None:
        """A copy of held version ``ident`` was heard: count it towards its echo check,
        which is dropped once ``digest_redundancy`` copies were heard (no resend due)."""
        ec = self._waiting.get(ident)
        if ec is not None:
            ec[2] += 1
            if ec[2] >= self.trickle.k:
                self._unwait(self.stigs[ident[0]], ident[1], ec)

    def resend(self) -> None:
        """After the inbox: resend the versions due for their echo check that fewer than
        ``digest_redundancy`` neighbours echoed."""
        step = self.step
        echoes = self._echoes
        while echoes and echoes[0][0] <= step:
            _, s, key = echoes.popleft()
            ec = s._echo.get(key)
            if ec is None:
                continue  # echoed enough already
            e = s.entries.get(key)
            if e is None:   # collected since
                self._unwait(s, key, ec)
                continue
            if e.stamp != ec[0] or e.writer != ec[1]:
                continue  # superseded since; its own check is queued
            if ec[2] >= self.trickle.k or ec[3] <= 0:
                self._unwait(s, key, ec)
                continue
            ec[3] -= 1
            self.stats["resends"] += 1
            e.sent = step
            self.outbox.relay(s.cls, ("g", s.id, key), "g", e.wire(s.id, s.rule.name))
            echoes.append((step + self.echo_delay, s, key))

    def send(self, s: Stigmergy, key: Key, e: Entry) -> None:
        """Queue version ``e`` of ``s[key]`` for the neighbours, unless it was queued in this
        step or the last. One hop per step: whatever a neighbour's packet heard now says, it
        was built before our copy of that step reached it, so that copy (or the one still
        queued) already answers it; a version this robot holds is sent at most once per two
        steps however many neighbours ask. If a copy is lost, the echo check and the next
        digest exchange send it again."""
        step = self.step
        if e.sent >= step - 1:
            return
        e.sent = step
        self.outbox.relay(s.cls, ("g", s.id, key), "g", e.wire(s.id, s.rule.name))

    def beaten_by(self, s: Stigmergy, key: Key, stamp: int, writer: int, cur: Entry) -> None:
        """Remember that version (stamp, writer) of ``s[key]`` lost to ``cur``."""
        beaten = self._beaten
        if len(beaten) >= 256:   # a few live conflicts at a time; bounded memory
            beaten.clear()
        beaten[(s.id, key, stamp, writer)] = (s, key, cur, s.rule)

    def summary(self) -> tuple[int, int]:
        """(number of non-empty replicas, xor of their ``part()``)."""
        if self._summary is None:
            n = h = 0
            for s in self.stigs.values():
                if s.entries:
                    n += 1
                    h ^= s.part()
            self._summary = (n, h)
        return self._summary

    # -- incoming --

    def on_entries(self, items: list[list]) -> None:
        """Merge a packet's "g" items. In a dense swarm most are versions already held,
        relayed by every neighbour: a packet holding only those costs one set comparison
        (and one intersection with the echo checks waiting), and each of the others one set
        lookup (``packet.Items``: the items' identities, computed once per process)."""
        held = self.held
        waiting = self._waiting
        if not isinstance(items, Items):
            items = Items(items)
        idl = items.idl
        if items.ids <= held:
            self.stats["duplicates"] += len(idl)
            if waiting:
                echoed = self.echoed
                for ident in items.ids.intersection(waiting):
                    echoed(ident)
            return
        ids = items.ids
        rest = ids - held
        if waiting:
            echoed = self.echoed
            for ident in ids.intersection(waiting):
                if ident in held:
                    echoed(ident)
        dups = len(idl) - len(rest)
        if dups:
            self.stats["duplicates"] += dups
        for gen in self.answered.values():
            rest = rest - gen    # walks rest (small), not gen
        if not rest:
            return
        # the versions not held, in packet order (the order their answers are queued in)
        order = sorted(rest, key=items.pos.__getitem__) if len(rest) > 1 else rest
        stigs = self.stigs
        beaten = self._beaten
        step = self.step
        for ident in order:
            b = beaten.get(ident)
            if b is not None:
                s, key, cur, rule = b
                if s.entries.get(key) is cur and s.rule is rule:
                    # a loser heard again: the answer of merge
                    if self.answer(s, key, cur) and rule.fn is None:
                        self._answered(ident, step)
                    continue
            it = items[items.pos[ident]]
            sid, rule, key, stamp, writer, base, dtime, raw = it
            s = stigs.get(sid)
            if s is None:
                s = self._replica(sid, rule)
            if not s.merge(key, stamp, writer, base, dtime, raw) and s.rule.fn is None:
                cur = s.entries.get(key)
                if cur is not None and ident not in held and (
                        cur.sent >= step - 1 or not (s.opened or self.chosen(cur))):
                    self._answered(ident, step)

    def _answered(self, ident: tuple, step: int) -> None:
        gen = self.answered.get(step)
        if gen is None:
            gen = self.answered[step] = set()
        gen.add(ident)

    def answer(self, s: Stigmergy, key: Key, cur: Entry) -> bool:
        """A neighbour sent a version that loses to ``cur``: send it ``cur`` (unless this
        robot only relays ``s`` and is not among the ``relay_fanout`` chosen for ``cur``,
        who answer for the neighbourhood). False if nothing is to be done for two steps."""
        if s.opened or self.chosen(cur):
            self.send(s, key, cur)
            return cur.sent >= self.step - 1
        return True

    def on_sync(self, z: list[int] | None, d: list[list] | None) -> None:
        """A neighbour's summary ``z`` and digests ``d`` (either may be missing)."""
        if d:
            self.on_digests(d)
        if z is None:
            return
        n, h = z
        mine = self.summary()
        if mine[0] == n and mine[1] == h:
            self.trickle.heard += 1
            return
        self.stats["summary_mismatch"] += 1
        self.trickle.reset(self.step)
        listed = {it[0] for it in d} if d else set()
        complete = len(listed) == n       # the neighbour listed every replica it holds
        for s in self.stigs.values():
            if not s.entries:
                continue
            if complete and s.id not in listed:
                s.repair(0, self.step, self.digest_period)   # it has none of this one
            elif not complete:
                self._send_digest(s)

    def on_digests(self, items: list[list]) -> None:
        stigs = self.stigs
        for it in items:   # [sid, rule, count, hash, clock(, salt, filter)]
            s = stigs.get(it[0])
            if s is None:
                s = self._replica(it[0], it[1])
            if s.digest_hash == it[3] and len(s.entries) == it[2]:
                continue   # the common case: the neighbour agrees
            self.stats["digest_mismatch"] += 1
            if len(it) == 7:   # with a filter (decoded to (bits, int) by packet.decode)
                lacked = s.repair_missing(it[5], it[6], self.step)
                # It holds it[2] versions, of which at most len - lacked are ours: no more
                # than that and it holds nothing we lack (unless one of ours it lacks shares
                # a bit with one of its own: the next salt tells), so no digest is owed.
                if it[2] <= len(s.entries) - lacked:
                    continue
            else:
                s.repair(it[4], self.step, self.digest_period)
            # So the other side re-sends what we lack: the neighbourhood heard the same
            # digest, and the versions re-sent reach all of it, so about relay_fanout of
            # it answer, drawn anew each step (a robot alone in lacking is drawn in turn,
            # and its own timer's digests ask too).
            if self._drawn(it[3] ^ (self.step * 0x9E3779B97F4A7C15)):
                self._send_digest(s)

    def digest(self, s: Stigmergy) -> bytes:
        """``s``'s digest as this robot sends it (with a filter if ``s`` is small)."""
        if len(s.entries) <= self.filter_max:
            return s.digest((self.step // SALT_STEPS) & 0xFFFFFFFF)
        return s.digest()

    def _send_digest(self, s: Stigmergy) -> None:
        """Queue ``s``'s digest, at most once per ``digest_period`` steps."""
        if self.step - self._digest_sent.get(s.id, -(10**9)) >= self.digest_period:
            self._digest_sent[s.id] = self.step
            self.outbox.relay(s.cls, ("d", s.id), "d", self.digest(s))

    def on_queries(self, items: list[list]) -> None:
        for sid, key in items:
            s = self.stigs.get(sid)
            e = s.entries.get(key) if s is not None else None
            if e is not None:   # queries are rare: answered whatever was sent lately
                e.sent = self.step
                self.outbox.relay(s.cls, ("g", sid, key), "g", e.wire(sid, s.rule.name))

    def query(self, s: Stigmergy, key: Key) -> None:
        """Ask the neighbours for an unknown key: first after ``query_backoff`` steps of
        asking, then at doubling intervals (capped at 64 x), so a key nobody holds costs
        almost nothing."""
        if self.query_backoff <= 0:
            return
        q = (s.id, key)
        prev = self._queried.get(q)
        if prev is not None and self.step - prev[0] < prev[1]:
            return
        if len(self._queried) > 1024:
            self._queried.clear()
        gap = self.query_backoff if prev is None else min(2 * prev[1], 64 * self.query_backoff)
        self._queried[q] = (self.step, gap)
        self.stats["queries"] += 1
        self.outbox.push(s.cls, ("q", s.id, key), "q", pack([s.id, key]), "query")

    # -- each step --

    def tick(self, step: int, time: float, due: bool, nbr_ids: Any = None) -> None:
        """Advance the clock; on ``due`` steps collect tombstones and restart the timer if a
        new neighbour appeared; send the summary and digests when the timer fires."""
        self.step = step
        self.time = time
        answered = self.answered
        if answered:
            for t in [t for t in answered if t < step - 1]:
                del answered[t]
        if nbr_ids is not None:
            self._nbr_count = len(nbr_ids)
        t = self.trickle
        if due:
            for s in self.stigs.values():
                s.collect(time, self.tombstone_ttl)
            if nbr_ids is not None and len(nbr_ids):
                ids = set(nbr_ids.tolist())
                if not ids <= self._nbrs:
                    t.reset(step)
                self._nbrs = ids
        if step >= t.end:
            t.start(step, min(2 * t.interval, t.imax) if t.end else t.imin)
        if t.send > step:
            return
        send_now = t.heard < t.k
        t.send = t.end  # one chance per interval
        if not send_now:
            return
        self.outbox.relay("stigmergy", "z", "z", pack(list(self.summary())))
        live = [s for s in self.stigs.values() if s.entries]
        if live:
            n = min(self.digest_max, len(live))
            first = self._digest_rr % len(live)
            self._digest_rr += n
            for i in range(n):
                s = live[(first + i) % len(live)]
                self._digest_sent[s.id] = step
                self.outbox.relay(s.cls, ("d", s.id), "d", self.digest(s))

    def snapshot(self) -> dict:
        return {str(sid): s.snapshot() for sid, s in self.stigs.items()}


def _nothing() -> None:
    """The default ``on_error`` (a function, not a lambda: a hub pickles)."""
