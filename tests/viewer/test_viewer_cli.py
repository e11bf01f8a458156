"""Bad input to `smartswarm view`, `export` and `run --view`: one line, exit 2, nothing started."""
from __future__ import annotations

import socket

import pytest

from deploy.cli import main


@pytest.mark.parametrize("argv, field", [
    (["view"], "DIR"),
    (["view", "no/such/dir"], "DIR"),
    (["view", ".", "--port", "x"], "--port"),
    (["view", ".", "--port", "70000"], "--port"),
    (["export", "no/such/dir", "--mcap", "x.mcap"], "DIR"),
    (["run", "--inprocess", "--view"], "--view"),
    (["run", "--view-port", "9000"], "--view-port"),
    (["run", "--view", "--view-port", "-1"], "--view-port"),
])
def test_bad_flags(argv, field, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"error: {field}" in err[0]


def test_view_flags_of_a_recording(tmp_path, capsys):
    (tmp_path / "trajectory.csv").write_text("step,time,id,x,y,theta\n0,0.000,0,0.0,0.0,0.0\n")
    (tmp_path / "config.json").write_text("{}")
    for extra, field in ((["--time", "3"], "--time"), (["--screenshot", "x.png", "--size", "9"], "--size"),
                         (["--screenshot", "x.png", "--time", "-1"], "--time")):
        assert main(["view", str(tmp_path), *extra]) == 2
        assert f"error: {field}" in capsys.readouterr().err
    assert main(["export", str(tmp_path), "--mcap", str(tmp_path / "x.json")]) == 2
    assert "error: --mcap" in capsys.readouterr().err


def test_run_view_port_in_use(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["run", "--view", "--view-port", str(port), "--workers", "2", "--guides", "1"]) == 2
    assert f"--view-port: {port} is in use" in capsys.readouterr().err
