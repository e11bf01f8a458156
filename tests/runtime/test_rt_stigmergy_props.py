"""Property tests: stigmergy replicas converge whatever the order, duplication and loss of
messages, over random topologies, with late joiners and deletions."""
from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from runtime import VM, Script, TickIn, VMConfig
from runtime.packet import Outbox
from runtime.stigmergy import StigmergyHub

RULES = ["lww", "min", "max:cost"]


def _state(vm: VM, sid=1) -> dict:
    s = vm.hub.stigs.get(sid)
    if s is None:
        return {}
    return {k: (e.stamp, e.writer, e.deleted, e.raw) for k, e in s.entries.items()}


# --- the merge alone: commutative, associative, idempotent ---------------------------------

def _hub(rid: int) -> StigmergyHub:
    return StigmergyHub(rid, Outbox(rid, 1 << 16, {"broadcast": 8, "stigmergy": 1 << 16,
                                                    "barrier": 8, "swarm": 8}),
                        digest_period=10, digest_max=8, query_backoff=0, tombstone_ttl=1e9)


versions = st.lists(st.tuples(
    st.sampled_from(["a", "b", 3]),               # key
    st.integers(1, 6),                             # stamp
    st.integers(0, 4),                             # writer
    st.integers(0, 6),                             # base
    st.booleans(),                                 # tombstone
    st.integers(0, 5)), min_size=1, max_size=25)   # value / cost


@settings(max_examples=150, deadline=None)
@given(vs=versions, rule=st.sampled_from(RULES), data=st.data())
def test_merge_is_order_and_duplicate_insensitive(vs, rule, data):
    from runtime.packet import pack
    items = []
    for key, stamp, writer, base, dead, v in vs:
        value = {"cost": v} if rule == "max:cost" else v
        items.append([1, rule, key, stamp, writer, base, 0.0 if dead else None,
                      pack(None if dead else value)])
    # make (stamp, writer) identify one version, as in a real run
    uniq = {(i[2], i[3], i[4]): i for i in items}
    items = list(uniq.values())
    finals = []
    for _ in range(3):
        order = data.draw(st.permutations(items + data.draw(
            st.lists(st.sampled_from(items), max_size=10))))
        h = _hub(99)
        h.on_entries(order)
        s = h.stigs[1]
        finals.append({k: (e.stamp, e.writer) for k, e in s.entries.items()})
        assert s.digest_hash == _xor(s.entries.values())
    assert finals[0] == finals[1] == finals[2]


def _xor(entries) -> int:
    h = 0
    for e in entries:
        h ^= e.hash
    return h


def test_min_rule_keeps_the_smaller_bid_and_refuses_a_larger_put():
    h = _hub(1)
    s = h.open("bids", "min:cost")
    assert s.put("t0", {"cost": 5.0, "guide": 1})
    h.on_entries([["bids", "min:cost", "t0", 9, 2, 0, None,
                   __import__("msgpack").packb({"cost": 3.0, "guide": 2})]])
    assert s.get("t0")["guide"] == 2
    assert not s.put("t0", {"cost": 4.0, "guide": 1})    # refused: larger than held
    assert s.delete("t0")
    assert s.put("t0", {"cost": 4.0, "guide": 1})        # a new auction after the delete


# --- whole VMs over lossy, duplicating, reordering networks --------------------------------

class Writer(Script):
    """Performs the scheduled puts/deletes of its robot."""

    def __init__(self, ops: dict[int, list], rule: str) -> None:
        self.ops, self.rule = ops, rule

    def init(self, robot) -> None:
        self.s = robot.stigmergy(1, merge=self.rule)

    def step(self, robot) -> None:
        for key, v in self.ops.get(robot.step_count, ()):
            if v is None:
                self.s.delete(key)
            else:
                self.s.put(key, {"cost": v} if self.rule == "max:cost" else v)


def _topology(n: int, rng: np.random.Generator, extra: int) -> list[set[int]]:
    adj = [set() for _ in range(n)]
    for i in range(1, n):                       # a random tree keeps it connected
        j = int(rng.integers(0, i))
        adj[i].add(j)
        adj[j].add(i)
    for _ in range(extra):
        a, b = rng.integers(0, n, 2).tolist()
        if a != b:
            adj[a].add(b)
            adj[b].add(a)
    return adj


def _run_net(n, adj, ops, rule, joins, loss, dup, delay, rng, steps, cfg, quiet_from=0):
    vms = [VM(i, Writer(ops.get(i, {}), rule), role="worker", seed=0, params={},
              localization=False, config=cfg) for i in range(n)]
    started = [False] * n
    nbr_ids = [np.array(sorted(a), dtype=np.int32) for a in adj]
    nbr_f = [np.ones(len(a), dtype=np.float32) for a in adj]
    pending: dict[int, list[list]] = {}          # delivery step -> [(dst, pkt)]
    for t in range(steps):
        inbox = [[] for _ in range(n)]
        for dst, pkt in pending.pop(t, ()):
            inbox[dst].append(pkt)
        for i, vm in enumerate(vms):
            if t < joins[i]:
                continue
            if not started[i]:
                vm.start()
                started[i] = True
            box = inbox[i]
            rng.shuffle(box)                     # reordering within a step
            out = vm.tick(TickIn(t, t * 0.1, None, nbr_ids[i], nbr_f[i], nbr_f[i], box, []))
            assert out.error is None, out.error
            if out.packet is None:
                continue
            for j in adj[i]:
                if rng.random() < loss:
                    continue
                copies = 2 if rng.random() < dup else 1
                for _ in range(copies):
                    at = t + 1 + int(rng.integers(0, delay + 1))
                    pending.setdefault(at, []).append((j, out.packet))
        if t > max(max(joins), quiet_from) and t % 5 == 0:
            ref = _state(vms[0])
            if ref and all(_state(v) == ref for v in vms):
                return vms, t
    return vms, None


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(2, 200), seed=st.integers(0, 2**16), rule=st.sampled_from(RULES),
       loss=st.sampled_from([0.0, 0.1, 0.3]), dup=st.sampled_from([0.0, 0.2]),
       delay=st.integers(0, 2), late=st.booleans(), nops=st.integers(1, 12))
def test_replicas_converge(n, seed, rule, loss, dup, delay, late, nops):
    rng = np.random.default_rng(seed)
    adj = _topology(n, rng, extra=n // 2)
    ops: dict[int, dict[int, list]] = {}
    written = set()
    for _ in range(nops):
        r = int(rng.integers(0, n))
        t = int(rng.integers(0, 15))
        key = ["a", "b", "c", 7][int(rng.integers(0, 4))]
        v = None if (key in written and rng.random() < 0.3) else int(rng.integers(0, 9))
        written.add(key)
        ops.setdefault(r, {}).setdefault(t, []).append((key, v))
    # late joiners start after the writes are over and must learn every key from digests
    joins = [int(rng.integers(20, 40)) if late and rng.random() < 0.2 and i not in ops else 0
             for i in range(n)]
    cfg = VMConfig(digest_period=5, query_backoff=0, tombstone_ttl=1e6)
    vms, t = _run_net(n, adj, ops, rule, joins, loss, dup, delay, rng, 600, cfg, quiet_from=15)
    assert t is not None, "replicas did not converge in 600 steps"
    keys_written = {k for r in ops.values() for l in r.values() for k, _ in l}
    ref = _state(vms[0])
    # every key ever written is known everywhere (live or tombstone), none invented
    puts = {k for r in ops.values() for l in r.values() for k, v in l if v is not None}
    assert puts <= set(ref) <= keys_written
