"""The worker law on arrays, and the worker script over LocalSwarm (no physics)."""
import numpy as np
import pytest

from agents.cp import CP_STIGMERGY, CPReader, put_cp, read_cp
from agents.potential import WorkerInput, phi, worker_command, worker_commands
from agents.worker import BondTable, Worker
from runtime import VM, LocalSwarm, Medium, Script

LAW = dict(k=2.0, alpha=0.1, beta=0.9, rfov=0.8, density=0.7, safety=0.3, rigid_gain=5.0,
           guide_speed=0.01)
NONE = np.zeros((0, 2))
# two bonded worker neighbours 1.0 m away (rest 0.7 m: phi(0.3) = 0.5 * 2 * 0.09 = 0.09 m/s
# each, toward them) and one guide 0.5 m away along +x
BONDS = np.array([[1.0, 0.0], [0.0, 1.0]])
GUIDE = np.array([[0.5, 0.0]])


def test_phi_is_a_signed_harmonic():
    assert phi(0.2, 2.0) == pytest.approx(0.04)
    assert phi(-0.2, 2.0) == pytest.approx(-0.04)
    assert phi(0.0, 2.0) == 0.0


def law(mode, guides=GUIDE, others=NONE, bonds=BONDS, **kw):
    """The command with ``bonds`` bonded, ``guides`` the guides and ``others`` other neighbours."""
    xy = np.vstack([bonds, guides, others])
    bonded = np.arange(len(bonds))
    is_guide = np.zeros(len(xy), bool)
    is_guide[len(bonds):len(bonds) + len(guides)] = True
    return worker_command(xy, bonded, 0.7, is_guide, mode=mode, **{**LAW, **kw})


def test_no_guide_near_the_bonds_add_up():
    # reference: the sum of the bond terms, 0.09 m/s toward each neighbour
    assert law("loose", guides=NONE) == pytest.approx([0.09, 0.09])
    # a guide beyond rfov (0.8 m) is no guide near
    far = np.array([[0.9, 0.0]])
    assert law("loose", guides=far) == pytest.approx([0.09, 0.09])
    # the paper's text: their mean
    assert law("loose", guides=NONE, law="paper") == pytest.approx([0.045, 0.045])


def test_a_guide_near_loose_nudges_at_one_centimetre_per_second():
    # 0.1 * mean(bonds) - 0.9 * 0.01 m/s toward the guide
    assert law("loose") == pytest.approx([0.0045 - 0.009, 0.0045])


def test_a_guide_near_in_shape_mode_pushes_by_its_distance():
    # |v_g| = 0.5 m read as 0.5 m/s: 0.1 * mean(bonds) - 0.9 * 0.5 (the robot's limit clamps it)
    assert law("shape") == pytest.approx([0.0045 - 0.45, 0.0045])


def test_rigid_multiplies_the_whole_command_by_five():
    assert law("rigid") == pytest.approx([5 * (0.0045 - 0.009), 5 * 0.0045])
    assert law("rigid", guides=NONE) == pytest.approx([0.45, 0.45])


def test_the_paper_variant_pushes_away_by_the_mean_unit_vector():
    assert law("loose", law="paper") == pytest.approx([0.0045 - 0.9, 0.0045])


def test_a_neighbour_inside_the_safety_distance_replaces_the_command():
    # a worker 0.2 m ahead: phi(0.2 - 0.7) = -0.25 m/s, away from it; a guide 0.25 m to the
    # right: phi(-0.45) = -0.2025 m/s, away from it; the sum, in every mode
    guide = np.array([[0.0, -0.25]])
    for mode in ("loose", "shape", "rigid"):
        assert law(mode, guides=guide, others=np.array([[0.2, 0.0]])) == pytest.approx([-0.25, 0.2025])


def test_bonds_and_guides_select_rows_by_mask_or_index_alike():
    xy = np.vstack([BONDS, GUIDE, [[0.0, -1.2]]])  # two bonded, the guide, one not bonded
    mask = np.array([True, True, False, False])
    guide = np.array([False, False, True, False])
    for mode in ("loose", "shape", "rigid"):
        by_mask = worker_command(xy, mask, 0.7, guide, mode=mode, **LAW)
        by_index = worker_command(xy, np.array([0, 1]), 0.7, np.array([2]), mode=mode, **LAW)
        assert by_mask.tolist() == by_index.tolist() == law(mode).tolist()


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


def _random_step(rng, n):
    """A worker's step with ``n`` neighbours: random positions (some inside the safety
    distance, some guides within rfov), bonds, mode, law and rests (one, or per bond)."""
    xy = rng.uniform(-1.2, 1.2, (n, 2)) * rng.choice([1.0, 3.0], (n, 1))
    guides = rng.random(n) < 0.15
    bonded = ~guides & (rng.random(n) < 0.6)
    mode = str(rng.choice(["loose", "shape", "rigid"]))
    rest = rng.uniform(0.5, 0.9, int(bonded.sum())) if mode == "rigid" else 0.7
    return WorkerInput(xy, bonded, rest, guides, mode, str(rng.choice(["reference", "paper"])),
                       2.0, 0.1, 0.9, 0.8, 0.7, float(rng.choice([0.0, 0.3])), 5.0, 0.01)


def test_a_workers_command_does_not_depend_on_who_shares_the_call():
    """worker_commands over many workers gives each the bits worker_command gives it alone
    (with no neighbour, no bond, no guide near, neighbours too close, every mode and law)."""
    rng = np.random.default_rng(3)
    for trial in range(40):
        steps = [_random_step(rng, int(rng.choice([0, 1, 2, 7, 30, 160]))) for _ in range(25)]
        together = worker_commands(steps)
        for s, got in zip(steps, together):
            alone = worker_command(s.xy, s.bonded, s.rest, s.guides, mode=s.mode, law=s.law,
                                   k=s.k, alpha=s.alpha, beta=s.beta, rfov=s.rfov,
                                   density=s.density, safety=s.safety,
                                   rigid_gain=s.rigid_gain, guide_speed=s.guide_speed)
            assert got.tolist() == alone.tolist(), (trial, s)
    # the cases all occurred: a safety command, a guided one, one with no bond
    assert any(s.safety and (np.hypot(*s.xy.T) < s.safety).any() for s in steps)


def test_the_bond_table_answers_a_changed_query_afresh():
    """The table reuses its last answer only for the same ids: not for other ids, and not for
    the same array changed in place since (the table keeps a copy of the query)."""
    table = BondTable(np.array([7, 3, 11]), np.array([0.5, 0.6, 0.7]))
    q = np.array([3, 4, 11, 12])
    known, stored = table.lookup(q)
    assert known.tolist() == [True, False, True, False] and stored[[0, 2]].tolist() == [0.6, 0.7]
    again = table.lookup(np.array([3, 4, 11, 12]))
    assert again[0].tolist() == known.tolist() and again[1][[0, 2]].tolist() == [0.6, 0.7]
    q[1] = 7  # the caller's array, reused with new contents
    known, stored = table.lookup(q)
    assert known.tolist() == [True, True, True, False] and stored[:3].tolist() == [0.6, 0.5, 0.7]
    assert table.lookup(np.array([11]))[0].tolist() == [True]
    assert BondTable().lookup(np.array([1, 2]))[0].tolist() == [False, False]


def test_worker_stands_still_until_it_has_every_cp():
    vms, swarm = _pair(0.85, {"0": {"density": 0.7, "fov": 0.7}})  # no mode, no rfov
    swarm.run(100)
    assert read_cp(vms[0].script.cp.stig) is None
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
