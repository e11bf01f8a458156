"""Virtual stigmergy: API, Lamport stamps, copies, no re-flood, relays, digests, tombstones,
bounded queries, conflicts."""
from __future__ import annotations

import pytest

from runtime import VMConfig
from runtime.packet import decode, encode, pack, unpack

from rt_helpers import FnScript, line, lone_vm, make_swarm, tick


def test_put_get_size_foreach_delete():
    vm = lone_vm()
    s = vm.robot.stigmergy(5)
    assert s.get("x") is None and s.size() == 0
    assert s.put("x", 1.5) and s.put(3, "three")
    assert s.get("x") == 1.5 and s.get(3) == "three" and s.size() == 2
    seen = []
    s.foreach(lambda k, v, r: seen.append((k, v, r)))
    assert sorted(seen, key=str) == sorted([("x", 1.5, 0), (3, "three", 0)], key=str)
    assert s.delete("x") and s.get("x") is None and s.size() == 1
    assert s.entry("x").deleted and not s.delete("x")
    with pytest.raises(TypeError, match="stigmergy key"):
        s.put(1.5, 0)
    with pytest.raises(TypeError, match="msgpack"):
        s.put("o", object())


def test_values_are_stored_by_copy():
    vm = lone_vm()
    s = vm.robot.stigmergy(1)
    v = {"a": [1, 2]}
    s.put("k", v)
    v["a"].append(3)
    got = s.get("k")
    assert got == {"a": [1, 2]}
    got["a"].append(4)
    assert s.get("k") == {"a": [1, 2]}


def test_unchanged_put_does_not_reflood():
    vm = lone_vm(config=VMConfig(echo_delay=0))
    s = vm.robot.stigmergy(1)
    s.put("k", 0.7)
    assert tick(vm, 1).packet is not None
    s.put("k", 0.7)
    assert tick(vm, 2).packet is None
    assert s.entry("k").stamp == 1


def test_put_stamps_max_seen_plus_one():
    vm = lone_vm(1)
    s = vm.robot.stigmergy(1)
    pkt = pack({"v": 1, "s": 9, "g": [[1, None, "other", 41, 9, 0, None, pack(1)]]})
    tick(vm, 0, [pkt])
    s.put("mine", 2)
    assert s.entry("mine").stamp == 42
    assert s.entry("other").robot == 9


def test_concurrent_writes_larger_robot_id_wins_and_loser_is_told():
    lost = []

    def init(r):
        s = r.stigmergy(1)
        s.onconflictlost(lambda k, e: lost.append((r.id, k, e.value)))
        s.put("leader", r.id)   # both write stamp 1 at the same step
    sw = make_swarm(line(2), lambda: FnScript(init=init), range_m=1.5)
    sw.run(3)
    assert [v.robot.stigmergy(1).get("leader") for v in sw.vms] == [1, 1]
    assert lost == [(0, "leader", 0)]


def test_robots_relay_stigmergies_they_never_opened():
    def step(r):
        if r.id == 0 and r.step_count == 0:
            r.stigmergy(1).put("k", "v")
    sw = make_swarm(line(3), lambda: FnScript(step=step), range_m=1.5)
    sw.run(3)
    assert sw.vms[2].hub.stigs[1].entries["k"].value == "v"
    assert not sw.vms[1].hub.stigs[1].opened


def test_a_version_nobody_echoed_is_resent_a_bounded_number_of_times():
    vm = lone_vm(config=VMConfig(echo_delay=2, digest_period=1000))
    tick(vm, 0, nbrs=[5])                       # a neighbour, that will echo nothing
    vm.robot.stigmergy(1).put("k", 1)
    sent = [tick(vm, t, nbrs=[5]).packet is not None for t in range(1, 12)]
    assert sent == [True, True, False, True] + [False] * 7    # flood at 1, resends at 2 and 4
    assert vm.hub.stats["resends"] == 2
    alone = lone_vm(config=VMConfig(echo_delay=2, digest_period=1000))
    tick(alone, 0)
    alone.robot.stigmergy(1).put("k", 1)
    assert [tick(alone, t).packet is not None for t in range(1, 6)] == [True] + [False] * 4


def test_echoes_heard_cancel_the_resend():
    vm = lone_vm(config=VMConfig(echo_delay=2, digest_period=1000, digest_redundancy=2))
    tick(vm, 0, nbrs=[5, 6])
    vm.robot.stigmergy(1).put("k", 1)
    tick(vm, 1, nbrs=[5, 6])                    # the flood
    e = vm.hub.stigs[1].entries["k"]
    echoes = [encode(n, g=[[1, None, "k", e.stamp, e.writer, e.base, None, e.raw]])
              for n in (5, 6)]                  # both neighbours relay it back
    for t in range(2, 8):
        tick(vm, t, inbox=echoes if t == 2 else (), nbrs=[5, 6])
    assert vm.hub.stats["resends"] == 0 and vm.hub.stats["duplicates"] == 2


def test_late_joiner_learns_every_key_from_digests():
    cfg = VMConfig(digest_period=10)

    def init(r):
        if r.id == 0:
            for k in range(30):
                r.stigmergy(1).put(f"k{k}", k)
    xy = line(4)
    xy[3] = (100.0, 0.0)                         # robot 3 far away, out of range
    sw = make_swarm(xy, lambda: FnScript(init=init), range_m=1.5, config=cfg)
    sw.run(20)
    assert sw.vms[3].hub.stigs == {}
    quiet = sw.vms[2].outbox.sent_packets
    sw.run(30)                                   # converged: only periodic digests
    assert sw.vms[2].outbox.sent_packets - quiet <= 3
    sw.xy[3] = (3.0, 0.0)                        # it joins, next to robot 2
    taken = sw.run(40, until=lambda s: s.vms[3].hub.stigs.get(1) is not None
                   and s.vms[3].hub.stigs[1].size() == 30)
    assert sw.vms[3].hub.stigs[1].size() == 30
    assert taken <= 2 * cfg.digest_period + 2


def test_tombstones_are_collected_and_replicas_still_agree():
    cfg = VMConfig(tombstone_ttl=2.0, digest_period=5)

    def step(r):
        s = r.stigmergy(1)
        if r.id == 0 and r.step_count == 0:
            s.put("gone", 1)
            s.put("kept", 2)
        if r.id == 0 and r.step_count == 10:
            s.delete("gone")
    sw = make_swarm(line(5), lambda: FnScript(step=step), range_m=1.5, config=cfg)
    sw.run(20)
    assert all(v.hub.stigs[1].entries["gone"].deleted for v in sw.vms)
    sw.run(30)                                   # 2 s after the delete: collected
    assert all(set(v.hub.stigs[1].entries) == {"kept"} for v in sw.vms)
    before = sum(v.hub.stats["digest_mismatch"] for v in sw.vms)
    sw.run(20)
    assert sum(v.hub.stats["digest_mismatch"] for v in sw.vms) == before


def test_queries_for_unknown_keys_are_bounded():
    cfg = VMConfig(query_backoff=20, digest_period=1000)

    def step(r):
        if r.id == 0:
            assert r.stigmergy(1).get("nobody-has-it") is None
    sw = make_swarm(line(3), lambda: FnScript(step=step), range_m=1.5, config=cfg)
    sw.run(700)
    assert not sw.errors
    assert sw.vms[0].hub.stats["queries"] == 6            # steps 0, 20, 60, 140, 300, 620
    assert sw.vms[1].outbox.sent_packets == 0             # never answered nor forwarded
    assert sw.vms[2].outbox.sent_packets == 0


def test_query_is_answered_by_a_holder():
    cfg = VMConfig(query_backoff=5, digest_period=1000)
    sw = make_swarm(line(2), lambda: FnScript(), range_m=1.5, config=cfg)
    sw.vms[1].robot.stigmergy(1).put("k", 7)
    sw.vms[1].outbox.queues["stigmergy"].items.clear()   # as if the flood was lost
    assert sw.vms[0].robot.stigmergy(1).get("k") is None   # queues a query
    sw.run(3)
    assert sw.vms[0].robot.stigmergy(1).get("k") == 7


def test_merge_rule_names_are_validated():
    vm = lone_vm()
    with pytest.raises(ValueError, match="merge rule 'smallest'"):
        vm.robot.stigmergy(1, merge="smallest")


def test_digest_traffic_is_bounded():
    cfg = VMConfig(digest_max=4, digest_period=10, digest_period_max=80)
    vm = lone_vm(0, cfg)
    for sid in range(20):
        vm.robot.stigmergy(sid).put("k", sid)
    per_packet, late = [], 0
    for step in range(1, 600):
        out = tick(vm, step)
        n = len(decode(out.packet).get("d", [])) if out.packet else 0
        per_packet.append(n)
        late += n if step >= 300 else 0
    assert max(per_packet) == 4
    assert late <= 20 * (300 // 80 + 1)          # one per stigmergy per 80-step interval


def test_quiet_dense_swarm_suppresses_redundant_digests():
    """Trickle: in a clique of 30 that agrees, a few robots speak per interval, not all."""
    cfg = VMConfig(digest_period=10, digest_period_max=80, digest_redundancy=2)

    def init(r):
        if r.id == 0:
            r.stigmergy(1).put("density", 0.7)
    xy = [(0.1 * (i % 6), 0.1 * (i // 6)) for i in range(30)]
    sw = make_swarm(xy, lambda: FnScript(init=init), config=cfg)
    sw.run(400)
    sent = [v.outbox.sent_packets for v in sw.vms]
    sw.run(400)                                  # five intervals of 80 steps
    quiet = sum(v.outbox.sent_packets for v in sw.vms) - sum(sent)
    assert quiet <= 5 * 6, f"{quiet} packets in 400 quiet steps"
    assert all(v.robot.stigmergy(1).get("density") == 0.7 for v in sw.vms)


def test_digests_tell_apart_replicas_with_different_versions():
    """Same keys, different stamps: an xor of linear hashes (CRC) would cancel out here."""
    from runtime.stigmergy import Entry
    a, b = lone_vm(0).hub, lone_vm(1).hub
    items_a = [[1, None, k, 2 if k < 4 else 1, k, 0, None, pack(0)] for k in range(8)]
    items_b = [[1, None, k, 2 if k < 4 else 3, k, 0, None, pack(1)] for k in range(8)]
    a.on_entries(items_a)
    b.on_entries(items_b)
    assert a.stigs[1].digest_hash != b.stigs[1].digest_hash
    assert isinstance(next(iter(a.stigs[1].entries.values())), Entry)


def test_onconflict_sets_a_custom_rule():
    def longest(key, local, remote):
        a, b = (len(local.value or ""), local.stamp, local.robot), \
            (len(remote.value or ""), remote.stamp, remote.robot)
        return remote if b > a else local

    def init(r):
        s = r.stigmergy(1)
        s.onconflict(longest)
        s.put("name", "x" * (5 if r.id == 0 else 2) + str(r.id))
    sw = make_swarm(line(3), lambda: FnScript(init=init), range_m=1.5)
    sw.run(6)
    assert [v.robot.stigmergy(1).get("name") for v in sw.vms] == ["xxxxx0"] * 3


def test_system_stigmergy_ids_are_reserved():
    with pytest.raises(ValueError, match="reserved"):
        lone_vm().robot.stigmergy("!bar:x")


def test_an_entry_not_yet_read_keeps_its_value_through_a_pickle():
    # world.checkpoint pickles whole runs: a version received but never read must come back
    # with its value, not with the "not decoded" marker of another process
    import pickle

    from runtime.merge import Entry

    fresh = Entry("k", 3, 7, 0, None, pack({"a": [1, 2]}))
    read = Entry("n", 4, 7, 0, None, pack(5))
    assert read.value == 5  # a scalar is cached once read
    tomb = Entry("t", 5, 7, 0, 12.5, pack(None))
    back = pickle.loads(pickle.dumps([fresh, read, tomb]))
    assert [e.value for e in back] == [{"a": [1, 2]}, 5, None]
    assert [(e.key, e.stamp, e.writer, e.dtime, e.raw) for e in back] == \
        [(e.key, e.stamp, e.writer, e.dtime, e.raw) for e in (fresh, read, tomb)]


def _two_replicas():
    """Robot 0 holds k0..k9 (stamps 1..10); robot 1 holds k0..k8 and, from robot 7, a key
    stamped 50: its clock is ahead of every stamp robot 0 holds, yet it lacks k9."""
    a, b = lone_vm(0, VMConfig(echo_delay=0)), lone_vm(1, VMConfig(echo_delay=0))
    sa = a.robot.stigmergy(1)
    for k in range(10):
        sa.put(f"k{k}", k)
    b.hub.on_entries([[1, None, key, e.stamp, e.writer, e.base, None, e.raw]
                      for key, e in sa.entries.items() if key != "k9"]
                     + [[1, None, "far", 50, 7, 0, None, pack(0)]])
    for vm in (a, b):
        vm.outbox.queues["stigmergy"].items.clear()
    return a, b


def _sent_keys(vm) -> list:
    return [key[2] for key in vm.outbox.queues["stigmergy"].items if key[0] == "g"]


def test_a_digest_with_a_filter_gets_exactly_the_versions_its_sender_lacks():
    a, b = _two_replicas()
    b.hub.step = 3
    d = decode(encode(1, d=[unpack(b.hub.digest(b.hub.stigs[1]))]))["d"]
    assert len(d[0]) == 7 and d[0][6][0] == 256    # 10 versions: a filter of 256 bits
    a.hub.step = 4
    a.hub.on_digests(d)
    assert _sent_keys(a) == ["k9"]                 # not the whole replica
    # the same digest without its filter: nothing is stamped above robot 1's clock, so
    # robot 0 falls back to re-sending its whole replica
    a2, b2 = _two_replicas()
    a2.hub.step = 4
    a2.hub.on_digests([d[0][:5]])
    assert sorted(_sent_keys(a2)) == sorted(f"k{k}" for k in range(10))


def test_a_filter_collision_hides_a_version_for_one_salt_only():
    from runtime.stigmergy import filter_bit, filter_mix
    a, b = _two_replicas()
    missing = a.hub.stigs[1].entries["k9"].hash
    others = [e.hash for e in b.hub.stigs[1].entries.values()]

    def filt(salt):
        mix = filter_mix(salt)
        return sum({1 << filter_bit(h, mix, 256) for h in others})
    salt = next(s for s in range(1 << 16)         # a salt under which k9's bit is set
                if filt(s) >> filter_bit(missing, filter_mix(s), 256) & 1)
    for s, expect in ((salt, []), (salt + 1, ["k9"])):
        a.outbox.queues["stigmergy"].items.clear()
        a.hub.step += 2                            # past send()'s two-step dedup
        a.hub.stigs[1].repair_missing(s, (256, filt(s)), a.hub.step)
        assert _sent_keys(a) == expect


def test_only_a_small_replica_s_digest_carries_a_filter():
    vm = lone_vm(0, VMConfig(packet_budget=4096))
    assert vm.hub.filter_max == 256                # 4096-bit filters: a quarter packet
    s = vm.robot.stigmergy(1)
    for k in range(257):
        s.put(k, k)
        if k in (0, 255, 256):
            d = unpack(vm.hub.digest(s))
            assert len(d) == (7 if k < 256 else 5) and (k == 256 or
                                                        len(d[6]) * 8 == max(64, 16 * (k + 1)))


def test_a_replica_pickles_without_its_filter_and_loads_one_of_older_code():
    import pickle
    a, b = _two_replicas()
    s = a.hub.stigs[1]
    d = decode(encode(1, d=[unpack(b.hub.digest(b.hub.stigs[1]))]))["d"]
    a.hub.step = 4
    a.hub.on_digests(d)                            # builds s's filter
    assert s._filter is not None
    assert "_filter" not in s.__getstate__()
    back = pickle.loads(pickle.dumps(a.hub))       # the hub and its replicas, as a checkpoint
    r = back.stigs[1]
    assert r._filter is None
    # what a replica in a checkpoint of older code holds: a filter of another shape
    r.__setstate__({**r.__dict__, "_filter": [0, 256, 0, {}, 0]})
    assert r._filter is None
    back.outbox.queues["stigmergy"].items.clear()
    back.step = 10                                 # past send()'s two-step dedup
    back.on_digests(d)                             # the filter rebuilt: k9 again, alone
    assert _sent_keys(back) == ["k9"]


def _digest_of(vm, step: int) -> list:
    vm.hub.step = step
    return decode(encode(vm.id, d=[unpack(vm.hub.digest(vm.hub.stigs[1]))]))["d"]


def _asked(vm) -> bool:
    """Whether ``vm`` queued its own digest of stigmergy 1 (to be re-sent what it lacks)."""
    return ("d", 1) in vm.outbox.queues["stigmergy"].items


def test_a_digest_is_answered_with_ours_only_if_its_sender_holds_what_we_lack():
    a, _ = _two_replicas()                         # robot 0: k0..k9
    behind = lone_vm(2, VMConfig(echo_delay=0))    # robot 2: k0..k8, nothing robot 0 lacks
    behind.hub.on_entries([[1, None, k, e.stamp, e.writer, e.base, None, e.raw]
                           for k, e in a.hub.stigs[1].entries.items() if k != "k9"])
    behind.outbox.queues["stigmergy"].items.clear()
    a.hub.step = 4
    a.hub.on_digests(_digest_of(behind, 3))
    assert _sent_keys(a) == ["k9"] and not _asked(a)   # what it lacks, and no digest back
    behind.hub.step = 4
    behind.hub.on_digests(_digest_of(a, 3))
    assert _asked(behind)                          # robot 0 holds k9: robot 2 asks for it


def test_a_dense_neighbourhood_lacking_a_version_asks_through_a_few_robots():
    # 60 robots in one neighbourhood lack k9 and hear robot 0's digest every step: about
    # relay_fanout (4) of them answer with their own in a step, not all 60 at once, and the
    # draw is new every step, so the others are drawn in turn (each answers once here: the
    # long digest period keeps their timers and the answers' rate limit out of the way)
    a, _ = _two_replicas()
    held = [[1, None, k, e.stamp, e.writer, e.base, None, e.raw]
            for k, e in a.hub.stigs[1].entries.items() if k != "k9"]

    def asking(fanout: int) -> list[int]:
        cfg = VMConfig(echo_delay=0, relay_fanout=fanout, digest_period=1000)
        vms = [lone_vm(i, cfg) for i in range(2, 62)]
        for vm in vms:
            vm.hub.on_entries(held)
        counts = []
        for step in range(5, 25):
            d = _digest_of(a, step - 1)
            n = 0
            for vm in vms:
                tick(vm, step, nbrs=[v.id for v in vms if v is not vm])
                vm.outbox.queues["stigmergy"].items.clear()
                vm.hub.on_digests(d)
                n += _asked(vm)
            counts.append(n)
        return counts
    few, every = asking(4), asking(0)
    assert every[0] == 60 and sum(every) == 60     # without the draw: all of them at once
    assert max(few) <= 12 and sum(few) >= 30
