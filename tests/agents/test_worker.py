"""The worker law on arrays, and the worker script over LocalSwarm (no physics)."""
import numpy as np
import pytest

from agents.cp import CP_STIGMERGY, CPReader, put_cp, read_cp
from agents.potential import command, phi, units, worker_command
from agents.worker import Worker
from runtime import VM, LocalSwarm, Medium, Script

LAW = dict(k=2.0, alpha=0.1, beta=0.9, rfov=0.8, density=0.7, safety=0.3)
NONE = np.zeros((0, 2))


def test_phi_is_a_signed_harmonic():
    assert phi(0.2, 2.0) == pytest.approx(0.04)
    assert phi(-0.2, 2.0) == pytest.approx(-0.04)
    assert phi(0.0, 2.0) == 0.0


def test_bonds_attract_beyond_rest_and_repel_below():
    far = worker_command(np.array([[1.0, 0.0]]), np.array([0.7]), NONE, np.array([[1.0, 0.0]]), **LAW)
    near = worker_command(np.array([[0.5, 0.0]]), np.array([0.7]), NONE, np.array([[0.5, 0.0]]), **LAW)
    assert far[0] > 0 and near[0] < 0 and abs(far[1]) < 1e-12


def test_safety_overrides_everything():
    xy = np.array([[0.2, 0.0], [0.0, 0.8]])
    u = worker_command(xy[1:], np.array([0.7]), NONE, xy, **LAW)
    assert u[0] < 0 and u[1] == pytest.approx(0.0)


def test_guides_within_rfov_push_workers_away():
    bond = np.array([[0.0, 0.7]])
    u = worker_command(bond, np.array([0.7]), np.array([[0.5, 0.0]]), np.vstack([bond, [[0.5, 0.0]]]), **LAW)
    assert u[0] == pytest.approx(-0.9)
    far = worker_command(bond, np.array([0.7]), np.array([[0.9, 0.0]]), np.vstack([bond, [[0.9, 0.0]]]), **LAW)
    assert far[0] == pytest.approx(0.0)


def test_rigid_gain_scales_the_command():
    a = worker_command(np.array([[1.0, 0.0]]), np.array([0.7]), NONE, np.array([[1.0, 0.0]]), **LAW)
    b = worker_command(np.array([[1.0, 0.0]]), np.array([0.7]), NONE, np.array([[1.0, 0.0]]), gain=5.0, **LAW)
    assert b == pytest.approx(5 * a)


class CPWriter(Script):
    """Puts a CP schedule {step: cps} into the stigmergy (a stand-in for the guides)."""

    def init(self, robot):
        self.cp = robot.stigmergy(CP_STIGMERGY)

    def step(self, robot):
        cps = robot.params["schedule"].get(str(robot.step_count))
        if cps:
            put_cp(self.cp, **cps)


def _pair(distance, schedule):
    vms = [VM(0, Worker(), role="worker", seed=1, params={}, localization=False),
           VM(1, Worker(), role="worker", seed=1, params={}, localization=False),
           VM(9, CPWriter(), role="guide", seed=1, params={"schedule": schedule}, localization=True)]
    xy = np.array([[0.0, 0.0], [distance, 0.0], [0.0, 3.5]])
    return vms, LocalSwarm(vms, xy, np.zeros(3), Medium(range_m=4.0), kinematics="holonomic")


def _gap(swarm):
    return float(np.hypot(*(swarm.xy[0] - swarm.xy[1])))


LOOSE = {"density": 0.7, "fov": 0.7, "rfov": 0.8, "mode": "loose"}


def test_worker_stands_still_until_it_has_every_cp():
    vms, swarm = _pair(0.85, {"0": {"density": 0.7, "fov": 0.7}})  # no mode, no rfov
    swarm.run(100)
    assert read_cp(vms[0].script.cp_stig) is None
    assert _gap(swarm) == pytest.approx(0.85)


def test_loose_workers_settle_at_the_density():
    vms, swarm = _pair(0.85, {"0": LOOSE})
    swarm.run(400)
    assert _gap(swarm) == pytest.approx(0.7, abs=0.03)


def test_rigid_keeps_the_stored_distance_and_shape_the_density():
    vms, swarm = _pair(0.5, {"0": {**LOOSE, "mode": "rigid"}})
    swarm.run(300)
    assert _gap(swarm) == pytest.approx(0.5, abs=0.02)
    vms, swarm = _pair(0.5, {"0": {**LOOSE, "mode": "shape"}})
    swarm.run(400)
    assert _gap(swarm) == pytest.approx(0.7, abs=0.03)


@pytest.mark.parametrize("drive, steering, turns", [
    ("khepera", "turn_first", True), ("khepera", "plain", False), ("holonomic", "turn_first", False)])
def test_khepera_workers_turn_on_the_spot_before_backing_away(drive, steering, turns):
    # Worker 0 faces +x with a worker 0.5 m ahead (closer than the density): the wanted command
    # points straight behind it. Turning first, it asks for a spin (a vector 100 deg off its
    # heading), the reference drive and holonomic robots get the raw command (180 deg).
    params = {"drive": drive, "worker": {"steering": steering}}
    vms = [VM(i, Worker(), role="worker", seed=1, params=params, localization=False) for i in (0, 1)]
    vms.append(VM(9, CPWriter(), role="guide", seed=1, params={"schedule": {"0": LOOSE}},
                  localization=True))
    swarm = LocalSwarm(vms, np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 3.5]]), np.zeros(3),
                       Medium(range_m=4.0), kinematics="static")
    swarm.run(5)
    vx, vy = swarm.cmd[0]
    assert np.hypot(vx, vy) > 0.002  # it does want to move
    angle = abs(np.degrees(np.arctan2(vy, vx)))
    assert angle == pytest.approx(100.0 if turns else 180.0, abs=1.0)


def test_cp_reader_follows_every_change_of_the_replica():
    vm = VM(0, CPWriter(), role="guide", seed=1, params={"schedule": {}}, localization=True)
    stig = vm.robot.stigmergy(CP_STIGMERGY)
    reader = CPReader(stig)
    put_cp(stig, density=0.7, fov=0.7, rfov=0.8)
    assert reader.read() is None                      # no mode yet
    put_cp(stig, mode="loose")
    first = reader.read()
    assert first == LOOSE and reader.read() is first  # unchanged replica: the same dict
    put_cp(stig, mode="rigid")
    assert reader.read() == {**LOOSE, "mode": "rigid"} == read_cp(stig)
    stig.delete("fov")
    assert reader.read() is None


def _plain_law(bond_xy, rest, guide_xy, all_xy, *, k, alpha, beta, rfov, density, safety, gain):
    """The law written out directly, each set with its own unit vectors (the reference)."""
    def unit(xy):
        d = np.hypot(xy[:, 0], xy[:, 1])
        return xy / np.where(d > 1e-9, d, 1.0)[:, None], d

    u, d = unit(all_xy)
    if (d < safety).any():
        c = d < safety
        return (phi(d[c] - density, k)[:, None] * u[c]).sum(axis=0)
    w = np.zeros(2)
    if len(bond_xy):
        u, d = unit(bond_xy)
        w = (phi(d - rest, k)[:, None] * u).mean(axis=0)
    g = np.zeros(2)
    u, d = unit(guide_xy)
    if (d < rfov).any():
        g = -u[d < rfov].mean(axis=0)
    return gain * (alpha * w + beta * g) if g.any() else gain * w


def test_law_on_shared_unit_vectors_is_bit_identical_to_the_plain_law():
    # the worker computes unit vectors once per step and takes subsets' rows: the recorded
    # trajectories stay the same only if every bit of the command does
    rng = np.random.default_rng(5)
    for trial in range(400):
        n = int(rng.integers(0, 30))
        dist = rng.uniform(0.0, 4.0, n).astype(np.float32)
        azi = rng.uniform(-np.pi, np.pi, n).astype(np.float32)
        xy = np.empty((n, 2))
        np.multiply(dist, np.cos(azi), out=xy[:, 0])
        np.multiply(dist, np.sin(azi), out=xy[:, 1])
        is_g = rng.random(n) < 0.2
        widx = np.flatnonzero(~is_g)
        sel = rng.random(len(widx)) < 0.7
        rest = rng.uniform(0.3, 1.0, int(sel.sum()))
        law = {**LAW, "safety": float(rng.choice([0.3, 0.0])), "rfov": float(rng.choice([0.8, 3.0])),
               "gain": float(rng.choice([1.0, 5.0]))}
        want = _plain_law(xy[widx][sel], rest, xy[is_g], xy, **law)
        u, d = units(xy)
        got = command(u, d, slice(None), widx[sel], rest, np.flatnonzero(is_g), **law)
        assert got.tobytes() == want.tobytes(), trial
        assert worker_command(xy[widx][sel], rest, xy[is_g], xy, **law).tobytes() == want.tobytes()
