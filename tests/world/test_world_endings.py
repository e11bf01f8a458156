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
    w.parent = os.getppid() if parent is None else parent
    w.hosts_alive, w.control = _Empty(), _Empty()
    w.up, w.misses = set(w.core.hosts), {}
    w.view = ViewOut(w.tx, w.run, w.sealer)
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
    summary = _world(_Finishing, config, tmp_path, parent=-1).loop(1.0)
    assert summary["reason"] == "supervisor gone" and not summary["completed"]
    ok = _world(_Finishing, config, tmp_path / "ok").loop(1.0)
    assert ok["reason"] == "done" and ok["completed"] and ok["degraded"] is False
