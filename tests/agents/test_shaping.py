"""The guides shape a small worker cluster (LocalSwarm, holonomic, no collisions).

Runs the real Worker and Guide scripts from a mission's run config until every guide
reports "shaped", then checks the outline has the clover's lobes; the same check rejects the
unshaped cluster of the same run, and the guides went through the states in order.
"""
import importlib
import math

import numpy as np
import pytest

from agents.missions import load_mission
from agents.shapecheck import FORMED, lobe_ratio
from runtime import VM, LocalSwarm, Medium

CLOVER = (0.0, math.pi / 2, math.pi, -math.pi / 2)


def build(name, seed=1, guide=None, **over):
    """The mission's LocalSwarm; ``guide`` overrides fields of its ``[guide]`` table."""
    cfg = load_mission(name, **over).run_config(seed)
    vms = []
    for r in cfg["robots"]:
        if guide and r["role"] == "guide":
            r["params"]["guide"] = {**r["params"]["guide"], **guide}
        mod, cls = r["script"].split(":")
        script = getattr(importlib.import_module(mod), cls)()
        vms.append(VM(r["id"], script, role=r["role"], seed=seed, params=r["params"],
                      localization=r["localization"]))
    xy = np.array([[r["x"], r["y"]] for r in cfg["robots"]])
    theta = np.array([r["theta"] for r in cfg["robots"]])
    swarm = LocalSwarm(vms, xy, theta, Medium(range_m=cfg["world"]["range"]),
                       kinematics="holonomic", vmax=cfg["world"]["vmax"])
    return cfg, vms, swarm


def phases(vms):
    return [v.robot.status.get("phase") for v in vms if v.robot.role == "guide"]


@pytest.fixture(scope="module")
def shaped_run():
    cfg, vms, swarm = build("demo", robot="holonomic")  # LocalSwarm is holonomic
    n = cfg["mission"]["workers"]
    seen = []
    unshaped = None

    def until(s):
        nonlocal unshaped
        ph = phases(vms)
        state = vms[n].robot.status.get("state")
        if not seen or seen[-1] != state:
            seen.append(state)
        if unshaped is None and all(p == "press" for p in ph):
            unshaped = s.xy[:n].copy()  # after the density pulse, before pressing
        return all(p in ("shaped", "loose", "moving") for p in ph)

    steps = swarm.run(6000, until=until)
    errors = [v.snapshot()["stats"]["errors"] for v in vms]
    return swarm, vms, n, unshaped, seen, steps, errors


def test_guides_shape_a_clover(shaped_run):
    swarm, vms, n, unshaped, seen, steps, errors = shaped_run
    assert sum(errors) == 0
    assert all(p in ("shaped", "loose", "moving") for p in phases(vms)), f"stuck: {phases(vms)}"
    assert seen[:3] == ["task_allocation", "shaping_setup", "shaping"]
    assert lobe_ratio(swarm.xy[:n], CLOVER) > FORMED + 0.3


def test_the_check_rejects_the_unshaped_cluster(shaped_run):
    _, _, n, unshaped, *_ = shaped_run
    assert unshaped is not None
    assert lobe_ratio(unshaped, CLOVER) < FORMED


def test_guides_stand_at_their_target_angles(shaped_run):
    swarm, vms, n, *_ = shaped_run
    c = swarm.xy[:n].mean(axis=0)
    rel = swarm.xy[n:] - c
    ang = np.arctan2(rel[:, 1], rel[:, 0])
    for target in CLOVER:
        off = np.abs((ang - target + math.pi) % (2 * math.pi) - math.pi)
        assert off.min() < 0.35, f"no guide near {target:.2f} rad: {np.round(ang, 2)}"
