"""A stigmergy put floods a line of robots one hop per step."""
from __future__ import annotations

from runtime import LocalSwarm

from rt_helpers import FnScript, line, make_swarm


def _line_swarm(n: int, loss: float, seed: int = 0) -> LocalSwarm:
    def step(robot):
        s = robot.stigmergy(1)
        if robot.id == 0 and robot.step_count == 0:
            s.put("density", 0.7)
    return make_swarm(line(n, 1.0), lambda: FnScript(step=step), range_m=1.5, loss=loss,
                      seed=seed)


def _holders(sw: LocalSwarm) -> int:
    return sum(v.robot.stigmergy(1).get("density") == 0.7 for v in sw.vms)


def test_line_of_50_exactly_49_steps_without_loss():
    sw = _line_swarm(50, 0.0)
    sw.step()  # step 0: robot 0 puts
    hops = 0
    while _holders(sw) < 50:
        sw.step()
        hops += 1
        assert hops <= 49, f"only {_holders(sw)} of 50 after {hops} steps"
        # one hop per step: after h more steps exactly robots 0..h hold it
        assert _holders(sw) == hops + 1
    assert hops == 49


def test_line_of_50_reaches_all_with_30_percent_loss():
    sw = _line_swarm(50, 0.3, seed=3)
    taken = sw.run(2000, until=lambda s: _holders(s) == 50)
    assert _holders(sw) == 50, f"{_holders(sw)} of 50 after {taken} steps"
    assert taken < 500          # flooding, resends and digests, not luck (about 100-150)
    assert not sw.errors
