"""Drive-key messages (runtime/platform/robotwire.py), the sim driver and the bridge's pose board."""
import math

import msgpack
import pytest

from deploy.drivers import SimDriver
from runtime.platform.robotwire import (Odometry, RobotWireError, decode_command, decode_end,
                               decode_odometry, encode_command, encode_end, encode_odometry)


def test_round_trips():
    o = Odometry(3, 7, 12.5, 1.0, -2.0, 0.5, 0.1, -0.2)
    assert decode_odometry(encode_odometry(o)) == o
    assert decode_command(encode_command(3, 9, 0.05, -0.01)) == (3, 9, 0.05, -0.01)
    assert decode_end(encode_end(True, "done")) == (True, "done")
    # A stack may send only what it has: velocities are optional, extra fields ignored.
    minimal = msgpack.packb({"v": 1, "id": 2, "seq": 0, "stamp": 0, "x": 1, "y": 2, "theta": 0,
                             "frame_id": "odom"})
    assert decode_odometry(minimal) == Odometry(2, 0, 0.0, 1.0, 2.0, 0.0)


@pytest.mark.parametrize("msg, field", [
    ({"v": 2, "id": 1}, "odometry.v: 2, accepted: 1"),
    ({"v": 1, "id": -1, "seq": 0}, "odometry.id"),
    ({"v": 1, "id": 1, "seq": 0, "stamp": 0, "x": "a", "y": 0, "theta": 0}, "odometry.x"),
    ({"v": 1, "id": 1, "seq": 0, "stamp": 0, "x": 0, "y": math.nan, "theta": 0}, "odometry.y"),
    ({"v": 1, "id": 1, "seq": 0, "stamp": 0, "x": 0, "y": 0}, "odometry.theta"),
])
def test_malformed_odometry_names_the_field(msg, field):
    with pytest.raises(RobotWireError, match=field):
        decode_odometry(msgpack.packb(msg))
    with pytest.raises(RobotWireError, match="not msgpack"):
        decode_odometry(b"\xc1")
    with pytest.raises(RobotWireError, match="command.vy"):
        decode_command(msgpack.packb({"v": 1, "id": 1, "seq": 1, "vx": 0.0}))
    with pytest.raises(RobotWireError, match="end.completed"):
        decode_end(msgpack.packb({"v": 1, "completed": "yes", "reason": ""}))


def test_sim_driver_moves_in_wall_time(monkeypatch):
    import deploy.drivers as drivers

    now = [100.0]
    monkeypatch.setattr(drivers._time, "monotonic", lambda: now[0])
    d = SimDriver((0.0, 0.0, 0.0), model="khepera", radius=0.0704, vmax=0.1, dt=0.1)
    d.command(0.05, 0.0)                       # straight ahead at 5 cm/s
    now[0] += 2.0
    r = d.odometry()
    assert r.pose[0] == pytest.approx(0.1, abs=1e-6) and r.pose[1] == pytest.approx(0.0, abs=1e-9)
    d.stop()
    now[0] += 2.0
    assert d.odometry().pose[0] == pytest.approx(0.1, abs=1e-6)


def test_bridge_prefers_ground_truth_over_estimates():
    import numpy as np

    from world.bridge import BridgeCore

    robots = [{"id": i, "role": "worker", "script": "x.py", "localization": False, "x": 0.0,
               "y": float(i), "theta": 0.0, "params": {}} for i in range(2)]
    cfg = {"dt": 0.1, "max_time": 10.0, "seed": 1, "robots": robots, "finish_roles": [],
           "hosts": [{"name": f"robot{i}", "robots": [i]} for i in range(2)],
           "world": {"model": "khepera", "radius": 0.07, "vmax": 0.1, "range": 4.0, "loss": 0.0,
                     "range_noise": 0.0, "record_every": 1, "deadline": 10.0}}
    core = BridgeCore(cfg)
    core.place(0, (1.0, 1.0, 0.5), truth=False)
    core.place(0, (2.0, 2.0, 0.0), truth=True)
    core.place(0, (9.0, 9.0, 0.0), truth=False)   # an estimate after the truth: ignored
    core.place(1, (3.0, 3.0, 1.0), truth=False)
    core.place(7, (3.0, 3.0, 1.0), truth=True)    # not a robot of the run
    assert core.physics.xy.tolist() == [[2.0, 2.0], [3.0, 3.0]]
    assert np.allclose(core.physics.theta, [0.0, 1.0])
    core.advance(0.0)                             # no physics: poses stay where reported
    assert core.physics.xy.tolist() == [[2.0, 2.0], [3.0, 3.0]]
    assert core.summary(True, "done", 1.0)["pose_source"] == {"0": "truth", "1": "odometry"}
