"""The world's loop says why it ended: a crash names its exception (and still writes
summary.json), a world whose supervisor is gone says so; nothing reads "interrupted" but a
signal or a stop."""
import json
import os
import threading

import pytest

from runtime.platform import auth
from world.core import WorldCore
from world.recording import Recorder
from runtime.platform.supervised import Supervisor
from world.viewout import ViewOut
from world.world import WorldProcess


class _Tx:
    def __init__(self):
        self.sent = []

    def put(self, key, payload):
        self.sent.append(key)

    def offer(self, key):
        return self  # a viewer's publisher nobody subscribes to

    def wanted(self):
        return False


class _Empty:
    def recv(self, timeout=None):
        return None


def _world(cls, cfg, out, parent=None):
    from world.config import resolve

    cfg = resolve(cfg)
    w = cls.__new__(cls)  # the loop without zenoh: every host already up
    w.cfg, w.run, w.tx, w.stopping = cfg, cfg["run"], _Tx(), threading.Event()
    w.deadline, w.misses_lost = 1.0, 5
    w.sealer, w.rejects, w.host_rejects = auth.Sealer(bytes(32)), auth.Rejects("world"), {}
    w.core = WorldCore(cfg, Recorder(str(out), cfg))
    w.stop_reason = "interrupted"
    w.supervisor = Supervisor() if parent is None else parent
    w.hosts_alive, w.control = _Empty(), _Empty()
    w.up, w.misses = set(w.core.hosts), {}
    w.view = ViewOut(w.tx, w.run, w.sealer)
    w.out_dir = str(out)
    w.session(None)
    return w


class _Crashing(WorldProcess):
    def run_clock(self, t0):
        raise ValueError("boom at step 3")


class _Finishing(WorldProcess):
    def run_clock(self, t0):
        return True, "done"


def test_a_crash_is_named_and_still_writes_the_summary(config, tmp_path):
    w = _world(_Crashing, config, tmp_path)
    with pytest.raises(ValueError):
        w.loop(1.0)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["reason"] == "world crashed: ValueError: boom at step 3"
    assert not summary["completed"] and summary["rejected"] == {}
    assert w.tx.sent[-2].endswith("/tick")  # the hosts got their stop tick


def test_a_world_whose_supervisor_is_gone_says_so(config, tmp_path):
    reparented = Supervisor()
    reparented.pid = -1                      # as if the parent had changed
    summary = _world(_Finishing, config, tmp_path, parent=reparented).loop(1.0)
    assert summary["reason"] == "supervisor gone" and not summary["completed"]
    ok = _world(_Finishing, config, tmp_path / "ok").loop(1.0)
    assert ok["reason"] == "done" and ok["completed"] and ok["degraded"] is False


def test_the_supervisors_pipe_ending_means_gone_before_any_reparenting(config, tmp_path):
    r, w = os.pipe()
    try:
        sup = Supervisor(r)
        assert not sup.gone()                # the write end is open: the supervisor lives
        ok = _world(_Finishing, config, tmp_path / "ok", parent=sup).loop(1.0)
        assert ok["reason"] == "done" and ok["completed"]
        os.close(w)                          # what a dying supervisor's kernel does
        w = None
        assert sup.gone() and os.getppid() == sup.pid
        summary = _world(_Finishing, config, tmp_path / "gone", parent=sup).loop(1.0)
        assert summary["reason"] == "supervisor gone" and not summary["completed"]
    finally:
        os.close(r)
        if w is not None:
            os.close(w)


class _AllLost(WorldProcess):
    def run_clock(self, t0):
        return False, "lost robots"


def test_a_world_that_lost_every_robot_waits_for_the_supervisors_pipe(config, tmp_path,
                                                                      monkeypatch):
    import world.world as ww

    monkeypatch.setattr(ww, "GONE_WAIT", 0.5)
    r, w = os.pipe()
    try:
        # the supervisor alive: after the wait, the ending is the robots'
        alive = _world(_AllLost, config, tmp_path / "alive", parent=Supervisor(r)).loop(1.0)
        assert alive["reason"] == "lost robots"
        # its descriptors released a moment after the robots vanished (the kernel's order)
        timer = threading.Timer(0.1, os.close, (w,))
        timer.start()
        gone = _world(_AllLost, config, tmp_path / "gone", parent=Supervisor(r)).loop(1.0)
        timer.join()
        w = None
        assert gone["reason"] == "supervisor gone" and not gone["completed"]
    finally:
        os.close(r)
        if w is not None:
            os.close(w)


def test_a_bad_parent_fd_is_one_line(config, tmp_path, capsys, monkeypatch):
    from world.world import main

    monkeypatch.setenv(auth.ENV, auth.new_key())
    path = tmp_path / "config.json"
    path.write_text(json.dumps(config))
    with open(tmp_path / "file", "w") as f:
        for fd, what in ((987, "is not an open descriptor"), (f.fileno(), "is not a pipe")):
            assert main(["--config", str(path), "--parent-fd", str(fd)]) == 2
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and err[0].startswith("world: error: --parent-fd: ") \
                and what in err[0]


def test_a_world_without_every_share_writes_no_checkpoint_and_says_why(make_config, tmp_path,
                                                                      capsys):
    """The world's checkpoint step (world.checkpoint, a run of processes): a host lost, or a
    share not in the out dir (a host on another machine), leaves the checkpoint before in
    place and the world's log says why; the physics still goes round (the run stays the
    in-process one)."""
    from world import checkpoint

    cfg = {**make_config(n=4, checkpoint_every=1.0), "hosts": [
        {"name": "h0", "robots": [0, 1]}, {"name": "h1", "robots": [2, 3]}]}
    w = _world(WorldProcess, cfg, tmp_path / "run")
    w.core.t = 10
    before = w.core.physics
    w.checkpoint()
    assert "world: no checkpoint at step 10: host h0's share" in capsys.readouterr().err
    assert not (tmp_path / "run" / checkpoint.FILE).exists() and w.core.physics is not before
    w.core.mark_lost("h1", "test")
    w.checkpoint()
    assert "world: no checkpoint at step 10: host h1 was lost" in capsys.readouterr().err

