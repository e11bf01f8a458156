"""``VMConfig.relay_fanout``: a stigmergy a robot only relays is relayed at once by a few
robots per neighbourhood; it still reaches every robot, with far fewer receptions."""
from __future__ import annotations

from runtime import VMConfig

from rt_helpers import FnScript, make_swarm


def _flood(fanout: int) -> tuple[list, int, int]:
    xy = [((i % 12) * 0.5, (i // 12) * 0.5) for i in range(144)]   # about 40 neighbours each
    sw = make_swarm(xy, FnScript, range_m=2.0, config=VMConfig(relay_fanout=fanout))
    sw.run(3)
    for k in range(6):
        sw.vms[0].robot.stigmergy(1).put(f"k{k}", k)   # only robot 0 opens it
    sw.run(40)
    got = [[v.hub.stigs[1].entries[f"k{k}"].value if 1 in v.hub.stigs
            and f"k{k}" in v.hub.stigs[1].entries else None for k in range(6)] for v in sw.vms]
    dups = sum(v.hub.stats["duplicates"] for v in sw.vms)
    sent = sum(v.outbox.sent_bytes for v in sw.vms)
    return got, dups, sent


def test_a_relayed_flood_reaches_everyone_with_fewer_receptions():
    got, dups, sent = _flood(4)
    assert all(g == list(range(6)) for g in got)
    got0, dups0, sent0 = _flood(0)
    assert all(g == list(range(6)) for g in got0)
    assert dups < 0.75 * dups0 and sent < sent0


def _rejoin(fanout: int) -> tuple[int, int, int]:
    """A robot whose replica is ahead of the swarm's clock but lacks the swarm's keys joins a
    dense swarm that only relays that stigmergy: the neighbours' whole-replica repair."""
    xy = [((i % 12) * 0.5, (i // 12) * 0.5) for i in range(144)] + [(100.0, 0.0)]
    sw = make_swarm(xy, FnScript, range_m=2.0,
                    config=VMConfig(relay_fanout=fanout, digest_period=10))
    sw.run(3)
    for k in range(30):
        sw.vms[0].robot.stigmergy(1).put(f"k{k}", k)       # stamps 1..30
    late = sw.vms[144].robot.stigmergy(1)
    for k in range(40):
        late.put("mine", k)                                # stamps 1..40: a clock ahead
    sw.run(60)
    assert all(v.hub.stigs[1].size() == 30 for v in sw.vms[:144])
    before = sum(v.outbox.sent_bytes for v in sw.vms[:144])
    sw.xy[144] = (2.75, 2.75)                              # into the middle of the swarm
    taken = sw.run(100, until=lambda s: s.vms[144].hub.stigs[1].size() == 31)
    return taken, sw.vms[144].hub.stigs[1].size(), \
        sum(v.outbox.sent_bytes for v in sw.vms[:144]) - before


def test_a_dense_neighbourhood_repairs_a_relayed_replica_through_a_few_robots():
    # the late robot's clock is ahead, so no entry of the swarm's is "newer": its neighbours
    # re-send whole replicas, each only the entries it is chosen for
    taken, size, sent = _rejoin(4)
    taken0, size0, sent0 = _rejoin(0)
    assert size == size0 == 31           # the 30 keys and its own
    assert taken <= taken0 + 20
    assert sent < 0.5 * sent0
