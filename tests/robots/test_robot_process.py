"""`smartswarm robot`: bad input, SIGINT, and a router gone for longer than the grace period."""
import signal
import threading

import pytest

from deploy.cli import main
from robot_procs import SQUARE6_QUICK, Procs, free_port, wait_for
from runtime.platform import keys
from runtime.platform.robotwire import decode_command


def _usage(capsys, *argv):
    code = main(["robot", *argv])
    return code, capsys.readouterr().err


@pytest.mark.parametrize("argv, field", [
    (["--id", "99", "--mission", SQUARE6_QUICK], "--id: 99 is not a robot of the mission; accepted: 0, 1"),
    (["--id", "x", "--mission", SQUARE6_QUICK], "--id: 'x' is not an integer"),
    (["--id", "1", "--mission", SQUARE6_QUICK, "--driver", "can"], "--driver: 'can'; accepted: sim, zenoh, ros2"),
    (["--id", "1", "--mission", SQUARE6_QUICK, "--role", "guide"], "--role: 'guide', but the mission makes robot 1 a 'worker'"),
    (["--id", "1", "--mission", "nosuch.toml"], "mission: no such file"),
    (["--id", "1", "--mission", SQUARE6_QUICK, "--start", "later"], "--start: 'later'; accepted: world, now"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, argv, field):
    code, err = _usage(capsys, *argv)
    assert code == 2 and field in err and len(err.strip().splitlines()) == 1, err


def test_bad_config_file_keys(capsys, tmp_path):
    cfg = tmp_path / "robot.toml"
    for text, field in [("routr = 'x'\n", "routr: unknown key; accepted: run, router"),
                        ("router_grace = -1\n", "router_grace: -1; accepted: seconds > 0"),
                        ("frame = 'odom'\n", "frame: 'odom'; accepted: world, start"),
                        ("router = [\n", "is not valid TOML")]:
        cfg.write_text(text)
        code, err = _usage(capsys, "--id", "1", "--mission", SQUARE6_QUICK, "--config", str(cfg))
        assert code == 2 and field in err, err


@pytest.fixture
def procs(tmp_path):
    p = Procs(str(tmp_path / "logs"))
    yield p
    p.close()


@pytest.mark.integration
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_the_wheels_and_exits_0(procs, sig):
    router = f"tcp/127.0.0.1:{free_port()}"
    procs.smartswarm("router", "router", "--listen", router)
    procs.wait_log("router", "listening", 60)
    procs.smartswarm("robot", "robot", "--id", "4", "--mission", SQUARE6_QUICK, "--router", router,
                     "--driver", "sim", "--start", "now")
    procs.wait_log("robot", "robot 4 t=", 120)  # a state line: it steps
    procs.procs["robot"].send_signal(sig)
    assert procs.wait_exit("robot", 30) == 0
    assert "robot 4: exit (signal), wheels stopped" in procs.log("robot")


@pytest.mark.integration
def test_router_gone_longer_than_the_grace_stops_the_wheels_and_exits_3(procs, tmp_path):
    """The robot's stack on a local router of its own (as on a real robot), the swarm on
    another: when the swarm router dies the robot holds its VM (no more step commands) and
    stops the wheels, which it still reaches, until the grace period ends."""
    from runtime.platform.transport import Transport

    swarm, local = (f"tcp/127.0.0.1:{free_port()}" for _ in range(2))
    procs.smartswarm("router", "router", "--listen", swarm)
    procs.smartswarm("fake", "fake-robot", "--mission", SQUARE6_QUICK, "--ids", "0",
                     "--listen", local)
    procs.wait_log("router", "listening", 60)
    procs.wait_log("fake", "listening on", 60)
    conf = tmp_path / "robot.toml"
    conf.write_text(f'driver_connect = "{local}"\nrouter_grace = 3.0\nstart = "now"\n')
    cmds = []
    lock = threading.Lock()

    def on_cmd(data):
        with lock:
            cmds.append(decode_command(data)[2:])

    tx = Transport.client(local)
    try:
        tx.subscribe_callback(keys.drive_cmd(0), on_cmd)
        procs.smartswarm("robot", "robot", "--id", "0", "--mission", SQUARE6_QUICK,
                         "--router", swarm, "--config", str(conf))
        procs.wait_log("robot", "robot 0 t=", 120)
        wait_for(lambda: len(cmds) >= 10, 60, "step commands on the drive key")
        procs.interrupt("router")
        assert procs.wait_exit("router", 30) == 0
        procs.wait_log("robot", "router gone, wheels stopped", 60)
        with lock:
            n = len(cmds)
        assert procs.wait_exit("robot", 60) == 3, procs.log("robot")
        assert "exit (router gone for" in procs.log("robot")
        with lock:
            after = cmds[n:]
        # While it waited, every command it sent was a stop (one per period: > 1 s of them).
        assert len(after) >= 10 and set(after) == {(0.0, 0.0)}, after
    finally:
        tx.close()


@pytest.mark.parametrize("argv, field", [
    (["fake-robot", "--mission", SQUARE6_QUICK, "--rate", "0"], "--rate: '0'; accepted: numbers > 0"),
    (["fake-robot", "--mission", SQUARE6_QUICK, "--dropout", "2"], "--dropout: '2'; accepted: numbers >= 0.0 and <= 1.0"),
    (["fake-robot", "--mission", SQUARE6_QUICK, "--ids", "0,9"], "--ids: '0,9'; accepted: all or"),
    (["fake-robot", "--mission", SQUARE6_QUICK, "--protocol", "can"], "--protocol: 'can'; accepted: zenoh, ros2"),
    (["world", "--mission", SQUARE6_QUICK], "--bridge: required"),
    (["world", "--bridge", "--mission", SQUARE6_QUICK, "--lost-after", "x"], "--lost-after: 'x'"),
])
def test_fake_robot_and_bridge_bad_input(capsys, argv, field):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and field in err and len(err.strip().splitlines()) == 1, err
