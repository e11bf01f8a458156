"""Physical-robot deployment end to end: `smartswarm robot` x 6 + fake robots + bridge world.

Real processes on a real router on loopback, in real time. The mission is the short variant of
the lab square (tests/robots/square6-quick.toml, about two minutes of wall time); the full
square-6 runs behind `python tests/robots/run_square6.py` (the figures in docs/robots.md).
"""
import pytest

from robot_procs import SQUARE6_QUICK, Procs, free_port, start_swarm, summary

pytestmark = pytest.mark.integration

GUIDE_STATES = ("task_allocation", "shaping_setup", "shaping", "movement")


@pytest.fixture
def procs(tmp_path):
    p = Procs(str(tmp_path / "logs"))
    yield p
    p.close()


def test_six_robot_processes_complete_the_square_with_fake_robots_and_the_bridge(procs, tmp_path):
    router = f"tcp/127.0.0.1:{free_port()}"
    out = str(tmp_path / "run")
    procs.smartswarm("router", "router", "--listen", router)
    procs.wait_log("router", "listening", 60)
    start_swarm(procs, SQUARE6_QUICK, router, out, fake_args=["--noise", "0.002", "--drift", "0.01"])
    code = procs.wait_exit("world", 600)
    s = summary(out)
    assert code == 0 and s["completed"] and s["reason"] == "done", procs.tails()
    assert s["bridge"] and s["clock"] == "realtime"
    # Per-state times and distortion, as a simulated run reports them.
    assert all(s["states"][k] and s["states"][k] > 0 for k in GUIDE_STATES), s["states"]
    assert s["distortion"]["raw"] > 0 and s["distortion"]["t_f"] == pytest.approx(s["sim_seconds"], abs=1.0)
    assert set(s["pose_source"].values()) == {"truth"}  # the fake robots' true poses
    assert s["lost"] == [] and s["errors"] == 0
    assert s["robot_periods"] > 6 * 0.9 * s["sim_seconds"] / 0.1  # every robot stepped all along
    # The bridge's end message stops every robot, wheels first, exit 0.
    for i in range(6):
        assert procs.wait_exit(f"robot{i}", 60) == 0, procs.log(f"robot{i}")
        assert "exit (run ended: done), wheels stopped" in procs.log(f"robot{i}")
