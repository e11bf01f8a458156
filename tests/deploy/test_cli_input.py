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

