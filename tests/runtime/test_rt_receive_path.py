"""The receive path of a dense swarm: versions heard again cost no merge, a flood passing is
not answered with repairs, and a loser heard again is answered without the merge rule."""
from __future__ import annotations

from runtime import VMConfig
from runtime.packet import Items, decode, encode, pack

from rt_helpers import FnScript, lone_vm, make_swarm, tick


def _item(e, sid=1, rule=None):
    return [sid, rule, e.key, e.stamp, e.writer, e.base, e.dtime, e.raw]


def test_decoded_entries_carry_their_identities():
    msg = decode(encode(3, g=[[1, None, "k", 5, 2, 0, None, pack(1)],
                              ["s", "min", 4, 7, 9, 0, None, pack(2)]]))
    g = msg["g"]
    assert isinstance(g, Items) and g == [[1, None, "k", 5, 2, 0, None, pack(1)],
                                          ["s", "min", 4, 7, 9, 0, None, pack(2)]]
    assert g.idl == [(1, "k", 5, 2), ("s", 4, 7, 9)] and g.ids == frozenset(g.idl)


def test_a_packet_of_versions_held_is_counted_not_merged():
    vm = lone_vm(config=VMConfig(echo_delay=0, digest_period=1000))
    tick(vm, 0, nbrs=[5, 6])
    cps = vm.robot.stigmergy(1)
    cps.put("a", 1)
    cps.put("b", 2)
    tick(vm, 1, nbrs=[5, 6])
    s = vm.hub.stigs[1]
    held = [_item(s.entries["a"]), _item(s.entries["b"])]
    merges = vm.hub.stats["merges"]
    for t, n in ((2, 5), (3, 6)):
        out = tick(vm, t, inbox=[encode(n, g=held)], nbrs=[5, 6])
        assert out.packet is None                          # nothing to answer or relay
    assert vm.hub.stats["duplicates"] == 4 and vm.hub.stats["merges"] == merges
    # one new version among held ones is merged (and relayed) as before
    new = [1, None, "c", 9, 5, 0, None, pack(3)]
    out = tick(vm, 4, inbox=[encode(5, g=held + [new])], nbrs=[5, 6])
    assert cps.get("c") == 3 and vm.hub.stats["merges"] == merges + 1
    assert [it[2] for it in decode(out.packet)["g"]] == ["c"]


def test_echoes_still_count_while_a_check_waits():
    vm = lone_vm(config=VMConfig(echo_delay=3, digest_period=1000, digest_redundancy=2))
    tick(vm, 0, nbrs=[5, 6])
    vm.robot.stigmergy(1).put("k", 1)                      # its echo check is due at 3
    tick(vm, 1, nbrs=[5, 6])
    e = vm.hub.stigs[1].entries["k"]
    tick(vm, 2, inbox=[encode(5, g=[_item(e)])], nbrs=[5, 6])
    assert vm.hub._open == 1                               # one echo of two
    tick(vm, 3, inbox=[encode(6, g=[_item(e)])], nbrs=[5, 6])
    assert vm.hub._open == 0                               # echoed enough: no check left
    for t in range(4, 9):
        tick(vm, t, nbrs=[5, 6])
    assert vm.hub.stats["resends"] == 0 and vm.hub.stats["duplicates"] == 2


def test_a_digest_heard_while_the_flood_passes_sends_nothing_again():
    def step(r):
        if r.step_count == 1:
            r.stigmergy(1).put("k", 1)

    vm = lone_vm(config=VMConfig(echo_delay=0, digest_period=1000),
                 script=FnScript(step=step))
    tick(vm, 0, nbrs=[5])
    out = tick(vm, 1, nbrs=[5])                            # put and flooded in step 1
    assert [it[2] for it in decode(out.packet)["g"]] == ["k"]
    behind = encode(5, z=[0, 0], d=[])    # the neighbour's step-1 packet: built before ours
    out = tick(vm, 2, inbox=[behind], nbrs=[5])            # reached it, so not answered
    assert out.packet is None or "g" not in decode(out.packet)
    # a step later the neighbour has had our copy: a mismatch now is real, and answered
    out = tick(vm, 3, inbox=[encode(5, z=[0, 0], d=[])], nbrs=[5])
    assert out.packet is not None and [it[2] for it in decode(out.packet)["g"]] == ["k"]


def test_a_loser_heard_again_is_answered_without_the_rule():
    calls = []

    def higher(key, local, remote):
        calls.append(key)
        return remote if remote.value > local.value else local

    vm = lone_vm(config=VMConfig(echo_delay=0, digest_period=1000))
    tick(vm, 0, nbrs=[5, 6, 7])
    bids = vm.robot.stigmergy(1, merge=higher)
    bids.put("x", 10)
    tick(vm, 1, nbrs=[5, 6, 7])
    loser = [1, None, "x", 50, 6, 0, None, pack(3)]        # newer stamp, lower value
    n0 = len(calls)
    out = tick(vm, 3, inbox=[encode(5, g=[loser])], nbrs=[5, 6, 7])
    assert len(calls) == n0 + 1 and bids.get("x") == 10
    assert [it[2] for it in decode(out.packet)["g"]] == ["x"]     # the answer
    out = tick(vm, 4, inbox=[encode(7, g=[loser])], nbrs=[5, 6, 7])
    assert len(calls) == n0 + 1                            # not evaluated again
    assert out.packet is None                              # answered a step ago
    out = tick(vm, 5, inbox=[encode(6, g=[loser])], nbrs=[5, 6, 7])
    assert len(calls) == n0 + 1 and out.packet is not None  # answered again, still no rule
    bids.onconflict(higher)                                # a new rule: evaluated afresh
    tick(vm, 6, inbox=[encode(5, g=[loser])], nbrs=[5, 6, 7])
    assert len(calls) == n0 + 2


def test_a_new_replica_floods_without_a_repair_storm():
    # 36 robots on a grid, Trickle at its fastest: while a new replica floods, the digests
    # of robots it has not reached yet mismatch everywhere; answering those with the entries
    # just sent used to resend the replica (6879 bytes here, digests without filters; then
    # 5304; 6368 now that the 56 digests carry filters of the versions held, 1064 bytes)
    xy = [((i % 6) * 0.8, (i // 6) * 0.8) for i in range(36)]
    # (every robot relays at once here: with relay_fanout the robots that leave the relay to
    # their echo check answer these digests instead, which is test_rt_fanout's subject)
    sw = make_swarm(xy, FnScript, range_m=2.5, config=VMConfig(digest_period=1, relay_fanout=0))
    for k in range(5):
        sw.vms[0].robot.stigmergy(1).put(f"a{k}", k)
    sw.run(10)
    for k in range(5):
        sw.vms[35].robot.stigmergy(2).put(f"b{k}", k)
    before = sum(v.outbox.sent_bytes for v in sw.vms)
    sw.run(10)
    assert all(v.robot.stigmergy(2).get(f"b{k}") == k for v in sw.vms for k in range(5))
    assert all(len(v.hub.held) == 10 for v in sw.vms)
    assert sum(v.outbox.sent_bytes for v in sw.vms) - before < 6500
