"""What the live viewer costs a lockstep run: ``python -m bench.viewer [--reps R] [MISSION ...]``.

Runs each mission (``NAME:WORKERS:GUIDES:MAX_TIME``) as ``smartswarm run`` processes in three
modes, interleaved R times: ``plain`` (no viewer), ``view`` (``--view``, the bridge subscribed
but no browser) and ``browser`` (``--view`` with a headless Chromium on the page, receiving
the live frames). Steps/s is the summary's steps over its wall seconds (the stepping, without
start-up). Prints one line per run and the median per mode.

``--render N`` instead measures the page: a synthetic recording of N robots (200 frames of
random motion) opened in headless Chromium, milliseconds per drawn frame (``viewer.seekFrame``
draws synchronously), without and with the radio links.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading

DEFAULT = ["demo:30:4:100", "clover-1000:1000:32:10"]
MODES = ("plain", "view", "browser")


def one(mission: str, mode: str, out: str) -> float:
    name, workers, guides, max_time = mission.split(":")
    argv = [sys.executable, "-m", "deploy", "run", name, "--workers", workers, "--guides", guides,
            "--max-time", max_time, "--out", out, "--quiet"]
    if mode != "plain":
        argv += ["--view", "--view-port", "0"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    browser: list = []
    frames: list[int] = []
    done = threading.Event()
    for line in proc.stdout:  # type: ignore[union-attr]
        if mode == "browser" and line.startswith("viewer: "):
            t = threading.Thread(target=_watch, args=(line.split()[1], done, frames, browser))
            t.start()
            browser.append(t)
        if line.startswith("summary:"):
            break
    proc.wait()
    done.set()
    for t in browser:
        if isinstance(t, threading.Thread):
            t.join()
    with open(os.path.join(out, "summary.json")) as f:
        s = json.load(f)
    sps = s["steps"] / s["wall_seconds"]
    extra = f"  frames in the browser {frames[0]}" if frames else ""
    print(f"{mission:24s} {mode:8s} {s['robots']:5d} robots {s['steps']:5d} steps "
          f"{s['wall_seconds']:7.2f} s  {sps:7.1f} steps/s{extra}", flush=True)
    return sps


def _watch(url: str, done: threading.Event, frames: list[int], out: list) -> None:
    """A headless Chromium on the viewer until the run ends; the frames it drew."""
    from playwright.sync_api import sync_playwright

    from deploy.viewer.browser import launch

    with sync_playwright() as p:
        b = launch(p)
        try:
            page = b.new_page(viewport={"width": 1200, "height": 800})
            page.goto(url)
            n = 0
            while not done.wait(0.5):
                try:
                    n = page.evaluate("window.viewer ? viewer.liveFrames : 0")
                except Exception:  # the server went away with the run
                    break
            frames.append(n)
        finally:
            b.close()


def render_cost(n: int, frames: int = 200) -> None:
    """Milliseconds per drawn frame of an ``n``-robot synthetic recording in Chromium."""
    import numpy as np
    from playwright.sync_api import sync_playwright

    from deploy.viewer.browser import launch
    from deploy.viewer.data import RecordingView
    from deploy.viewer.server import ViewerServer
    from world.recording import Recorder

    rng = np.random.default_rng(1)
    with tempfile.TemporaryDirectory(prefix="smartswarm-bench-") as tmp:
        side = np.sqrt(n) * 0.4
        robots = [{"id": i, "role": "guide" if i < n // 32 else "worker"} for i in range(n)]
        rec = Recorder(tmp, {"robots": robots, "world": {"radius": 0.0704, "range": 4.0}})
        xy = rng.uniform(-side / 2, side / 2, (n, 2))
        ids = np.arange(n)
        for f in range(frames):
            xy += rng.normal(0, 0.02, (n, 2))
            rec.trajectory(f * 10, f * 1.0, ids, xy, rng.uniform(-3, 3, n))
        rec.events([{"step": 0, "time": 0.0, "robot": i, "kind": "status", "state": "shaping"}
                     for i in range(n // 32)])
        rec.close()
        server = ViewerServer(RecordingView(tmp), 0)
        url = server.start()
        try:
            with sync_playwright() as p:
                b = launch(p)
                page = b.new_page(viewport={"width": 1280, "height": 800})
                page.goto(url)
                page.wait_for_function("window.viewer && viewer.ready && viewer.robotsDrawn > 0")
                for links in (False, True):
                    page.evaluate(f"viewer.options.links = {str(links).lower()}")
                    ms = page.evaluate("""() => { const t0 = performance.now();
                        for (let f = 0; f < viewer.meta.frames; f++) viewer.seekFrame(f);
                        return (performance.now() - t0) / viewer.meta.frames; }""")
                    drawn = page.evaluate("viewer.robotsDrawn")
                    print(f"render {n} robots ({drawn} drawn), links {'on ' if links else 'off'}: "
                          f"{ms:.2f} ms per frame", flush=True)
                b.close()
        finally:
            server.stop()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.viewer", description=__doc__.split("\n")[0])
    p.add_argument("missions", nargs="*", default=DEFAULT, help="NAME:WORKERS:GUIDES:MAX_TIME")
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--render", type=int, metavar="N", help="measure drawing N robots instead")
    args = p.parse_args(argv)
    if args.render:
        render_cost(args.render)
        return 0
    for mission in args.missions:
        got: dict[str, list[float]] = {m: [] for m in MODES}
        for _ in range(args.reps):
            for mode in MODES:
                with tempfile.TemporaryDirectory(prefix="smartswarm-bench-") as tmp:
                    got[mode].append(one(mission, mode, os.path.join(tmp, "run")))
        print(f"{mission}: median steps/s " + ", ".join(
            f"{m} {statistics.median(v):.1f}" for m, v in got.items()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
