"""VM basics: hooks, commands, status, events, errors, broadcasts."""
from __future__ import annotations

import numpy as np
import pytest

from runtime import VM, Script, TickIn, VMConfig

from rt_helpers import FnScript, line, make_swarm


def _tick(vm: VM, step: int, inbox=(), ids=(), dist=(), azi=(), dead=()):
    return vm.tick(TickIn(step, step * 0.1, (1.0, 2.0, 0.5), np.array(ids, np.int32),
                          np.array(dist, np.float32), np.array(azi, np.float32),
                          list(inbox), list(dead)))


def test_goto_status_events_done():
    def step(r):
        r.goto(0.05, -0.01)
        r.status["state"] = "shaping" if r.step_count >= 1 else "task_allocation"
        r.log("hello", n=r.step_count)
        if r.step_count == 2:
            r.finish("ok")
    vm = VM(3, FnScript(step=step), role="guide", seed=1, params={"a": 1}, localization=True)
    vm.start()
    o0 = _tick(vm, 0)
    assert o0.cmd == (0.05, -0.01)
    assert o0.status == {"state": "task_allocation"}
    assert o0.events == [("hello", {"n": 0})]
    assert vm.robot.pose == (1.0, 2.0, 0.5)
    o1 = _tick(vm, 1)
    assert o1.status == {"state": "shaping"}
    o2 = _tick(vm, 2)
    assert o2.status is None and o2.done == "ok"
    assert _tick(vm, 3).done is None


def test_no_localization_hides_pose():
    seen = []
    vm = VM(0, FnScript(step=lambda r: seen.append(r.pose)), role="worker", seed=1,
            params={}, localization=False)
    vm.start()
    _tick(vm, 0)
    assert seen == [None]


def test_rng_is_per_robot_and_seeded():
    a = VM(1, Script(), role="w", seed=5, params={}, localization=False).robot.rng.random()
    b = VM(1, Script(), role="w", seed=5, params={}, localization=False).robot.rng.random()
    c = VM(2, Script(), role="w", seed=5, params={}, localization=False).robot.rng.random()
    assert a == b != c


def test_exception_in_one_robot_does_not_stop_others():
    def step(r):
        r.goto(0.1, 0.0)
        if r.id == 1:
            raise RuntimeError("boom")
        r.neighbors.broadcast("alive", r.step_count)
    heard = {}
    def init(r):
        r.neighbors.listen("alive", lambda t, v, s: heard.setdefault(r.id, []).append(s))
    sw = make_swarm(line(3), lambda: FnScript(init=init, step=step), range_m=1.5)
    sw.run(3)
    assert [e[1] for e in sw.errors] == [1]        # reported once, by robot 1
    assert "boom" in sw.errors[0][2] and "robot 1" in sw.errors[0][2]
    assert sw.cmd[1].tolist() == [0.0, 0.0]         # the failing robot stands still
    assert sw.cmd[0].tolist() == [0.1, 0.0]
    assert 2 in heard[1] and 0 in heard[1]          # robot 1's listeners still ran
    assert sw.vms[1].stats["errors"] == 3


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="VMConfig.packet_budget"):
        VMConfig(packet_budget=10)
    with pytest.raises(ValueError, match="VMConfig.digest_period"):
        VMConfig(digest_period=0)
    with pytest.raises(ValueError, match="VMConfig.digest_period_max"):
        VMConfig(digest_period=20, digest_period_max=10)
    with pytest.raises(ValueError, match="VMConfig.tombstone_ttl"):
        VMConfig(tombstone_ttl="long")


def test_overrun_is_counted_and_logged_once_per_100_steps():
    import time

    def step(r):
        time.sleep(0.003)  # a step longer than its 1 ms budget (the budget is wall-clock)
    vm = VM(0, FnScript(step=step), role="w", seed=0, params={}, localization=False,
            config=VMConfig(step_budget=0.001))
    vm.start()
    events = [e for k in range(5) for e in _tick(vm, k).events]
    assert vm.stats["overruns"] == 5
    assert [k for k, _ in events] == ["overrun"] and events[0][1]["seconds"] >= 0.003


def test_snapshot_is_msgpack_able_and_shows_state():
    import msgpack

    def init(r):
        r.stigmergy(1).put("density", 0.7)
        r.swarm(2).join()
        r.barrier("b", members=[0, 1]).ready()
        r.status["state"] = "shaping"
    vm = VM(0, FnScript(init=init), role="guide", seed=0, params={}, localization=True)
    vm.start()
    _tick(vm, 0, inbox=[b"junk"])
    snap = msgpack.unpackb(msgpack.packb(vm.snapshot()), strict_map_key=False)
    assert snap["stigmergy"]["1"]["entries"]["density"]["value"] == 0.7
    assert snap["swarms"]["mine"] == [2] and snap["status"] == {"state": "shaping"}
    assert snap["barriers"]["b"]["missing"] == [1] and snap["stats"]["malformed"] == 1


def test_dead_robots_are_forgotten():
    def step(r):
        b = r.barrier("b", members=[0, 5])
        b.ready()
        r.status["p"] = b.passed()
    vm = VM(0, FnScript(step=step), role="w", seed=0, params={}, localization=False)
    vm.start()
    assert _tick(vm, 0).status == {"p": False}
    assert _tick(vm, 1, dead=[5]).status == {"p": True}
    later = vm.robot.barrier("created-after", members=[0, 5])   # 5 is known dead already
    later.ready()
    assert later.passed()


def test_bad_status_and_log_fields_are_reported():
    def step(r):
        r.status["ok"] = 1
        r.status["np"] = np.int64(3)
        r.status["bad"] = [1, 2]
    vm = VM(0, FnScript(step=step), role="w", seed=0, params={}, localization=False)
    vm.start()
    out = _tick(vm, 0)
    assert out.status == {"ok": 1, "np": 3} and type(out.status["np"]) is int
    assert "status['bad']" in out.error
    with pytest.raises(TypeError, match="msgpack"):
        vm.robot.log("x", thing=object())


def test_a_raising_listener_does_not_lose_the_rest_of_the_packet():
    from runtime.packet import encode, pack
    got = []

    def init(r):
        r.neighbors.listen("bad", lambda t, v, s: 1 / 0)
        r.neighbors.listen("good", lambda t, v, s: got.append(v))
        r.stigmergy(1).onconflictlost(lambda k, e: 1 / 0)
        r.stigmergy(1).put("k", "mine")
    vm = VM(0, FnScript(init=init), role="w", seed=0, params={}, localization=False)
    vm.start()
    pkt = encode(5, b=[["bad", 1], ["good", 2]],
                 g=[[1, None, "k", 9, 5, 0, None, pack("theirs")],
                    [1, None, "k2", 9, 5, 0, None, pack("more")]])
    out = _tick(vm, 0, inbox=[pkt])
    assert got == [2]
    assert vm.robot.stigmergy(1).get("k") == "theirs" and vm.robot.stigmergy(1).get("k2") == "more"
    assert "ZeroDivisionError" in out.error and vm.stats["errors"] == 2



def _foreign_private(tree) -> list[str]:
    """Every ``x._name`` (not dunder) whose ``x`` is not ``self``."""
    import ast
    return [n.attr for n in ast.walk(tree)
            if isinstance(n, ast.Attribute) and n.attr.startswith("_")
            and not n.attr.startswith("__")
            and not (isinstance(n.value, ast.Name) and n.value.id == "self")]


def test_vm_uses_only_the_public_side_of_robot_and_neighbors():
    """runtime/vm.py drives Robot and Neighbors through their methods (the ``vm_*`` side), never
    through another object's private fields."""
    import ast
    from pathlib import Path

    import runtime.vm

    assert _foreign_private(ast.parse(Path(runtime.vm.__file__).read_text())) == []
    # the check can fail: the old form is caught
    assert _foreign_private(ast.parse("def f(self):\n    r = self.robot\n    return r._cmd\n")) \
        == ["_cmd"]
