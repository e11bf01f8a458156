"""The viewer page on a short recorded run, in headless Chromium: robots drawn, timeline,
playback, workers coloured by their mode, pan and zoom, a robot's state on click, a screenshot."""
from __future__ import annotations

import os

import pytest

from viewer_helpers import chromium_or_skip, open_page, record, trajectory


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    return record(str(tmp_path_factory.mktemp("rec") / "run"))


@pytest.fixture(scope="module")
def page(recorded):
    chromium_or_skip()
    from deploy.viewer.data import RecordingView
    from deploy.viewer.server import ViewerServer

    server = ViewerServer(RecordingView(recorded), 0)
    url = server.start()
    try:
        with open_page(url, "window.viewer && window.viewer.ready && window.viewer.robotsDrawn > 0") as pg:
            yield pg
    finally:
        server.stop()


def positions(page) -> dict[int, tuple[float, float]]:
    return {int(i): (x, y) for i, x, y in page.evaluate("viewer.positions()")}


def assert_frame_is_step(page, traj, step):
    got = positions(page)
    rows = traj[step]
    assert set(got) == set(rows)
    for rid, (_, x, y) in rows.items():
        assert got[rid] == pytest.approx((x, y), abs=1e-5)  # float32 on the wire


def test_robots_drawn_equal_the_recording(page, recorded):
    traj = trajectory(recorded)
    n = len({rid for rows in traj.values() for rid in rows})
    assert page.evaluate("viewer.robotsDrawn") == n
    assert page.get_attribute("#arena", "data-robots-drawn") == str(n)
    assert page.evaluate("viewer.meta.frames") == len(traj)


def test_timeline_scrub_and_step_follow_the_recording(page, recorded):
    traj = trajectory(recorded)
    steps = sorted(traj)
    page.focus("#timeline")
    page.keyboard.press("End")  # the range input's own key: the last frame
    page.wait_for_function(f"viewer.frame === {len(steps) - 1}")
    assert page.evaluate("viewer.step") == steps[-1]
    assert_frame_is_step(page, traj, steps[-1])
    page.keyboard.press("Home")
    page.wait_for_function("viewer.frame === 0")
    assert_frame_is_step(page, traj, steps[0])
    # the swarm moved between the first and the last frame, and the page shows it
    first, last = traj[steps[0]], traj[steps[-1]]
    assert any(abs(first[r][1] - last[r][1]) + abs(first[r][2] - last[r][2]) > 0.05 for r in first)
    page.click("#step-fwd")
    page.click("#step-fwd")
    page.wait_for_function("viewer.frame === 2")
    assert_frame_is_step(page, traj, steps[2])
    page.click("#step-back")
    page.wait_for_function("viewer.frame === 1")
    assert_frame_is_step(page, traj, steps[1])
    # a time between frames shows the last frame at or before it
    t = (traj[steps[5]][0][0] + traj[steps[6]][0][0]) / 2
    page.evaluate(f"viewer.seekTime({t})")
    assert page.evaluate("viewer.frame") == 5
    assert "t = " in page.inner_text("#clock")


def test_play_advances_and_stops_at_the_end(page):
    page.evaluate("viewer.seekFrame(0)")
    page.select_option("#speed", "100")
    page.click("#play")
    page.wait_for_function("viewer.frame === viewer.meta.frames - 1", timeout=30_000)
    # at the end playback stops: the play button shows "play" again
    page.wait_for_function("document.getElementById('play').textContent === '\u25b6'")


def test_click_a_guide_shows_its_recorded_state(page, recorded):
    page.evaluate("viewer.seekFrame(viewer.meta.frames - 1)")
    page.evaluate("viewer.fit()")
    meta = page.evaluate("viewer.meta")
    gid = meta["ids"][meta["roles"].index("guide")]
    x, y = page.evaluate(f"viewer.screenOf({gid})")
    page.mouse.click(x, y)
    page.wait_for_function(f"viewer.robotState && viewer.robotState.id === {gid}")
    st = page.evaluate("viewer.robotState")
    assert st["role"] == "guide"
    # the guide's last recorded state, from events.jsonl
    import json

    last = None
    with open(os.path.join(recorded, "events.jsonl")) as f:
        for line in f:
            ev = json.loads(line)
            if ev["robot"] == gid and ev["kind"] == "status" and "state" in ev:
                last = ev["state"]
    assert st["status"]["state"] == last
    assert f"robot {gid}" in page.inner_text("#robot-head")
    assert last in page.inner_text("#robot-state")
    # a click on empty ground deselects
    page.mouse.click(5, 790)
    page.wait_for_function("viewer.robotState === null")


def test_workers_are_coloured_by_their_recorded_mode(page, recorded):
    import json

    from deploy.viewer.data import STATE_COLOURS, label_of

    page.evaluate("viewer.seekFrame(viewer.meta.frames - 1)")
    page.evaluate("viewer.fit()")
    meta = page.evaluate("viewer.meta")
    t_end = meta["times"][-1]
    status: dict[int, dict] = {}  # each robot's merged status at the last frame, from events.jsonl
    with open(os.path.join(recorded, "events.jsonl")) as f:
        for line in f:
            ev = json.loads(line)
            if ev["kind"] == "status" and ev["time"] <= t_end + 1e-9:
                status.setdefault(ev["robot"], {}).update(ev)
    workers = [i for i, r in zip(meta["ids"], meta["roles"]) if r == "worker"]
    want = {w: label_of(status.get(w, {})) for w in workers}
    assert all(lab.split(",")[0] in ("loose", "shape", "rigid") for lab in want.values()), want
    for w in workers:
        drawn = page.evaluate(f"viewer.drawnAs({w})")
        assert drawn == {"label": want[w], "colour": STATE_COLOURS[want[w]]}
    # the canvas has that colour around the centre of the worker farthest from any other
    # robot (its heading is a dark line from the centre)
    xy = {int(i): (x, y) for i, x, y in page.evaluate("viewer.positions()")}
    alone = max(workers, key=lambda w: min((xy[w][0] - x) ** 2 + (xy[w][1] - y) ** 2
                                           for i, (x, y) in xy.items() if i != w))
    patch = page.evaluate(f"""() => {{ const c = document.getElementById('arena'),
        r = c.getBoundingClientRect(), [x, y] = viewer.screenOf({alone}), d = window.devicePixelRatio || 1;
        return Array.from(c.getContext('2d').getImageData(Math.round((x - r.left) * d) - 2,
                          Math.round((y - r.top) * d) - 2, 5, 5).data); }}""")
    hexa = STATE_COLOURS[want[alone]]
    rgb = [int(hexa[k:k + 2], 16) for k in (1, 3, 5)]
    assert rgb in [patch[k:k + 3] for k in range(0, len(patch), 4)]
    assert want[alone].replace("_", " ") in page.inner_text("#legend")


def test_pan_and_zoom_move_the_view(page):
    meta = page.evaluate("viewer.meta")
    rid = meta["ids"][0]
    x0, y0 = page.evaluate(f"viewer.screenOf({rid})")
    page.mouse.move(600, 400)
    page.mouse.wheel(0, -400)  # zoom in around the cursor
    page.wait_for_timeout(100)
    x1, y1 = page.evaluate(f"viewer.screenOf({rid})")
    assert (x1, y1) != (x0, y0)
    page.mouse.move(600, 400)
    page.mouse.down()
    page.mouse.move(700, 450, steps=5)
    page.mouse.up()
    x2, y2 = page.evaluate(f"viewer.screenOf({rid})")
    assert x2 - x1 == pytest.approx(100, abs=1) and y2 - y1 == pytest.approx(50, abs=1)


def test_links_and_screenshot(page, tmp_path):
    page.evaluate("viewer.fit()")
    page.check("#show-links")
    out = tmp_path / "viewer.png"
    page.screenshot(path=str(out))
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_the_workers_outline_is_the_shape_checks(page):
    """The page draws the workers' outline the way agents.shapecheck.outline computes it."""
    import numpy as np

    from agents.shapecheck import outline

    # one evaluation: the frame shown and the outline drawn cannot come from two frames
    meta, pos, drawn = page.evaluate(
        "() => { viewer.seekFrame(viewer.meta.frames - 1); return [viewer.meta, viewer.positions(), viewer.outline]; }")
    xy = {int(i): (x, y) for i, x, y in pos}
    workers = np.array([xy[i] for i, r in zip(meta["ids"], meta["roles"]) if r == "worker"])
    drawn = np.array(drawn)
    assert drawn.shape == (72, 2)
    assert np.allclose(drawn, outline(workers), atol=1e-6)
    toggle = ("() => { document.getElementById('show-outline').click(); viewer.seekFrame(viewer.frame);"
              " return viewer.outline; }")  # seekFrame renders at once
    assert page.evaluate(toggle) == []
    assert len(page.evaluate(toggle)) == 72
