"""runtime.platform.signals: a SIGSTOP/SIGCONT pause is not a SIGINT/SIGTERM; a real SIGTERM still is.

A real child process (the watch thread and masked signals, as in a host or the world) is
paused, resumed, and must keep ticking; then SIGTERM must reach its ``on_signal``.
"""
import os
import signal
import subprocess
import sys
import time

import pytest

CHILD = r"""
import sys, threading
from runtime.platform import signals
signals.block()
got = threading.Event()
def on_signal():
    print("SIGNAL", flush=True)
    got.set()
watch = signals.SignalWatch(on_signal, tick=lambda: print("tick", flush=True), poll=0.05)
watch.start()
print("ready", flush=True)
got.wait(120)
watch.stop()
"""


def _state(pid: int) -> str:
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0]


def _wait(cond, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.01)


def _line(proc: subprocess.Popen) -> str:
    line = proc.stdout.readline()
    assert line, "the child exited"
    return line.strip()


@pytest.mark.parametrize("pause", [0.2, 1.0])
def test_pause_is_not_a_signal_sigterm_is(pause):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen([sys.executable, "-c", CHILD], stdout=subprocess.PIPE, text=True,
                            env=env)
    try:
        while _line(proc) != "ready":
            pass
        proc.send_signal(signal.SIGSTOP)
        _wait(lambda: _state(proc.pid) == "T", 30, "the child to stop")
        time.sleep(pause)  # the length of the pause is the test's input, not a wait for a result
        proc.send_signal(signal.SIGCONT)
        _wait(lambda: _state(proc.pid) != "T", 30, "the child to resume")
        # Twenty ticks after the resume (one each 0.05 s): a pause taken as a signal would
        # have ended it within the first one.
        lines = [_line(proc) for _ in range(20)]
        assert "SIGNAL" not in lines and proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        while (line := _line(proc)) == "tick":
            pass
        assert line == "SIGNAL"
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
