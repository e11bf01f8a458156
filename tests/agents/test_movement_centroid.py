"""Which centroid a moving guide keeps its distance and angle to (``[guide] movement_centroid``).

square-6 (LocalSwarm, holonomic) until both guides move; then the workers are frozen and two
of them put where guide A no longer hears them (beyond the 4 m radio range) but guide B does.
With ``heard`` (SPEC section 4, the default) A keeps to the mean of the two workers it still
hears; with ``shared`` it keeps to the guides' pooled estimate, Σ sums / Σ counts of what each
guide hears, which still counts the two workers A lost.
"""
import numpy as np
import pytest

from tests.agents.test_shaping import build, phases

RANGE = 4.0  # m, the mission's radio range


def moved_with_two_workers_out_of_reach(mode):
    cfg, vms, swarm = build("square-6", robot="holonomic", guide={"movement_centroid": mode})
    assert cfg["world"]["range"] == RANGE
    n = cfg["mission"]["workers"]
    a, b = [v for v in vms if v.robot.role == "guide"]
    ia, ib = swarm.index(a.id), swarm.index(b.id)
    frozen = {}

    def until(s):
        if not frozen and all(p == "moving" for p in phases(vms)):
            away = s.xy[ib] - s.xy[ia]
            xy = s.xy[:n].copy()
            xy[:2] = s.xy[ia] + (RANGE + 0.5) * away / np.hypot(*away) + [[0, 0.1], [0, -0.1]]
            frozen["xy"], frozen["step"] = xy, s.step_count
        if frozen:
            s.xy[:n] = frozen["xy"]
            # two sharing periods (10 steps each) for both guides' new observations to arrive
            return s.step_count - frozen["step"] >= 25
        return False

    swarm.run(20000, until=until)
    assert frozen, f"the guides never all moved: {phases(vms)}"
    assert a.script.phase.value == "moving", a.script.phase
    w = swarm.xy[:n]
    heard = {i: w[np.hypot(*(w - swarm.xy[i]).T) < RANGE] for i in (ia, ib)}
    assert len(heard[ia]) == 2 and len(heard[ib]) == 4, {i: len(h) for i, h in heard.items()}
    pooled = sum(h.sum(axis=0) for h in heard.values()) / sum(len(h) for h in heard.values())
    return a.script.to_centroid, swarm.xy[ia], heard[ia].mean(axis=0), pooled


@pytest.mark.parametrize("mode", ["heard", "shared"])
def test_a_moving_guide_keeps_to_the_centroid_its_mode_names(mode):
    to_c, pos, heard_mean, pooled = moved_with_two_workers_out_of_reach(mode)
    want, other = (heard_mean, pooled) if mode == "heard" else (pooled, heard_mean)
    # the two candidates are far apart here, so matching one is not matching both
    assert np.hypot(*(heard_mean - pooled)) > 0.5
    # a guide's shared sums are rounded to 1 mm
    np.testing.assert_allclose(pos + to_c, want, atol=0.01)
    assert np.hypot(*(pos + to_c - other)) > 0.4
