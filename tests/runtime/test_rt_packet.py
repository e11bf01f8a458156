"""Packets: version field, budget, oversize errors at the call site, fair bounded queues,
malformed packets counted and dropped."""
from __future__ import annotations

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime import PayloadTooLarge, Script, VMConfig
from runtime.packet import PACKET_VERSION, MalformedPacket, Outbox, decode, encode, pack

from rt_helpers import lone_vm, tick


def test_packet_has_version_and_sender():
    vm = lone_vm(4)
    vm.robot.neighbors.broadcast("t", 1)
    msg = decode(tick(vm, 0).packet)
    assert msg["v"] == PACKET_VERSION == 1 and msg["s"] == 4 and msg["b"] == [["t", 1]]


def test_oversize_payload_raises_at_the_call_site():
    vm = lone_vm(config=VMConfig(packet_budget=1024))
    big = "x" * 2000
    with pytest.raises(PayloadTooLarge, match="broadcast 'blob'.*packet_budget=1024"):
        vm.robot.neighbors.broadcast("blob", big)
    with pytest.raises(PayloadTooLarge, match="stigmergy 1 key 'blob'"):
        vm.robot.stigmergy(1).put("blob", big)
    assert vm.robot.stigmergy(1).get("blob") is None       # nothing stored
    vm.robot.neighbors.broadcast("small", "x" * 900)        # fits
    assert len(tick(vm, 0).packet) <= 1024


def test_oversize_in_step_is_reported_as_that_robots_error():
    class Big(Script):
        def step(self, robot):
            robot.neighbors.broadcast("blob", b"\0" * 10000)
    vm = lone_vm(script=Big())
    out = tick(vm, 0)
    assert "PayloadTooLarge" in out.error and "robot 0" in out.error


@pytest.mark.parametrize("pkt", [
    b"\xff\xfe garbage",
    pack([1, 2, 3]),
    pack({"v": 2, "s": 1}),
    pack({"v": True, "s": 1}),
    pack({"s": 1}),
    pack({"v": 1, "s": "one"}),
    pack({"v": 1, "s": 1, "zz": []}),
    pack({"v": 1, "s": 1, "b": [["t"]]}),
    pack({"v": 1, "s": 1, "g": [[1, None, "k", 0, 1, 0, None, b"\x01"]]}),   # stamp 0
    pack({"v": 1, "s": 1, "g": [[1, None, "k", 1, 1, 0, None, 5]]}),         # raw not bytes
    pack({"v": 1, "s": 1, "d": [[1, None, "x", 0]]}),
    pack({"v": 1, "s": 1, "d": [[1, None, 2, 0, 3, 7]]}),                      # 6 fields
    pack({"v": 1, "s": 1, "d": [[1, None, 2, 0, 3, 7, b"\x00" * 12]]}),   # filter: 12 bytes
    pack({"v": 1, "s": 1, "d": [[1, None, 2, 0, 3, 7, b"\x00" * 4]]}),    # 4 bytes
    pack({"v": 1, "s": 1, "d": [[1, None, 2, 0, 3, 7, b"\x00" * 16384]]}),  # 16 KiB
    pack({"v": 1, "s": 1, "d": [[1, None, 2, 0, 3, -1, b"\x00" * 8]]}),   # salt < 0
    pack({"v": 1, "s": 1, "d": [[1, None, 2, 0, 3, 2**32, b"\x00" * 8]]}),  # salt > uint32
    pack({"v": 1, "s": 1, "d": [[1, None, 2, 0, 3, 7, [1, 2]]]}),          # not bytes
    pack({"v": 1, "s": 1, "w": ["a"]}),
    b"",
])
def test_malformed_packets_are_counted_and_dropped(pkt):
    got = []
    class L(Script):
        def init(self, robot):
            robot.neighbors.listen("t", lambda t, v, s: got.append(v))
    vm = lone_vm(script=L())
    good = encode(1, b=[["t", 1]])
    out = tick(vm, 0, [pkt, good])
    assert out.error is None
    assert vm.stats["malformed"] == 1 and got == [1]
    with pytest.raises(MalformedPacket):
        decode(pkt)


def test_a_bad_packet_has_no_partial_effect():
    vm = lone_vm()
    bad = pack({"v": 1, "s": 1, "g": [[1, None, "k", 1, 1, 0, None, pack(1)],
                                      [1, None, "k2", -1, 1, 0, None, pack(1)]]})
    tick(vm, 0, [bad])
    assert vm.hub.stigs == {} and vm.stats["malformed"] == 1


def test_classes_share_the_packet_fairly():
    """A robot broadcasting many topics every step does not starve the stigmergy."""
    cfg = VMConfig(packet_budget=512, echo_delay=0)
    vm = lone_vm(config=cfg)
    s = vm.robot.stigmergy(1)
    for k in range(40):
        s.put(f"k{k}", "v" * 20)
    sent_g = 0
    for step in range(10):
        for topic in range(40):
            vm.robot.neighbors.broadcast(topic, "b" * 20)
        pkt = tick(vm, step).packet
        assert len(pkt) <= 512
        msg = decode(pkt)
        if sent_g < 40:
            assert msg.get("b") and msg.get("g"), "both classes get room in every packet"
        sent_g += len(msg.get("g", []))
    assert sent_g == 40


def test_broadcast_queue_is_bounded_and_coalesces_topics():
    vm = lone_vm(config=VMConfig(broadcast_queue=4))
    nb = vm.robot.neighbors
    nb.broadcast("state", 1)
    nb.broadcast("state", 2)                    # replaces the pending value
    for t in range(10):
        nb.broadcast(t, t)
    q = vm.outbox.queues["broadcast"]
    assert len(q.items) == 4 and q.dropped == 7
    assert decode(tick(vm, 0).packet)["b"] == [[6, 6], [7, 7], [8, 8], [9, 9]]


@settings(max_examples=40, deadline=None)
@given(sizes=st.lists(st.integers(1, 900), max_size=60), budget=st.integers(256, 2048))
def test_built_packets_respect_the_budget_and_lose_nothing(sizes, budget):
    ob = Outbox(1, budget, {"broadcast": 1000, "stigmergy": 1000, "barrier": 10, "swarm": 4})
    queued = 0
    for i, n in enumerate(sizes):
        try:
            ob.push("broadcast" if i % 2 else "stigmergy", i, "b", pack([i, "x" * n]), "item")
            queued += 1
        except PayloadTooLarge:
            assert len(pack([i, "x" * n])) > ob.max_item
    got = 0
    while (pkt := ob.build()) is not None:
        assert len(pkt) <= budget
        got += len(msgpack.unpackb(pkt)["b"])
    assert got == queued


def test_relaying_an_entry_larger_than_our_budget_drops_it_quietly():
    big = lone_vm(1, config=VMConfig(packet_budget=8192))
    small = lone_vm(2, config=VMConfig(packet_budget=1024))
    big.robot.stigmergy(1).put("k", "x" * 3000)
    out = tick(small, 0, [tick(big, 0).packet])
    assert out.error is None and small.robot.stigmergy(1).get("k") == "x" * 3000
    assert small.snapshot()["stats"]["relay_oversize_dropped"] == 1


def test_the_packet_cache_holds_two_steps_and_no_more():
    # A one-robot host hears every packet once: a cache kept until it filled grew to 16,384
    # entries and was then cleared at once, in the same period in every host of a swarm.
    from runtime import packet

    def beacon(sender, step):
        return encode(sender, b=[["hi", step]])

    vm = lone_vm(0)
    base = 10**6  # steps no other test used: the cache is the process's
    for step in range(base, base + 600):
        tick(vm, step, inbox=[beacon(s, step) for s in range(1, 61)], nbrs=range(1, 61))
        if step > base:  # from the second step on, only this test's packets are held
            assert len(packet._CACHE) + len(getattr(packet, "_LAST", {})) <= 120
    assert vm.stats["packets_in"] == 600 * 60 and vm.stats["malformed"] == 0
    # the same bytes within a step and in the next step: one decode, shared
    same = beacon(7, -1)
    first = packet.decode_shared(same, 10**7)
    assert packet.decode_shared(same, 10**7) is first
    assert packet.decode_shared(same, 10**7 + 1) is first
    assert packet.decode_shared(same, 10**7 + 2) is first   # carried forward each step it is heard
    packet.decode_shared(beacon(8, -1), 10**7 + 3)
    packet.decode_shared(beacon(8, -1), 10**7 + 4)
    again = packet.decode_shared(same, 10**7 + 4)            # unheard for two steps: decoded anew
    assert again is not first and again == first
