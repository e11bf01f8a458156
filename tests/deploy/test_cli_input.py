"""`smartswarm run` / `tap` reject bad input with one line and exit code 2, starting nothing."""
import os
import subprocess
import sys

import pytest

from deploy.cli import main
from deploy.cmd_tap import render


@pytest.mark.parametrize("argv,field", [
    (["--shape", "square"], "--shape"),
    (["--workers", "-3"], "--workers"),
    (["--guides", "two"], "--guides"),
    (["--loss", "1.5"], "--loss"),
    (["--max-time", "0"], "--max-time"),
    (["--pack", "0"], "--pack"),
    (["--robot", "tank"], "--robot"),
    (["--script", "no.such.module:Cls"], "script"),
    (["--script", "agents.examples.aggregate:Nope"], "script"),
    (["no-such-mission"], "mission"),
])
def test_bad_run_input(argv, field, capsys, tmp_path):
    out = tmp_path / "out"
    assert main(["run", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0], err
    assert not out.exists()  # nothing started, nothing written


def test_malformed_mission_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("workers = [\n")
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0]


def test_console_script_exit_code(tmp_path):
    """The real command, as a user runs it."""
    p = subprocess.run([sys.executable, "-m", "deploy", "run", "--shape", "hexagon"],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "--shape" in p.stderr
    assert not os.path.exists(tmp_path / "runs")


def test_bad_tap_input(capsys):
    assert main(["tap", "--count", "-1"]) == 2
    assert "--count" in capsys.readouterr().err


def test_tap_render_shows_arrays_as_sizes():
    import msgpack

    line = render("smartswarm/r1/tick", msgpack.packb({"v": 1, "ids": b"\x00" * 8, "dead": list(range(20))}))
    assert line.startswith("smartswarm/r1/tick: ") and "<8 B>" in line and "12 more" in line
    assert "not msgpack" in render("k", b"\xc1")



def _one_line_error(capsys, field: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0], err
    return err[0]


def test_out_on_a_file_is_a_one_line_error(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("not a directory")
    assert main(["run", "--out", str(f)]) == 2
    _one_line_error(capsys, "--out")
    assert main(["run", "--out", str(f / "below")]) == 2  # a file on the way
    _one_line_error(capsys, "--out")
    assert f.read_text() == "not a directory"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere")
def test_out_unwritable_is_a_one_line_error(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert main(["run", "--out", str(ro / "run")]) == 2
        _one_line_error(capsys, "--out")
    finally:
        ro.chmod(0o700)


def test_out_unwritable_as_root_too(tmp_path, capsys):
    """Root can write anywhere but not below a path that is not a directory: /proc files."""
    assert main(["run", "--out", "/proc/self/status/run"]) == 2
    _one_line_error(capsys, "--out")


@pytest.mark.parametrize("endpoint", ["notanendpoint", "tcp/", "tcp/127.0.0.1", "tcp/h:99999",
                                      "carrier-pigeon/coop:1"])
def test_bad_router_is_a_one_line_error(endpoint, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", "--router", endpoint, "--out", str(out)]) == 2
    line = _one_line_error(capsys, "--router")
    assert "accepted" in line and ".rs" not in line
    assert not out.exists()


def test_missing_or_bad_zenoh_config_is_a_one_line_error(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", "--zenoh-config", str(tmp_path / "none.json5"), "--out", str(out)]) == 2
    _one_line_error(capsys, "--zenoh-config")
    bad = tmp_path / "bad.json5"
    bad.write_text("{mode: ")
    assert main(["run", "--zenoh-config", str(bad), "--out", str(out)]) == 2
    _one_line_error(capsys, "--zenoh-config")
    assert not out.exists()


def test_good_router_and_zenoh_config_pass_the_checks(tmp_path):
    import argparse

    from deploy.cmd_run import check_outputs

    good = tmp_path / "ok.json5"
    good.write_text('{mode: "client"}')
    for router in ("tcp/127.0.0.1:7447", "udp/[::1]:7447", "tcp/robot-3.local:7447"):
        check_outputs(argparse.Namespace(out=str(tmp_path / "o"), router=router,
                                         zenoh_config=str(good)))


def test_progress_line_survives_any_progress_message():
    from deploy.cmd_run import progress_line

    assert "nan" in progress_line({"time": "abc", "robots": None, "rsps": [], "states": 3})
    assert "shaping 4" in progress_line({"time": 1.0, "robots": 5, "rsps": 2.0,
                                         "states": {"shaping": 4, 7: 1}})


def test_exit_codes():
    from deploy.cmd_run import exit_code

    assert exit_code({"completed": True, "reason": "done", "degraded": False}) == 0
    assert exit_code({"completed": False, "reason": "timeout"}) == 1
    assert exit_code({"completed": True, "reason": "done", "degraded": True}) == 3
    assert exit_code({"completed": False, "reason": "world killed (signal 9)"}) == 4
    assert exit_code({"completed": False, "reason": "world crashed: ValueError: x"}) == 4
    assert exit_code({"completed": False, "reason": "supervisor gone"}) == 4
    assert exit_code({"completed": False, "reason": "interrupted"}) == 130


def test_faults_lists_cases_and_rejects_bad_ones(capsys, tmp_path):
    from deploy.cmd_faults import CASES, table

    assert main(["faults", "--list"]) == 0
    listed = capsys.readouterr().out
    assert all(c.name in listed for c in CASES) and len(CASES) >= 13
    assert main(["faults", "--case", "nope", "--out", str(tmp_path / "f")]) == 2
    _one_line_error(capsys, "--case")
    assert main(["faults", "--limit", "-1", "--out", str(tmp_path / "f")]) == 2
    _one_line_error(capsys, "--limit")
    assert main(["faults", "--mission", "no-such", "--out", str(tmp_path / "f")]) == 2
    _one_line_error(capsys, "mission")
    assert not (tmp_path / "f").exists()
    md = table([{"case": "kill-world", "reason": "world killed (signal 9)", "completed": False,
                 "distortion": 1.234, "wall_s": 3.0, "exit": 4}])
    assert "| kill-world | world killed (signal 9) | False | - | - | - | 1.23 | 3.00 | 4 |" in md


@pytest.mark.parametrize("argv", [["deploy", "bench", "--list"],
                                  ["bench.formed", "4", "1", "--max-time", "0.5"]])
def test_output_into_a_closed_pipe_ends_quietly(argv):
    r, w = os.pipe()
    os.close(r)  # nobody reads: every write fails, as after `| head` has exited
    try:
        p = subprocess.run([sys.executable, "-m", *argv], stdout=w,
                           stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(w)
    assert p.returncode == 141 and p.stderr == ""
