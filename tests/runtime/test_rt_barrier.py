"""Barriers: pass when all are ready, never early, forget the dead, time out naming them."""
from __future__ import annotations

from rt_helpers import FnScript, line, make_swarm

GUIDES = [0, 1, 2, 3]


def _swarm(ready_at: dict[int, int], timeout=None, forget_dead=False):
    passed_at: dict[int, int] = {}

    def step(r):
        b = r.barrier("reached", members=GUIDES, timeout=timeout)
        if r.step_count >= ready_at.get(r.id, 10**9):
            b.ready()
        if b.passed() and r.id not in passed_at:
            passed_at[r.id] = r.step_count
    sw = make_swarm(line(4), lambda: FnScript(step=step), range_m=1.5)
    return sw, passed_at


def test_passes_when_all_ready_and_never_early():
    sw, passed = _swarm({0: 0, 1: 5, 2: 0, 3: 10})
    sw.run(30)
    assert sorted(passed) == GUIDES
    # robot 3 is ready at step 10; robot 0 is 3 hops away, so it learns at step 13
    assert min(passed.values()) >= 10
    assert passed[3] == 10 and passed[0] == 13


def test_dead_member_blocks_until_forgotten():
    sw, passed = _swarm({0: 0, 1: 0, 2: 0})   # robot 3 never ready
    sw.run(10)
    assert passed == {}
    sw.kill(3)
    sw.run(5)
    assert sorted(passed) == [0, 1, 2]


def test_timeout_names_missing_member():
    sw, passed = _swarm({0: 0, 1: 0, 2: 0}, timeout=1.0)
    sw.run(20)
    assert passed == {}
    outs = [(rid, f) for _, rid, kind, f in sw.events if kind == "barrier_timeout"]
    assert sorted(r for r, _ in outs) == [0, 1, 2]
    assert all(f["missing"] == [3] and f["barrier"] == "reached" for _, f in outs)
