"""Helpers for the robot tests: `smartswarm` processes with logs, waited on by condition.

Not a conftest (names must not clash with other folders). Every process is started in its own
session with its output in ``<dir>/<name>.log``; :meth:`Procs.close` interrupts what is left
(SIGINT, then SIGKILL) and reaps it, so no test leaves a child behind.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
SQUARE6 = os.path.join(REPO, "agents", "missions", "square-6.toml")
SQUARE6_QUICK = os.path.join(HERE, "square6-quick.toml")


sys.path.insert(0, os.path.join(os.path.dirname(HERE), "integration"))
from runtime.platform import auth  # noqa: E402
from integration_helpers import wait_for  # noqa: E402  (one poll-until helper for every test)


class Procs:
    """Named child processes of one test."""

    def __init__(self, logdir: str, prefix: list[str] | None = None) -> None:
        self.dir = logdir
        os.makedirs(logdir, exist_ok=True)
        self.prefix = prefix or []  # e.g. ["ip", "netns", "exec", "ns1"]
        self.procs: dict[str, subprocess.Popen] = {}
        # the lab's secret, shared by every process of the test: robots seal their acts with
        # it and the bridge checks them (docs/security.md)
        self.key = auth.new_key()

    def smartswarm(self, name: str, *args: str, prefix: list[str] | None = None) -> subprocess.Popen:
        """Start ``python -m deploy.cli ARGS`` (this checkout first on the path)."""
        argv = [*(self.prefix if prefix is None else prefix), sys.executable, "-m", "deploy.cli",
                *args]
        return self.spawn(name, argv)

    def spawn(self, name: str, argv: list[str]) -> subprocess.Popen:
        env = dict(os.environ, PYTHONUNBUFFERED="1", **{auth.ENV: self.key},
                   PYTHONPATH=REPO + os.pathsep + os.environ.get("PYTHONPATH", ""))
        with open(self.log_path(name), "wb") as log:
            p = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log,
                                 stderr=subprocess.STDOUT, env=env, cwd=REPO,
                                 start_new_session=True)
        self.procs[name] = p
        return p

    def log_path(self, name: str) -> str:
        return os.path.join(self.dir, f"{name}.log")

    def log(self, name: str) -> str:
        try:
            with open(self.log_path(name), errors="replace") as f:
                return f.read()
        except OSError:
            return ""

    def wait_log(self, name: str, text: str, timeout: float) -> None:
        def seen() -> bool:
            if text in self.log(name):
                return True
            p = self.procs[name]
            if p.poll() is not None:
                pytest.fail(f"{name} exited ({p.returncode}) before printing {text!r}:\n"
                            + self.log(name)[-3000:])
            return False

        wait_for(seen, timeout, f"{name} to print {text!r}", every=0.2)

    def wait_exit(self, name: str, timeout: float) -> int:
        try:
            return self.procs[name].wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{name} still running after {timeout} s:\n" + self.log(name)[-3000:])

    def interrupt(self, name: str) -> None:
        p = self.procs[name]
        if p.poll() is None:
            p.send_signal(signal.SIGINT)

    def tails(self, n: int = 1500) -> str:
        return "\n".join(f"== {k}\n{self.log(k)[-n:]}" for k in self.procs)

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        end = time.monotonic() + 15.0
        for p in self.procs.values():
            try:
                p.wait(timeout=max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for p in self.procs.values():
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(timeout=10)


def summary(out_dir: str) -> dict:
    with open(os.path.join(out_dir, "summary.json")) as f:
        return json.load(f)


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_swarm(procs: Procs, mission: str, router: str, out: str, *, fake_args: list[str] = (),
                robot_args: list[str] = (), ids=range(6)) -> None:
    """Fake robots (one process), the bridge world and one `smartswarm robot` per robot, all
    on ``router`` (which must be up)."""
    procs.smartswarm("fake", "fake-robot", "--mission", mission, "--connect", router, *fake_args)
    procs.smartswarm("world", "world", "--bridge", "--mission", mission, "--router", router,
                     "--out", out, "--quiet")
    for i in ids:
        procs.smartswarm(f"robot{i}", "robot", "--id", str(i), "--mission", mission,
                         "--router", router, *robot_args)
