"""`smartswarm reproduce`: a recorded lockstep run rerun with this code, trajectories compared."""
import json

import pytest

from deploy.cli import main as cli_main
from deploy.experiments.reproduce import reproduce
from deploy.experiments.runner import run_mission


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A short square-6 run (4 workers, 2 guides), recorded in-process."""
    out = tmp_path_factory.mktemp("rec") / "square"
    out.mkdir()
    run_mission({"mission": "square-6", "seed": 3, "max_time": 30.0}, out)
    return out


def test_a_recorded_run_reproduces_whole_and_in_part(recorded):
    whole = reproduce(recorded)
    rows = sum(1 for _ in open(recorded / "trajectory.csv")) - 1
    assert whole.identical and whole.rows == rows and whole.time == pytest.approx(30.0, abs=0.2)
    part = reproduce(recorded, until=10.0)
    assert part.identical and 0 < part.rows < rows and part.time < 10.0
    assert whole.code == whole.recorded_code  # the same checkout recorded it


def test_a_changed_row_is_found_and_named(recorded, tmp_path, capsys):
    copy = tmp_path / "copy"
    copy.mkdir()
    for f in ("config.json", "summary.json"):
        (copy / f).write_text((recorded / f).read_text())
    lines = (recorded / "trajectory.csv").read_text().splitlines(keepends=True)
    k = len(lines) // 2
    step, time, rid, x, rest = lines[k].split(",", 4)
    lines[k] = ",".join([step, time, rid, f"{float(x) + 1e-6:.6f}", rest])
    (copy / "trajectory.csv").write_text("".join(lines))
    r = reproduce(copy)
    assert not r.identical and r.row == k and r.rows == k - 1
    assert r.recorded == lines[k].rstrip("\n") and r.now != r.recorded
    # the command: exit 1, the row printed; the untouched recording beside it still passes
    assert cli_main(["reproduce", str(recorded), str(copy), "--until", "40"]) == 1
    out = capsys.readouterr()
    assert "[1/2] square: identical" in out.out and f"DIFFERS at row {k}" in out.out
    assert "1 of 2 run(s) identical" in out.err


def test_bad_input_is_one_line_naming_the_field(recorded, tmp_path, capsys):
    assert cli_main(["reproduce", str(tmp_path)]) == 2
    assert "neither a run's out dir" in capsys.readouterr().err
    assert cli_main(["reproduce", str(recorded), "--until", "0"]) == 2
    assert "--until: 0; accepted: seconds > 0" in capsys.readouterr().err
    assert cli_main(["reproduce", str(recorded), "--only", "seed"]) == 2
    assert "--only: expected FIELD=V1,V2,..., got 'seed'" in capsys.readouterr().err
    rt = tmp_path / "rt"
    rt.mkdir()
    cfg = json.loads((recorded / "config.json").read_text())
    (rt / "config.json").write_text(json.dumps({**cfg, "clock": "realtime"}))
    (rt / "trajectory.csv").write_text("step,time,id,x,y,theta\n")
    assert cli_main(["reproduce", str(rt)]) == 2
    assert "only lockstep runs are reproducible" in capsys.readouterr().err


def test_a_sweep_dir_gives_its_finished_runs_filtered_by_parameter(recorded, tmp_path, capsys):
    import shutil

    for name, seed in (("a", 3), ("b", 4)):
        run = tmp_path / "sweep" / "runs" / name
        shutil.copytree(recorded, run)
        (run / "run.json").write_text(json.dumps({"name": name, "params": {"mission": "square-6",
                                                                          "seed": seed}}))
    assert cli_main(["reproduce", str(tmp_path / "sweep"), "--only", "seed=3", "--until", "5"]) == 0
    out = capsys.readouterr()
    assert "[1/1] a: identical" in out.out and "1 of 1 run(s) identical" in out.err
    assert cli_main(["reproduce", str(tmp_path / "sweep"), "--only", "mission=none"]) == 2
    assert "no run matches" in capsys.readouterr().err
