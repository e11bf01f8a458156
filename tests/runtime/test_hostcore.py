"""Script loading and the host core (its robots routed from the world's state, VMs stepped
by tick batches)."""
import numpy as np
import pytest

from runtime.platform import wire
from runtime.platform.hostcore import HostCore, ScriptError, load_script

SCRIPT = '''
from runtime import Script

class Walker(Script):
    def step(self, robot):
        robot.goto(0.05, 0.0)
'''


def test_load_script_forms(tmp_path):
    f = tmp_path / "walker.py"
    f.write_text(SCRIPT)
    assert load_script(str(f)).__name__ == "Walker"
    assert load_script(f"{f}:Walker").__name__ == "Walker"
    assert load_script("agents.examples.aggregate:Aggregate").__name__ == "Aggregate"


@pytest.mark.parametrize("spec,match", [
    ("", "script"), ("nomodule", "module:Class"), ("no.such.mod:X", "cannot import"),
    ("agents.examples.aggregate:Missing", "Script subclass"), ("/nope/x.py", "not found"),
])
def test_bad_script_specs(spec, match):
    with pytest.raises(ScriptError, match=match):
        load_script(spec)


def test_host_core_steps_vms_in_id_order(tmp_path):
    f = tmp_path / "walker.py"
    f.write_text(SCRIPT)
    robots = [{"id": i, "script": str(f), "role": "worker"} for i in (7, 3)]
    core = HostCore("h0", robots, seed=1)
    core.start()
    empty = (np.zeros(0, np.int32), np.zeros(0, np.float32), np.zeros(0, np.float32))
    tick = wire.TickBatch(t=1, time=0.1, ids=np.array([3, 7], np.int32),
                          pose=np.full((2, 3), np.nan, np.float32), nbr=[empty, empty],
                          inbox=[[], []])
    act = core.step(tick)
    assert act.ids.tolist() == [3, 7] and np.allclose(act.cmd, [[0.05, 0], [0.05, 0]])
    with pytest.raises(ValueError, match="tick.ids"):
        core.step(wire.TickBatch(**{**tick.__dict__, "ids": np.array([3, 8], np.int32)}))
    assert core.snapshot(3)["id"] == 3 and core.snapshot(99) is None
    core.stop()



def test_a_lone_robot_decodes_its_packets_without_the_shared_cache(tmp_path):
    """The process's packet cache pays only where several VMs hear the same packet."""
    from runtime import packet

    f = tmp_path / "walker.py"
    f.write_text(SCRIPT)
    many = HostCore("h0", [{"id": i, "script": str(f)} for i in (1, 2)], seed=1)
    alone = HostCore("h1", [{"id": 3, "script": str(f)}], seed=1)
    assert [vm.shared_decode for vm in many.vms] == [True, True]
    assert alone.vms[0].shared_decode is False
    alone.start()
    heard = [packet.encode(s, b=[["hi", s]]) for s in (5, 6)] + [b"\x01junk"]
    nbr = (np.array([5, 6], np.int32), np.ones(2, np.float32), np.zeros(2, np.float32))
    act = alone.step(wire.TickBatch(t=2 * 10**6, time=0.1, ids=np.array([3], np.int32),
                                    pose=np.full((1, 3), np.nan, np.float32), nbr=[nbr],
                                    inbox=[heard]))
    assert act.errors == [] and not any(p in packet._CACHE for p in heard)
    stats = alone.vms[0].stats
    assert stats["packets_in"] == 3 and stats["malformed"] == 1
    alone.stop()

def test_view_routes_this_hosts_robots_from_the_state(tmp_path):
    """A host's view of the world's state: the medium's tables for its robots only, each
    packet its robots hear once, NaN poses for robots without localization."""
    from runtime.medium import Medium

    f = tmp_path / "walker.py"
    f.write_text(SCRIPT)
    ids = np.array([1, 3, 5, 7, 9], np.int32)
    xy = np.array([[0, 0], [1, 0], [2, 0], [9, 0], [1, 1]], float)
    theta = np.array([0.0, 0.5, 0.0, 0.0, -1.0])
    medium = Medium(range_m=1.5, seed=4)
    core = HostCore("h0", [{"id": 3, "script": str(f), "localization": True},
                           {"id": 9, "script": str(f)}], seed=1, medium=medium)
    state = wire.StateBatch(2, 0.2, ids, xy, theta, np.array([0, 2, 3], np.int32),
                            [b"p1", b"p5", b"p7"])
    tick = core.view(state)
    full = medium.routes(ids, xy, theta, np.isin(np.arange(5), [0, 2, 3]), step=2)
    assert tick.ids.tolist() == [3, 9]
    assert [n[0].tolist() for n in tick.nbr] == [[1, 5, 9], [1, 3, 5]]
    for k, i in enumerate((1, 4)):  # rows of robots 3 and 9 in the full routing
        a, b = full.off[i], full.off[i + 1]
        assert tick.nbr[k][1].tobytes() == full.nbr_dist[a:b].tobytes()
        assert tick.nbr[k][2].tobytes() == full.nbr_azi[a:b].tobytes()
    assert tick.inbox == [[b"p1", b"p5"], [b"p1", b"p5"]] and tick.packets == [b"p1", b"p5"]
    assert tick.pose[0].tolist() == [1.0, 0.0, np.float32(0.5)] and np.isnan(tick.pose[1]).all()
    dead = core.view(wire.StateBatch(2, 0.2, ids, xy, theta, np.array([0], np.int32), [b"p1"],
                                     dead=[1, 9]))
    assert [n[0].tolist() for n in dead.nbr] == [[5], []] and dead.inbox == [[], []]
    assert not core.lost(state) and core.lost(wire.StateBatch(2, 0.2, ids, xy, theta,
                                                              np.zeros(0, np.int32), [], dead=[3, 9]))
    with pytest.raises(ValueError, match="tick.ids"):
        core.view(wire.StateBatch(2, 0.2, ids[:2], xy[:2], theta[:2], np.zeros(0, np.int32), []))


LAW_SCRIPT = '''
import numpy as np
from runtime import Script

CALLS = []

def halve(items):
    """Half of each robot's item; an item of None is a bad input, inf a bad result."""
    CALLS.append(len(items))
    if any(i is None for i in items):
        raise ValueError("no input")
    return np.array([[0.5 * i, -i] for i in items])

class ByLaw(Script):
    def step(self, robot):
        robot.goto_by(halve, robot.params.get("item"))
'''


def _law_host(tmp_path, items):
    f = tmp_path / "bylaw.py"
    f.write_text(LAW_SCRIPT)
    robots = [{"id": i, "script": str(f), "role": "worker", "params": {"item": it}}
              for i, it in enumerate(items)]
    core = HostCore("h0", robots, seed=1)
    core.start()
    n = len(items)
    empty = (np.zeros(0, np.int32), np.zeros(0, np.float32), np.zeros(0, np.float32))
    tick = wire.TickBatch(t=1, time=0.1, ids=np.arange(n, dtype=np.int32),
                          pose=np.full((n, 3), np.nan, np.float32), nbr=[empty] * n,
                          inbox=[[]] * n)
    act = core.step(tick)
    calls = type(core.vms[0].script).step.__globals__["CALLS"]
    core.stop()
    return act, calls


def test_a_hosts_goto_by_commands_are_computed_in_one_call_per_law(tmp_path):
    act, calls = _law_host(tmp_path, [0.02, 0.04, 0.06])
    np.testing.assert_allclose(act.cmd, [[0.01, -0.02], [0.02, -0.04], [0.03, -0.06]], rtol=1e-6)
    assert act.errors == [] and calls == [3]


def test_a_bad_goto_by_input_or_result_fails_that_robot_only(tmp_path):
    """The law raises for the batch (robot 1's input is bad): asked again item by item, robots
    0 and 3 get their commands, robot 1 stands still with its error; robot 2's result is not
    finite: it stands still with its error too."""
    act, calls = _law_host(tmp_path, [0.02, None, float("inf"), 0.06])
    np.testing.assert_allclose(act.cmd, [[0.01, -0.02], [0, 0], [0, 0], [0.03, -0.06]], rtol=1e-6)
    errors = dict((rid, msg) for rid, msg in act.errors)
    assert sorted(errors) == [1, 2]
    assert "ValueError: no input" in errors[1] and "must be finite" in errors[2], errors
    assert calls == [4, 1, 1, 1, 1]  # the batch, then each robot alone


def test_a_vm_alone_computes_its_goto_by_command_itself():
    """Outside a host (a LocalSwarm, a test) the VM computes the law for its robot alone."""
    from runtime import VM
    from runtime.vm import TickIn

    ns = {}
    exec(LAW_SCRIPT, ns)
    vm = VM(5, ns["ByLaw"](), role="worker", seed=1, params={"item": 0.08}, localization=False)
    vm.start()
    e = np.zeros(0)
    out = vm.tick(TickIn(0, 0.0, None, e.astype(np.int32), e, e, [], []))
    assert out.cmd == pytest.approx((0.04, -0.08)) and out.error is None and ns["CALLS"] == [1]
    bad = VM(6, ns["ByLaw"](), role="worker", seed=1, params={"item": None}, localization=False)
    bad.start()
    out = bad.tick(TickIn(0, 0.0, None, e.astype(np.int32), e, e, [], []))
    assert out.cmd == (0.0, 0.0) and "ValueError: no input" in out.error
