"""The real-time clock's transport-free parts: deadline accounting and delivery merging."""
import threading
import time

import numpy as np
import pytest

from runtime.platform.rtclock import PeriodClock, merge_ticks, quiet
from runtime.platform.wire import TickBatch


def test_on_time_steps_miss_nothing():
    c = PeriodClock(0.1, 100.0)
    for k in range(5):
        assert c.start_time() == pytest.approx(100.0 + 0.1 * k)
        assert c.finish(100.0 + 0.1 * k + 0.02) == 0
    assert (c.periods, c.steps, c.missed) == (5, 5, 0)


def test_a_late_step_misses_its_deadline_and_the_skipped_periods():
    c = PeriodClock(0.1, 0.0)
    assert c.finish(0.05) == 0  # period 0 on time
    assert c.finish(0.43) == 3  # period 1 ended at 0.43: late, periods 2 and 3 skipped
    assert c.k == 4 and c.start_time() == pytest.approx(0.4)  # period 4 starts late, now
    assert c.worst_late == pytest.approx(0.23)
    assert c.finish(0.45) == 0  # ... and can still meet its deadline (0.5)
    assert (c.periods, c.steps, c.missed) == (5, 3, 3)  # 5 periods: 3 steps done, 3 missed
    assert c.finish(0.61) == 1  # period 5 ended just after 0.6: one miss, no skip
    with pytest.raises(ValueError, match="period"):
        PeriodClock(0.0, 0.0)


def test_close_gives_the_deadline_missed_fields_of_a_late_step():
    c = PeriodClock(0.1, 0.0)
    assert c.close(0.05) is None                                  # period 0 on time
    late = c.close(0.43)                                          # period 1, 0.23 s late
    assert late == {"missed": 3, "total": 3, "periods": 4, "late": pytest.approx(0.23),
                    "period": 1}
    assert c.close(0.45) is None and c.missed == 3


def test_wait_returns_at_the_period_start_or_when_stopped():
    now = time.monotonic()
    c = PeriodClock(0.05, now)
    c.finish(now)                                                 # period 1 starts at now + 0.05
    assert c.wait() is False and time.monotonic() >= c.start_time()
    stop = threading.Event()
    c = PeriodClock(60.0, time.monotonic())
    c.finish(time.monotonic())                                    # period 1: a minute away
    threading.Timer(0.05, stop.set).start()
    t0 = time.monotonic()
    assert c.wait(stop) is True and time.monotonic() - t0 < 30.0  # woken by the stop
    assert PeriodClock(60.0, 0.0).wait(stop) is True              # already set, already due


def _tick(t, inbox, pose_x):
    ids = np.array([4, 7], np.int32)
    pose = np.array([[pose_x, 0, 0], [pose_x, 1, 0]], np.float32)
    nbr = [(np.array([7], np.int32), np.array([1.0], np.float32), np.array([0.5], np.float32)),
           (np.array([4], np.int32), np.array([1.0], np.float32), np.array([-2.6], np.float32))]
    return TickBatch(t, t * 0.1, ids, pose, nbr=nbr, inbox=inbox, dead=[t])


def test_merge_keeps_every_packet_and_the_latest_view():
    a = _tick(1, [[b"p7a"], [b"p4a"]], 0.0)
    b = _tick(2, [[], [b"p4b", b"p9b"]], 5.0)
    m = merge_ticks([a, b])
    assert m.inbox == [[b"p7a"], [b"p4a", b"p4b", b"p9b"]]
    assert m.pose[0, 0] == 5.0 and m.dead == [2] and m.t == 2
    assert [x.tolist() for x in m.nbr[1]] == [[4], [1.0], pytest.approx([-2.6])]
    assert merge_ticks([a]) is a
    q = quiet(b)
    assert q.inbox == [[], []] and q.pose[0, 0] == 5.0 and len(q.nbr_ids) == 2
    with pytest.raises(ValueError):
        merge_ticks([])
