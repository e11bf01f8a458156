"""Script loading and the host core (VMs stepped by tick batches)."""
import numpy as np
import pytest

from runtime import wire
from runtime.hostcore import HostCore, ScriptError, load_script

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
