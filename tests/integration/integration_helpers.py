"""Helpers for the integration tests: real router, world and robot processes (not a conftest: names must not clash with other folders)."""
import os
import time

import numpy as np
import pytest

PROBE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "probe.py")


def cmdline(pid: int) -> list[str]:
    """The arguments of process ``pid`` (empty if it is gone)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().decode(errors="replace").split("\0")
    except OSError:
        return []


def processes_mentioning(marker: str) -> list[int]:
    """PIDs whose command line contains ``marker`` (a run's unique out dir), from /proc."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        if marker in " ".join(cmdline(int(entry))):
            found.append(int(entry))
    return found


def wait_for(cond, timeout: float, what: str, every: float = 0.1):
    """Poll ``cond()`` until truthy or ``timeout`` s pass (then fail naming ``what``)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = cond()
        if got:
            return got
        time.sleep(every)
    pytest.fail(f"timed out after {timeout} s waiting for {what}")


def probe_config(n=12, seed=3, max_time=30.0, rng_range=1.0):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-1.5, 1.5, (n, 2))
    robots = [{"id": i, "role": "worker", "script": PROBE, "localization": False,
               "x": float(x), "y": float(y), "theta": float(rng.uniform(-3, 3))}
              for i, (x, y) in enumerate(xy)]
    return {"seed": seed, "max_time": max_time, "robots": robots,
            "world": {"model": "khepera", "range": rng_range, "record_every": 1}}
