"""A refused version heard from many neighbours: answered once, then skipped while the answer
is on its way; echo checks counted by identity."""
from __future__ import annotations

from runtime import VMConfig
from runtime.packet import decode, encode, pack

from rt_helpers import lone_vm, tick


def test_a_refused_bid_heard_from_every_neighbour_is_answered_once_and_skipped():
    vm = lone_vm(config=VMConfig(echo_delay=0, digest_period=1000))
    nbrs = list(range(5, 15))
    tick(vm, 0, nbrs=nbrs)
    bids = vm.robot.stigmergy(1, merge="max")
    bids.put("x", 10)
    tick(vm, 1, nbrs=nbrs)
    loser = [1, "max", "x", 50, 6, 0, None, pack(3)]
    inbox = [encode(n, g=[loser]) for n in nbrs]
    out = tick(vm, 5, inbox=inbox, nbrs=nbrs)
    assert [it[2] for it in decode(out.packet)["g"]] == ["x"]       # answered once
    hub = vm.hub
    assert (1, "x", 50, 6) in hub.answered[5]
    out = tick(vm, 6, inbox=inbox, nbrs=nbrs)                        # on its way: nothing
    assert out.packet is None and bids.get("x") == 10
    # two steps after the answer it is due again, as before
    out = tick(vm, 7, inbox=inbox, nbrs=nbrs)
    assert out.packet is not None and [it[2] for it in decode(out.packet)["g"]] == ["x"]
    # a newer winner replaces the one held: the old loser is still refused
    win = [1, "max", "x", 60, 7, 0, None, pack(20)]
    tick(vm, 8, inbox=[encode(7, g=[win])] + inbox, nbrs=nbrs)
    assert bids.get("x") == 20
    tick(vm, 9, inbox=inbox, nbrs=nbrs)
    assert bids.get("x") == 20


def test_a_new_rule_forgets_the_answers():
    vm = lone_vm(config=VMConfig(echo_delay=0, digest_period=1000))
    tick(vm, 0, nbrs=[5, 6])
    bids = vm.robot.stigmergy(1, merge="max")
    bids.put("x", 10)
    tick(vm, 1, nbrs=[5, 6])
    lower = [1, "max", "x", 50, 6, 0, None, pack(3)]
    tick(vm, 4, inbox=[encode(5, g=[lower])], nbrs=[5, 6])
    assert vm.hub.answered
    vm.robot.stigmergy(1, merge="min")                  # 3 now beats 10
    assert not vm.hub.answered
    tick(vm, 5, inbox=[encode(6, g=[lower])], nbrs=[5, 6])
    assert bids.get("x") == 3


def test_echoes_are_counted_in_a_packet_of_versions_held():
    vm = lone_vm(config=VMConfig(echo_delay=3, digest_period=1000, digest_redundancy=2))
    tick(vm, 0, nbrs=[5, 6])
    cps = vm.robot.stigmergy(1)
    cps.put("a", 1)
    cps.put("b", 2)
    tick(vm, 1, nbrs=[5, 6])
    s = vm.hub.stigs[1]
    items = [[1, None, k, e.stamp, e.writer, e.base, e.dtime, e.raw] for k, e in s.entries.items()]
    assert vm.hub._open == 2
    tick(vm, 2, inbox=[encode(5, g=items), encode(6, g=items[:1])], nbrs=[5, 6])
    assert vm.hub._open == 1                            # "a" echoed twice, "b" once
    tick(vm, 3, inbox=[encode(6, g=items[1:])], nbrs=[5, 6])
    assert vm.hub._open == 0
    for t in range(4, 9):
        tick(vm, t, nbrs=[5, 6])
    assert vm.hub.stats["resends"] == 0
