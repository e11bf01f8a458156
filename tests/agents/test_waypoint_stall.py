"""A guide held short of its waypoint gives the goal up after ``[timeouts] waypoint_stall``.

square-6 with its goal 5 m away (LocalSwarm, holonomic): once every guide is moving, the workers are frozen in place,
so the formation cannot follow and each guide settles where its pull-back to the cluster
balances its push to the waypoint. Each must then log ``waypoint_unreached`` (with its
distance) no sooner than the stall time after its last progress, pass the goal barrier and
finish with a reason that says so, instead of holding the run to its time limit.
"""
import numpy as np

from tests.agents.test_shaping import build, phases

STALL = 40.0  # s


def test_a_guide_held_short_of_its_waypoint_gives_it_up_and_says_so():
    cfg, vms, swarm = build("square-6", robot="holonomic")
    n = cfg["mission"]["workers"]
    guides = [v for v in vms if v.robot.role == "guide"]
    for v in guides:
        v.script.to["waypoint_stall"] = STALL
        # a goal 5x as far: past the frozen cluster, the pull-back to it holds each guide
        v.script.stages = [{**st, "goals": (5 * np.asarray(st["goals"], float)).tolist()}
                           for st in v.script.stages]
    frozen = {}

    def until(s):
        if not frozen and all(p == "moving" for p in phases(vms)):
            frozen["xy"] = s.xy[:n].copy()
            frozen["time"] = guides[0].robot.time
        if frozen:
            s.xy[:n] = frozen["xy"]
        return all(v.robot.finished for v in guides)

    steps = swarm.run(20000, until=until)
    assert frozen, "the guides never started moving"
    assert all(v.robot.finished for v in guides), f"guides still {phases(vms)} after {steps} steps"
    tol = cfg["robots"][n]["params"]["guide"]["target_tolerance"]
    for v in guides:
        assert v.robot.finished == "waypoint not reached: stage 0 goal 0"
        assert v.script.unreached == ["stage 0 goal 0"]
        gave_up = [(step, f) for step, r, kind, f in swarm.events
                   if r == v.id and kind == "waypoint_unreached"]
        assert len(gave_up) == 1, gave_up
        step, f = gave_up[0]
        assert (f["stage"], f["goal"]) == (0, 0) and f["distance"] > tol, f
        # never before the stall time had passed since the freeze
        assert step * swarm.dt - frozen["time"] >= STALL
