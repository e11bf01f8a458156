"""The live viewer against real processes: `smartswarm run --view` (the bridge in the
supervisor), a headless Chromium on its page, and `smartswarm view --router` attached to the
same running swarm; then Ctrl-C stops everything."""
from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import urllib.request

import pytest

from viewer_helpers import chromium_or_skip, open_page

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "integration"))
from integration_helpers import processes_mentioning, wait_for  # noqa: E402

pytestmark = pytest.mark.integration


def _lines(proc: subprocess.Popen) -> "queue.Queue[str]":
    q: "queue.Queue[str]" = queue.Queue()

    def pump() -> None:
        for line in proc.stdout:
            q.put(line)

    threading.Thread(target=pump, daemon=True).start()
    return q


def _wait_line(q: "queue.Queue[str]", prefix: str, timeout: float) -> str:
    seen = []
    try:
        while True:
            line = q.get(timeout=timeout)
            seen.append(line)
            if line.startswith(prefix):
                return line.strip()
    except queue.Empty:
        pytest.fail(f"no line starting {prefix!r} within {timeout} s; output: {''.join(seen)}")


def _stop(proc: subprocess.Popen, code: int) -> None:
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == code


def test_live_run_in_the_browser_and_attached(tmp_path):
    chromium_or_skip()
    from deploy.viewer.data import unpack_frame

    out = tmp_path / "run"
    # a goal too far to reach while the test looks: the run is still going when it is stopped
    # (the demo's goal, with 6 workers, is reached in under a minute of wall time)
    mission = tmp_path / "far.toml"
    mission.write_text('workers = 6\nguides = 4\nmax_time = 100000.0\n'
                       '[[stage]]\nshape = "clover"\ndistance = 1.2\ntargets = [[100.0, 0.0]]\n')
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    run = subprocess.Popen(
        [sys.executable, "-m", "deploy", "run", str(mission), "--view", "--view-port", "0",
         "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    attached = None
    try:
        q = _lines(run)
        head = _wait_line(q, "run ", 120)
        router = head.split(", router ")[1].split(",")[0]
        url = _wait_line(q, "viewer: ", 60).split()[1]
        with open_page(url, "window.viewer && window.viewer.ready && window.viewer.liveFrames > 0") as page:
            page.wait_for_function("viewer.robotsDrawn === 10", timeout=30_000)
            assert page.evaluate("viewer.meta.mode") == "live"
            step0 = page.evaluate("viewer.step")
            pos0 = page.evaluate("viewer.positions()")
            assert [r[0] for r in pos0] == list(range(10))
            # the robots stand still until the guides have allocated their targets
            page.wait_for_function(
                "p0 => viewer.positions().some((p, i) => Math.hypot(p[1] - p0[i][1], p[2] - p0[i][2]) > 0.01)",
                arg=pos0, timeout=120_000)
            assert page.evaluate("viewer.step") > step0
            # workers are coloured by the mode they report once they hold the CP
            page.wait_for_function("[0, 1, 2, 3, 4, 5].some(i => /^(loose|shape|rigid)/.test("
                                   "viewer.drawnAs(i).label))", timeout=60_000)
            from deploy.viewer.data import STATE_COLOURS

            drawn = [page.evaluate(f"viewer.drawnAs({i})") for i in range(6)]
            assert all(d["colour"] == STATE_COLOURS[d["label"]] for d in drawn if d["label"])
            # a guide's state comes from its host's robot/<id>/state queryable
            page.evaluate("viewer.fit()")
            # the guide moves on screen while the run goes (many simulated seconds per wall
            # second), so a click can land where it was a moment ago: click it where it is
            # drawn now, again, until its panel opens
            clicks = []
            for _ in range(10):
                x, y = page.evaluate("viewer.screenOf(7)")
                page.mouse.click(x, y)
                clicks.append(f"{x:.0f},{y:.0f}")
                try:
                    page.wait_for_function("viewer.robotState && viewer.robotState.id === 7",
                                           timeout=10_000)
                    break
                except Exception:
                    continue
            else:
                pytest.fail(f"clicked robot 7 at {' '.join(clicks)} px (drawn at "
                            f"{page.evaluate('viewer.screenOf(7)')}); the panel says: "
                            f"{page.inner_text('#robot-head')!r}; the run "
                            f"{'is going' if run.poll() is None else 'ended'}")
            st = page.evaluate("viewer.robotState")
            assert st["role"] == "guide" and st["source"].endswith("/robot/7/state")
            assert "stigmergy" in st and "swarms" in st and st["status"]["state"]
            assert '"stigmergy"' in page.inner_text("#robot-state")
            assert page.evaluate("viewer.meta.progress.rsps") > 0
            assert page.evaluate("viewer.meta.figures.state_seconds.task_allocation") > 0
            assert "task allocation (s)" in page.inner_text("#figures")
            page.screenshot(path=str(tmp_path / "live.png"))
            assert (tmp_path / "live.png").stat().st_size > 10_000
        # a second viewer attached to the running swarm through its router
        attached = subprocess.Popen(
            [sys.executable, "-m", "deploy", "view", "--router", router, "--port", "0"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        url2 = _wait_line(_lines(attached), "viewer: ", 60).split()[1]
        meta = wait_for(lambda: (m := json.load(urllib.request.urlopen(url2 + "api/meta")))["ids"] and m,
                        60, "the attached viewer's first frame")
        assert meta["roles"] == ["worker"] * 6 + ["guide"] * 4  # from the robots' snapshots
        frame = _first_ws_frame(url2)
        step, _time, ids, pose, codes = unpack_frame(frame)
        assert ids.tolist() == list(range(10)) and pose.shape == (10, 3) and step > 0
        assert codes[6:].min() > 0  # the guides' states are known (seeded, then from acts)
        assert codes[:6].max() > 0  # and the workers' modes
        _stop(attached, 0)
        _stop(run, 130)
    finally:
        for proc in (attached, run):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    assert json.loads((out / "summary.json").read_text())["reason"] == "interrupted"
    wait_for(lambda: processes_mentioning(str(out)) == [], 10, "every child to exit")


def _first_ws_frame(url: str) -> bytes:
    import asyncio

    import aiohttp

    async def get() -> bytes:
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(url.replace("http", "ws") + "ws") as ws:
                async for msg in ws:
                    if msg.type == aiohttp.WSMsgType.BINARY:
                        return msg.data
        raise AssertionError("the WebSocket closed before a frame")

    return asyncio.run(asyncio.wait_for(get(), 60))
