"""`smartswarm bench realtime-capacity`: the bisection (fake probes), the record, the flags."""
import pytest

from bench import capacity
from deploy.cli import main


def fake_probe(limit: int, calls: list[int]):
    """Misses 0.5 % of its deadlines up to ``limit`` robots, 5 % above."""
    def probe(n: int) -> dict:
        calls.append(n)
        return {"robots": n, "status": "ok", "missed_deadline_pct": 0.5 if n <= limit else 5.0}
    return probe


@pytest.mark.parametrize("limit", [50, 51, 137, 299, 300])
def test_bisection_finds_the_largest_passing_n(limit):
    calls: list[int] = []
    res = capacity.bisect(fake_probe(limit, calls), 50, 400, 1.0, resolution=1)
    assert res["capacity"] == limit and res["first_failing"] == limit + 1
    assert res["bound"] == "within"
    assert len(calls) <= 2 + 9  # both bounds, then log2(350) halvings
    assert len(set(calls)) == len(calls)  # no N probed twice


def test_bisection_stops_at_its_resolution():
    calls: list[int] = []
    res = capacity.bisect(fake_probe(137, calls), 50, 400, 1.0, resolution=20)
    assert res["capacity"] <= 137 < res["first_failing"]
    assert res["first_failing"] - res["capacity"] <= 20
    assert len(calls) < 2 + 9


def test_bisection_bounds():
    below = capacity.bisect(fake_probe(10, []), 50, 400, 1.0)
    assert below["capacity"] is None and below["bound"] == "below" and len(below["trials"]) == 1
    above = capacity.bisect(fake_probe(1000, []), 50, 400, 1.0)
    assert above["capacity"] == 400 and above["bound"] == "above" and len(above["trials"]) == 2
    with pytest.raises(ValueError, match="range"):
        capacity.bisect(fake_probe(1, []), 5, 3, 1.0)


def test_a_probe_fails_on_its_threshold_and_on_errors():
    assert capacity.passed({"status": "ok", "missed_deadline_pct": 0.99}, 1.0)
    assert not capacity.passed({"status": "ok", "missed_deadline_pct": 1.0}, 1.0)
    assert not capacity.passed({"status": "error", "missed_deadline_pct": 0.0}, 1.0)
    assert not capacity.passed({"status": "ok", "missed_deadline_pct": None}, 1.0)


def test_floor_and_record():
    assert capacity.floor_robots(2) == pytest.approx(222.2, abs=0.1)  # 2 cores, 0.45 ms x 2 at 10 Hz
    rec = {"robots": 100, "status": "ok", "missed_deadline_pct": 0.2,
           "breakdown": {"cpu_ms_per_step": {"host_main": 60.0, "host_zenoh": 20.0,
                                             "world_main": 10.0, "supervisor_zenoh": 10.0,
                                             "supervisor_other": 50.0},
                         "cpu_cores_busy": 1.0}}
    rec.update(capacity.cpu_figures(rec))
    assert rec["cpu_ms_per_robot_period"] == pytest.approx(1.0)  # the bench's sampling left out
    assert rec["transport_share"] == pytest.approx(0.3)
    assert rec["zenoh_cpu_ms_per_robot_period"] == pytest.approx(0.3)
    res = capacity.bisect(lambda n: {**rec, "robots": n, "missed_deadline_pct": 0.2 if n <= 100 else 3},
                          50, 200, 1.0, resolution=60)
    out = capacity.capacity_record(res, lo=50, hi=200, duration=60.0, threshold_pct=1.0,
                                   resolution=60, floor_ms=0.45, cores=2, started=0.0)
    assert out["capacity"] == res["capacity"] and out["floor_robots"] == pytest.approx(222.2)
    assert out["ratio_to_floor"] == pytest.approx(res["capacity"] / 222.22, abs=1e-3)
    assert [t["passed"] for t in out["trials"]] == [ok for _, ok, _ in res["trials"]]
    assert any("measured / floor" in line for line in capacity.summary_lines(out))


@pytest.mark.parametrize("argv,field", [
    (["realtime-capacity", "--range", "5:3"], "--range"),
    (["realtime-capacity", "--range", "50"], "--range"),
    (["realtime-capacity", "--duration", "0"], "--duration"),
    (["realtime-capacity", "--threshold", "-1"], "--threshold"),
    (["realtime-capacity", "--resolution", "0"], "--resolution"),
    (["realtime-capacity", "--floor-ms", "x"], "--floor-ms"),
    (["realtime-capacity", "--pack", "4"], "--pack"),
    (["realtime-capacity", "main"], "SCENARIO"),
    (["main", "--duration", "10"], "--duration"),
    (["main", "--routers", "0"], "--routers"),
])
def test_bad_capacity_flags_are_one_line_errors(argv, field, capsys):
    assert main(["bench", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and "accepted" in err[0], err


def test_an_interrupted_probe_stops_the_bisection(monkeypatch):
    from bench import suite

    def fake_run(sc, periods, pack, log):
        assert sc.robots == 7 and periods == 50 and pack == 1  # the realtime-300 workload, N = 7
        return {"robots": 7, "status": "error", "reason": "interrupted",
                "missed_deadline_pct": 0.0, "breakdown": {}}

    monkeypatch.setattr(suite, "run_realtime", fake_run)
    with pytest.raises(KeyboardInterrupt):
        capacity.bisect(capacity.realtime_probe(5.0), 7, 9, 1.0)
