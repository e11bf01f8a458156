"""Swarms: membership, set operations, gossip and ageing."""
from __future__ import annotations

import numpy as np

from runtime import VM, Script

from rt_helpers import FnScript, line, make_swarm


def _robot(rid=0):
    vm = VM(rid, Script(), role="worker", seed=0, params={}, localization=False)
    vm.start()
    return vm.robot


def test_join_leave_select_in_exec():
    r = _robot()
    s = r.swarm(1)
    assert not s.in_() and s.exec(lambda: 1) is None
    s.join()
    assert s.in_() and s.exec(lambda: 42) == 42
    s.select(False)
    assert not s.in_()
    s.select(True)
    s.leave()
    assert not s.in_()


def test_set_operations():
    r = _robot()
    a, b = r.swarm(1), r.swarm(2)
    a.join()
    assert not a.others(3).in_()
    assert a.union(4, b).in_()
    assert not a.intersection(5, b).in_()
    assert a.difference(6, b).in_()
    b.join()
    assert a.intersection(7, b).in_() and not a.difference(8, b).in_()
    assert b.others(9).in_() is False
    a.leave()
    assert a.others(10).in_() and b.difference(11, a).in_()


def test_members_are_gossiped_and_age_out():
    def init(r):
        r.swarm(2).select(r.id in (0, 2))
    sw = make_swarm(line(3), lambda: FnScript(init=init), range_m=1.5)
    sw.run(3)
    assert sw.vms[1].robot.swarm(2).members() == {0, 2}
    assert sw.vms[0].robot.swarm(2).members() == {0}          # robot 2 is two hops away
    sw.xy[2] = (100.0, 0.0)                                   # robot 2 leaves the range
    age = sw.vms[1].config.swarm_max_age
    sw.run(age + sw.vms[1].config.swarm_period + 1)
    assert sw.vms[1].robot.swarm(2).members() == {0}


def test_leaving_is_gossiped_at_once():
    def step(r):
        if r.id == 0 and r.step_count == 5:
            r.swarm(2).leave()

    def init(r):
        r.swarm(2).join()
    sw = make_swarm(line(2), lambda: FnScript(init=init, step=step), range_m=1.5)
    sw.run(5)
    assert sw.vms[1].robot.swarm(2).members() == {0, 1}
    sw.run(2)
    assert sw.vms[1].robot.swarm(2).members() == {1}
