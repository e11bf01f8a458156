"""The ros2 driver (deploy/ros2.py) against a fake ROS 2 robot speaking the same keys and CDR."""
import math
import re
import time

import pytest

ros2 = pytest.importorskip("deploy.ros2", reason="the [ros2] extra (zenoh-ros2-sdk) is not installed")

from robot_procs import SQUARE6_QUICK, Procs, free_port, wait_for  # noqa: E402


def test_shipped_definitions_give_ros2s_type_hashes_and_nothing_is_fetched(caplog):
    from zenoh_ros2_sdk import message_registry
    from zenoh_ros2_sdk.utils import get_type_hash, load_dependencies_recursive

    ros2.setup()
    reg = message_registry.get_registry()
    twist = ros2.definition(ros2.TWIST)
    deps = load_dependencies_recursive(ros2.TWIST, twist, reg)
    # The RIHS01 hash ROS 2 itself computes for geometry_msgs/msg/Twist.
    assert get_type_hash(ros2.TWIST, msg_definition=twist, dependencies=deps) == \
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
    odom_deps = load_dependencies_recursive(ros2.ODOMETRY, ros2.definition(ros2.ODOMETRY), reg)
    assert {"std_msgs/msg/Header", "builtin_interfaces/msg/Time",
            "geometry_msgs/msg/PoseWithCovariance"} <= set(odom_deps)
    # Not shipped: the SDK's download is refused (it logs the refusal and finds nothing).
    assert reg.get_msg_file_path("sensor_msgs/msg/Imu") is None
    assert "nothing is fetched from the network" in caplog.text


def test_goto_vector_to_twist():
    d = ros2.Ros2Driver(connect="tcp/127.0.0.1:7447")
    assert d.twist(0.05, 0.0) == pytest.approx((0.05, 0.0))
    v, w = d.twist(-0.01, 0.1)             # over 90 deg to the left: turn on the spot
    assert v == pytest.approx(0.0) and w == pytest.approx(2 * 0.1 / 0.1054)
    assert ros2.router_of("tcp/10.1.2.3:7000") == ("10.1.2.3", 7000)
    with pytest.raises(ValueError, match="driver_connect"):
        ros2.router_of("tls/host:7447")


@pytest.mark.integration
def test_driver_drives_a_fake_ros2_robot_and_reads_its_odometry(tmp_path):
    procs = Procs(str(tmp_path / "logs"))
    router = f"tcp/127.0.0.1:{free_port()}"
    driver = None
    try:
        procs.smartswarm("router", "router", "--listen", router)
        procs.wait_log("router", "listening", 60)
        procs.smartswarm("fake", "fake-robot", "--mission", SQUARE6_QUICK, "--ids", "4,5",
                         "--protocol", "ros2", "--frame", "start", "--connect", router)
        procs.wait_log("fake", "fake-robot: 2 robot(s)", 120)
        # Robot 5 through a robot process (ros2 driver); robot 4 driven from here.
        conf = tmp_path / "robot.toml"
        conf.write_text('driver = "ros2"\nframe = "start"\nstart = "now"\n')
        procs.smartswarm("robot5", "robot", "--id", "5", "--mission", SQUARE6_QUICK,
                         "--router", router, "--config", str(conf))
        from deploy.robot import mission_config

        poses = [(r["x"], r["y"], r["theta"]) for r in mission_config(SQUARE6_QUICK, run=None)["robots"]]
        start = poses[4]
        driver = ros2.Ros2Driver(connect=router, namespace="robot4", frame="start", origin=start)
        driver.open()
        first = wait_for(driver.odometry, 120, "odometry of robot 4 over rmw_zenoh keys")
        assert first.pose == pytest.approx(start, abs=1e-6)  # its start frame, composed
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3.0:   # 5 cm/s straight ahead for 3 s
            driver.command(0.05, 0.0)
            time.sleep(0.1)
        driver.stop()
        time.sleep(0.5)
        end = driver.odometry().pose
        moved = math.hypot(end[0] - start[0], end[1] - start[1])
        heading = math.atan2(end[1] - start[1], end[0] - start[0])
        assert 0.10 < moved < 0.20, moved     # about 0.15 m, give or take the machine's load
        assert abs(math.remainder(heading - start[2], 2 * math.pi)) < 0.05  # along its heading
        # The robot process reads its odometry (its pose line is its mission pose) and steps.
        pattern = r"robot 5 t=.*pose=\(([-\d.]+), ([-\d.]+), ([-\d.]+)\)"
        m = wait_for(lambda: re.search(pattern, procs.log("robot5")), 120,
                     "a state line of robot 5 with its pose")
        assert [float(v) for v in m.groups()] == pytest.approx(poses[5], abs=6e-3)  # as printed
        procs.interrupt("robot5")
        assert procs.wait_exit("robot5", 60) == 0
        procs.interrupt("fake")
        assert procs.wait_exit("fake", 60) == 0
        commands = int(re.search(r"commands (\d+)", procs.log("fake")).group(1))
        assert commands > 30  # robot 4's from here and robot 5's Twists (its stop included)
    finally:
        if driver is not None:
            driver.close()
        procs.close()

