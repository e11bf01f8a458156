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


def test_epochs_let_the_same_name_be_reused():
    log: dict[int, list[int]] = {}

    def step(r):
        b = r.barrier("phase", members=GUIDES)
        # robot r is ready for epoch e at step 3*e + r.id; records the step it saw each pass
        e = len(log.setdefault(r.id, []))
        assert b.epoch == e
        if r.step_count >= 3 * e + r.id:
            b.ready()
        if b.passed():
            log[r.id].append(r.step_count)
            b.next()
    sw = make_swarm(line(4), lambda: FnScript(step=step), range_m=1.5)
    sw.run(40)
    for rid in GUIDES:
        assert len(log[rid]) >= 3
        for e, t in enumerate(log[rid][:3]):
            assert t >= 3 * e + 3                 # the last member (id 3) is ready then
    assert sw.vms[0].robot.barrier("phase").epoch >= 2


def test_swarm_membership_with_expected_count():
    passed = {}

    def init(r):
        r.swarm(2).select(r.id != 1)             # robots 0, 2, 3 are the guides

    def step(r):
        b = r.barrier("b", members=2, count=3)
        if r.swarm(2).in_() and r.step_count >= (20 if r.id == 3 else 0):
            b.ready()
        if b.passed() and r.id not in passed:
            passed[r.id] = r.step_count
    sw = make_swarm(line(4), lambda: FnScript(init=init, step=step), range_m=1.5)
    sw.run(40)
    assert sorted(passed) == [0, 1, 2, 3]         # robot 1 observes, it is not a member
    assert min(passed.values()) >= 20
    assert sw.vms[0].robot.barrier("b").members() == {0, 2, 3}


def test_script_forget_unblocks():
    def step(r):
        b = r.barrier("x", members=[0, 1, 99])
        b.ready()
        if r.step_count == 5:
            b.forget(99)
        r.status["passed"] = b.passed()
    sw = make_swarm(line(2), lambda: FnScript(step=step), range_m=1.5)
    sw.run(5)
    assert not any(v.robot.status["passed"] for v in sw.vms)
    sw.run(2)
    assert all(v.robot.status["passed"] for v in sw.vms)


def test_barrier_arguments_are_validated():
    import pytest
    sw = make_swarm(line(1), lambda: FnScript())
    r = sw.vms[0].robot
    with pytest.raises(ValueError, match="members are required"):
        r.barrier("a")
    with pytest.raises(ValueError, match="timeout"):
        r.barrier("b", members=[0], timeout=-1)
    with pytest.raises(TypeError, match="robot ids must be ints"):
        r.barrier("c", members=["x"])


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=15, deadline=None)
@given(ready=st.lists(st.integers(0, 30), min_size=2, max_size=8), loss=st.sampled_from(
    [0.0, 0.3]), seed=st.integers(0, 1000))
def test_never_passes_early(ready, loss, seed):
    n = len(ready)
    members = list(range(n))
    passed = {}

    def step(r):
        b = r.barrier("p", members=members)
        if r.step_count >= ready[r.id]:
            b.ready()
        if b.passed() and r.id not in passed:
            passed[r.id] = r.step_count
    sw = make_swarm(line(n), lambda: FnScript(step=step), range_m=1.5, loss=loss, seed=seed)
    sw.run(400, until=lambda s: len(passed) == n)
    assert len(passed) == n
    assert min(passed.values()) >= max(ready)


def test_wait_calls_back_once_before_the_step_after_passing():
    calls = []

    def init(r):
        r.barrier("w", members=[0, 1]).wait(lambda: calls.append((r.id, r.step_count)))

    def step(r):
        if r.step_count >= 3:
            r.barrier("w").ready()
    sw = make_swarm(line(2), lambda: FnScript(init=init, step=step), range_m=1.5)
    sw.run(10)
    # both ready at step 3; each hears the other at step 4, polled before step 4's step()
    assert sorted(calls) == [(0, 4), (1, 4)]
