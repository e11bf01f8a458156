"""Helpers for the viewer tests: a short recorded run, the trajectory as the CSV says, a
headless system Chromium (not a conftest: names must not clash with other folders)."""
from __future__ import annotations

import contextlib
import csv
import os
from collections import defaultdict
from typing import Iterator

import pytest


def record(out_dir: str, workers: int = 6, guides: int = 4, max_time: float = 25.0) -> str:
    """A short demo run (clover, a few robots) recorded in ``out_dir`` by the in-process runner."""
    from agents.missions import load_mission
    from world.inprocess import run_inprocess

    cfg = load_mission("demo", workers=workers, guides=guides, max_time=max_time).run_config(1)
    run_inprocess(cfg, out_dir)
    return out_dir


def trajectory(out_dir: str) -> dict[int, dict[int, tuple[float, float, float]]]:
    """``{step: {id: (time s, x m, y m)}}`` from trajectory.csv, read with the csv module."""
    out: dict[int, dict[int, tuple[float, float, float]]] = defaultdict(dict)
    with open(os.path.join(out_dir, "trajectory.csv"), newline="") as f:
        for row in csv.DictReader(f):
            out[int(row["step"])][int(row["id"])] = (float(row["time"]), float(row["x"]), float(row["y"]))
    return dict(out)


def chromium_or_skip() -> str:
    """The system Chromium's path, or skip the test saying why there is none."""
    pytest.importorskip("playwright.sync_api", reason="playwright not installed (pip install '.[test]')")
    from deploy.viewer.browser import BrowserError, find_chromium

    try:
        return find_chromium()
    except BrowserError as exc:
        pytest.skip(f"no browser: {exc}")


@contextlib.contextmanager
def open_page(url: str, until: str, timeout: float = 120.0) -> Iterator[object]:
    """A Playwright page of a headless system Chromium at ``url``, once the JS ``until`` holds."""
    chromium_or_skip()
    from playwright.sync_api import sync_playwright

    from deploy.viewer.browser import launch

    with sync_playwright() as p:
        browser = launch(p)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 800})
            page.goto(url)
            page.wait_for_function(until, timeout=timeout * 1000)
            yield page
        finally:
            browser.close()
