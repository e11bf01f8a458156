"""What the live viewer costs a lockstep run: ``python -m bench.viewer [--reps R] [MISSION ...]``.

Runs each mission (``NAME:WORKERS:GUIDES:MAX_TIME``) as ``smartswarm run`` processes in three
modes, interleaved R times: ``plain`` (no viewer), ``view`` (``--view``, the bridge subscribed
but no browser) and ``browser`` (``--view`` with a headless Chromium on the page, receiving
the live frames). Steps/s is the summary's steps over its wall seconds (the stepping, without
start-up); CPU is the user + system seconds of every process of the run, start-up included,
which a busy machine disturbs less than wall time, and in browser mode that of the browser
(Chromium and Playwright's driver) as well. Prints one line per run (with the 1-minute load
average at its start) and the medians per mode.

``--render N`` instead measures the page: a synthetic recording of N robots (200 frames of
random motion) opened in headless Chromium, milliseconds per drawn frame (``viewer.seekFrame``
draws synchronously), without and with the radio links.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading

DEFAULT = ["demo:30:4:100", "clover-1000:1000:32:10"]
MODES = ("plain", "view", "browser")


def _cpu() -> float:
    """CPU seconds (user + system) of this process's waited-for descendants so far."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def one(mission: str, mode: str, out: str) -> tuple[float, float]:
    name, workers, guides, max_time = mission.split(":")
    argv = [sys.executable, "-m", "deploy", "run", name, "--workers", workers, "--guides", guides,
            "--max-time", max_time, "--out", out, "--quiet"]
    if mode != "plain":
        argv += ["--view", "--view-port", "0"]
    cpu0, load = _cpu(), os.getloadavg()[0]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    browser: list = []
    frames: list = []
    done = threading.Event()
    for line in proc.stdout:  # type: ignore[union-attr]
        if mode == "browser" and line.startswith("viewer: "):
            t = threading.Thread(target=_watch, args=(line.split()[1], done, frames, browser, proc.pid))
            t.start()
            browser.append(t)
        if line.startswith("summary:"):
            break
    proc.wait()
    cpu = _cpu() - cpu0  # every process of the run (reaped), not the browser (still open)
    done.set()
    for t in browser:
        if isinstance(t, threading.Thread):
            t.join()
    with open(os.path.join(out, "summary.json")) as f:
        s = json.load(f)
    sps = s["steps"] / s["wall_seconds"]
    extra = f"  browser: {frames[0]} frames, CPU {frames[1]:.1f} s" if frames else ""
    print(f"{mission:24s} {mode:8s} {s['robots']:5d} robots {s['steps']:5d} steps "
          f"{s['wall_seconds']:7.2f} s  {sps:7.1f} steps/s  CPU {cpu:6.1f} s  load {load:4.1f}{extra}",
          flush=True)
    return sps, cpu


def _tree_cpu(root: int, skip: int) -> float:
    """CPU seconds so far of the live descendants of ``root`` outside ``skip``'s subtree (the
    browser and Playwright's driver: they are not reaped yet when this is read), from /proc."""
    parent, cpu = {}, {}
    tick = os.sysconf("SC_CLK_TCK")
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parent[int(entry)] = int(fields[1])
        cpu[int(entry)] = (int(fields[11]) + int(fields[12])) / tick

    def under(pid: int, top: int) -> bool:
        while pid > 1:
            if pid == top:
                return True
            pid = parent.get(pid, 1)
        return False

    return sum(c for pid, c in cpu.items() if pid != root and under(pid, root) and not under(pid, skip))


def _watch(url: str, done: threading.Event, frames: list, out: list, run_pid: int) -> None:
    """A headless Chromium on the viewer until the run ends; the frames it drew and its CPU."""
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
            frames.extend([n, _tree_cpu(os.getpid(), skip=run_pid)])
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
        got: dict[str, list[tuple[float, float]]] = {m: [] for m in MODES}
        for _ in range(args.reps):
            for mode in MODES:
                with tempfile.TemporaryDirectory(prefix="smartswarm-bench-") as tmp:
                    got[mode].append(one(mission, mode, os.path.join(tmp, "run")))
        print(f"{mission}: median steps/s " + ", ".join(
            f"{m} {statistics.median(r[0] for r in v):.1f}" for m, v in got.items())
            + "; median CPU s " + ", ".join(
            f"{m} {statistics.median(r[1] for r in v):.1f}" for m, v in got.items()), flush=True)
    return 0


if __name__ == "__main__":
    from deploy.pipes import run_tool

    raise SystemExit(run_tool(main))
