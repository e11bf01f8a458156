"""Every zenoh key expression of smartswarm (CONTRACTS.md section 4), in one place.

All keys live under ``smartswarm/<run>/``; ``<run>`` is the run id of the config, so several
runs can share one router. Functions return plain strings.
"""
from __future__ import annotations

ROOT = "smartswarm"


def prefix(run: str) -> str:
    """``smartswarm/<run>``: everything of one run."""
    return f"{ROOT}/{run}"


def tick(run: str) -> str:
    """World -> hosts: the state of each step (one message for every host)."""
    return f"{ROOT}/{run}/tick"


def view(run: str) -> str:
    """World -> observers (the live viewer): every robot's pose, a few times per second."""
    return f"{ROOT}/{run}/view"


def act(run: str, host: str) -> str:
    """Host -> world lockstep answer."""
    return f"{ROOT}/{run}/act/{host}"


def acts(run: str) -> str:
    """Every host's answers (the world's one subscriber)."""
    return f"{ROOT}/{run}/act/*"


def robot_state(run: str, robot: int | str) -> str:
    """Queryable: the VM snapshot of one robot (``*`` for all)."""
    return f"{ROOT}/{run}/robot/{robot}/state"


def alive_host(run: str, host: str) -> str:
    """Liveliness token of a host process (``*`` for all)."""
    return f"{ROOT}/{run}/alive/host/{host}"


def alive_robot(run: str, robot: int | str) -> str:
    """Liveliness token of one robot VM."""
    return f"{ROOT}/{run}/alive/robot/{robot}"


def alive_world(run: str) -> str:
    """Liveliness token of the world process: hosts exit when it goes away."""
    return f"{ROOT}/{run}/alive/world"


def progress(run: str) -> str:
    """World -> supervisor progress, about 2 Hz."""
    return f"{ROOT}/{run}/progress"


def control(run: str) -> str:
    """Supervisor -> world control (``{"cmd": "stop"}``)."""
    return f"{ROOT}/{run}/control"


def radio(run: str, robot: int | str) -> str:
    """Robot -> robots in range: its beacon of each step (pose estimate and packet,
    ``runtime.platform.rab``; ``*`` for all)."""
    return f"{ROOT}/{run}/robot/{robot}/radio"


def end(run: str) -> str:
    """Bridge world -> robots: the run is over (``runtime.platform.robotwire`` end message)."""
    return f"{ROOT}/{run}/end"


# The drive keys: between a robot process's driver and its robot's stack. Outside any run
# (a robot's stack does not know the run) so any robot stack can plug in; payloads and their
# schema in ``runtime.platform.robotwire``.
def drive_odom(robot: int | str) -> str:
    """Robot stack -> driver: odometry (pose estimate, velocities)."""
    return f"{ROOT}/drive/{robot}/odom"


def drive_cmd(robot: int | str) -> str:
    """Driver -> robot stack: velocity command in the robot frame."""
    return f"{ROOT}/drive/{robot}/cmd"


def drive_truth(robot: int | str) -> str:
    """A ground-truth pose source (motion capture, a fake robot) -> the bridge world."""
    return f"{ROOT}/drive/{robot}/truth"


def last_chunk(key: str) -> str:
    """The last ``/``-separated chunk of a key (a host name, ...)."""
    return key.rsplit("/", 1)[-1]
