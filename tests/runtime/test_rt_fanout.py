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
