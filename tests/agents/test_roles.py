"""GuideTracker: which neighbours are guides heard lately (the beacon of agents.roles)."""
import numpy as np

from agents.roles import TOPIC, GuideTracker


class _Neighbors:
    def listen(self, topic, fn):
        self.topic, self.fn = topic, fn


class _Robot:
    def __init__(self):
        self.neighbors = _Neighbors()
        self.step_count = 0


def test_mask_marks_guides_heard_lately_and_forgets_silent_ones():
    robot = _Robot()
    tracker = GuideTracker(robot, max_age=3)
    assert robot.neighbors.topic == TOPIC
    ids = np.array([1, 3, 7, 9, 40], dtype=np.int64)
    assert not tracker.mask(ids).any()                      # nothing heard yet
    robot.neighbors.fn(TOPIC, "edge", 3)
    robot.neighbors.fn(TOPIC, "moving", 7)
    robot.neighbors.fn(TOPIC, 5, 9)                          # not a phase: ignored
    assert tracker.mask(ids).tolist() == [False, True, True, False, False]
    assert tracker.phase(7) == "moving" and tracker.phase(9) is None
    robot.step_count = 3
    robot.neighbors.fn(TOPIC, "edge", 40)                    # heard within the same step
    assert tracker.mask(ids).tolist() == [False, True, True, False, True]
    robot.step_count = 4                                     # 3 and 7 silent for 4 steps
    assert tracker.mask(ids).tolist() == [False, False, False, False, True]
    assert tracker.mask(np.zeros(0, dtype=np.int64)).shape == (0,)


def test_a_guide_heard_again_stays_marked_past_its_first_expiry():
    robot = _Robot()
    tracker = GuideTracker(robot, max_age=3)
    ids = np.array([2, 5], dtype=np.int64)
    robot.neighbors.fn(TOPIC, "edge", 5)
    assert tracker.mask(ids).tolist() == [False, True]       # heard at 0: lately until 3
    robot.step_count = 3
    robot.neighbors.fn(TOPIC, "edge", 5)                     # again: lately until 6
    for step, marked in ((5, True), (6, True), (7, False)):
        robot.step_count = step
        assert tracker.mask(ids).tolist() == [False, marked], step
    robot.neighbors.fn(TOPIC, "edge", 2)                     # a new one, at once
    assert tracker.mask(ids).tolist() == [True, False]
