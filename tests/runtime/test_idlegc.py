"""runtime.platform.idlegc: automatic collection off inside, CPython's schedule at the chosen
moments, paced to a share of the CPU."""
import gc
import time

import pytest

from runtime.platform import idlegc
from runtime.platform.idlegc import IdleGC, collect_due, paused


class _Cycle:
    def __init__(self) -> None:
        self.me = self


def test_no_collection_inside_until_collect_and_then_the_cycles_go():
    collected = []

    def cb(phase: str, info: dict) -> None:
        if phase == "start":
            collected.append(info["generation"])

    with IdleGC(freeze=False, budget=None) as idle:
        gc.collect()  # every generation's count from zero, whatever ran before
        gc.callbacks.append(cb)
        try:
            for _ in range(20000):  # far above the young threshold (700)
                _Cycle()
            assert collected == []  # the automatic collector stayed off
            assert idle.collect() == 0  # a young collection is due: it runs
            assert collected == [0]
            assert gc.get_count()[0] < gc.get_threshold()[0]
            assert idle.collect() == -1  # nothing allocated since: none due
        finally:
            gc.callbacks.remove(cb)
    assert gc.isenabled()


def test_older_generations_follow_cpython_thresholds():
    with IdleGC(freeze=False, budget=None) as idle:
        gc.collect()  # every generation's count from zero
        t1 = gc.get_threshold()[1]
        gens = []
        for _ in range(t1 + 2):
            for _ in range(1000):
                _Cycle()
            gens.append(idle.collect())
        # CPython collects the middle generation once more than threshold[1] young ones ran
        assert gens == [0] * (t1 + 1) + [1]
        assert idle.collections[0] + idle.collections[1] + idle.collections[2] == len(gens)


def test_exit_restores_a_disabled_collector_as_disabled():
    gc.disable()
    try:
        with IdleGC(freeze=False):
            assert not gc.isenabled()
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_unfreeze_on_exit_gives_the_frozen_objects_back_to_the_collector():
    """In-process runs freeze their set-up and unfreeze on exit: a test process running
    many swarms must not keep every earlier swarm out of the collector's reach."""
    gc.unfreeze()
    keep = [_Cycle() for _ in range(100)]
    with IdleGC(unfreeze=True):
        assert gc.get_freeze_count() >= len(keep)  # the set-up, out of every scan
    assert gc.get_freeze_count() == 0
    with IdleGC():  # the default (a process that exits after its loop) stays frozen
        frozen = gc.get_freeze_count()
    assert frozen >= len(keep) and gc.get_freeze_count() > 0  # not given back on exit
    gc.unfreeze()


@pytest.fixture
def pace(monkeypatch: pytest.MonkeyPatch) -> idlegc._Pace:
    """A fresh pace (no collection yet), so earlier tests' collections do not count."""
    p = idlegc._Pace()
    monkeypatch.setattr(idlegc, "_PACE", p)
    return p


def _young_due() -> None:
    for _ in range(2000):  # above the young threshold (700)
        _Cycle()


def test_a_paced_collection_waits_for_its_share_of_the_cpu(pace: idlegc._Pace):
    with IdleGC(freeze=False, budget=0.001) as idle:
        gc.collect()
        _young_due()
        assert idle.collect() == 0
        cost = pace.cost[0]
        assert cost > 0
        _young_due()
        assert idle.collect() == -1  # due, but less than cost / budget of CPU since
        end = pace.end[0]
        while time.process_time() - end < 2 * cost / 0.001:
            _Cycle()  # work, not sleep: the pace counts this process's CPU
        assert idle.collect() == 0
    assert collect_due(budget=None) in (-1, 0, 1, 2)  # unpaced: CPython's schedule


def test_a_generation_not_yet_allowed_gives_way_to_the_young_one(pace: idlegc._Pace):
    with IdleGC(freeze=False, budget=0.01) as idle:
        gc.collect()
        pace.end[1], pace.cost[1] = time.process_time(), 1e6  # a middle collection that took ages
        gens = []
        for _ in range(gc.get_threshold()[1] + 2):
            _young_due()
            pace.end[0] = pace.cost[0] = 0.0  # the young generation always allowed
            gens.append(idle.collect())
        assert gens == [0] * len(gens)  # the middle one was due at the end, and gave way
        assert gc.get_count()[1] > gc.get_threshold()[1]


def test_paused_turns_the_automatic_collector_off_and_back():
    assert gc.isenabled()
    with paused():
        assert not gc.isenabled()
        with paused():
            assert not gc.isenabled()
        assert not gc.isenabled()  # the inner block leaves it as it found it
    assert gc.isenabled()
