"""LiveFeed over a real zenoh router: the newest view frame wins, statuses come from acts, and
malformed messages are counted and dropped."""
from __future__ import annotations

import time

import numpy as np
import pytest

from deploy.viewer.data import unpack_frame
from deploy.viewer.live import LiveFeed, find_runs
from runtime.platform import auth, keys, wire
from runtime.platform.transport import Transport, free_port

pytestmark = pytest.mark.integration  # a real zenoh router (in this process)
RUN = "rtest"
SEALER = auth.Sealer(auth.new_key().encode())  # the run's messages are sealed; the viewer reads them unchecked


def _state(t: int, n: int = 5) -> bytes:
    ids = np.arange(n, dtype=np.int32)
    xy = np.column_stack([np.full(n, float(t)), np.arange(n, dtype=float)])
    return SEALER.seal("view", wire.encode_state(
        wire.StateBatch(t, t * 0.1, ids, xy, np.zeros(n), np.zeros(0, np.int32), [])))


def _act(t: int, status: list) -> bytes:
    n = len(status)
    return SEALER.seal("act", wire.encode_act(wire.ActBatch(
        t, "h0", np.arange(n, dtype=np.int32), np.zeros((n, 2), np.float32), [None] * n, status,
        [[1, "allocated", {"target": 2}]])))


def _until_routed(pub, probe, timeout: float = 30.0) -> None:
    """Put junk on the view key until ``probe`` hears it: the router then routes every
    subscription its session declared before the probe (the feed's). Not the router's admin
    space: a query there can deadlock zenoh's routing tables against a concurrent declare
    (eclipse-zenoh/zenoh#2619)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        pub.put(keys.view(RUN), b"\x93not yet")
        time.sleep(0.05)
        if probe.try_recv() is not None:
            return
    raise AssertionError("the router never routed the feed's subscriptions")


def _pump_until(feed: LiveFeed, cond, timeout: float = 30.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        frame = feed.pump()
        if cond(frame):
            return frame
        time.sleep(0.05)
    raise AssertionError("the feed never got there")


def test_newest_frame_wins_and_garbage_is_dropped():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with Transport.router(endpoint) as router, Transport.client(endpoint) as pub, \
            Transport.client(endpoint) as sub:
        router.token(keys.alive_world(RUN))
        assert find_runs(sub) == [RUN]
        cfg = {"run": RUN, "robots": [{"id": i, "role": "guide" if i == 1 else "worker"} for i in range(5)]}
        feed = LiveFeed(sub, RUN, cfg)
        probe = sub.channel(keys.view(RUN))  # tells when this session has every frame
        _until_routed(pub, probe)
        pub.put(keys.act(RUN, "h0"), _act(0, [None, {"state": "shaping", "phase": "x"}, None, None, None]))
        pub.put(keys.view(RUN), b"\x93garbage")
        for t in range(1, 101):
            pub.put(keys.view(RUN), _state(t))
        last, deadline = -1, time.monotonic() + 30
        while last < 100 and time.monotonic() < deadline:
            data = probe.try_recv()
            if data is None:
                time.sleep(0.01)
                continue
            try:
                last = wire.decode_state(auth.body(data)).t
            except wire.WireError:
                pass
        assert last == 100
        # every frame is here: the ring kept the newest, no backlog of older ones
        got = []
        frame = _pump_until(feed, lambda f: f is not None and got.append(unpack_frame(f)[0]) is None
                            and got[-1] == 100)
        assert all(s >= 99 for s in got) and feed.frames == len(got) <= 2
        step, tm, ids, pose, codes = unpack_frame(frame)
        assert ids.tolist() == [0, 1, 2, 3, 4] and tm == 10.0
        assert pose[:, 0].tolist() == [100.0] * 5 and pose[:, 1].tolist() == [0, 1, 2, 3, 4]
        assert feed.labels.names[codes[1]] == "shaping" and codes[0] == 0
        assert feed.pump() is None  # nothing new
        # seconds per guide state accumulate between the frames the feed takes
        pub.put(keys.view(RUN), _state(110))
        _pump_until(feed, lambda f: f is not None)
        assert feed.figures()["state_seconds"] == {"shaping": 1.0} and feed.figures()["t_s"] is None
        assert list(feed.events)[-1]["kind"] == "allocated"
        pub.put(keys.act(RUN, "h0"), b"not msgpack at all")
        pub.put(keys.view(RUN), b"\x81\xa1v\x07")  # a map, wrong version
        _pump_until(feed, lambda f: feed.malformed >= 2)
        meta = feed.meta()
        assert meta["mode"] == "live" and meta["roles"][1] == "guide" and meta["malformed"] >= 2


def test_events_tail_reads_complete_lines_only(tmp_path):
    from deploy.viewer.live import EventsTail

    path = tmp_path / "events.jsonl"
    old = time.time() - 100
    path.write_text('{"kind": "status", "robot": 0, "state": "old run"}\n')
    import os

    os.utime(path, (old, old))
    tail = EventsTail(str(path), newer_than=time.time() - 1)
    assert tail.read() == []  # the last run's file, not yet truncated by the world
    with open(path, "w") as f:  # the world truncates and appends
        f.write('{"kind": "status", "robot": 1, "state": "shaping"}\n{"kind": "done", "rob')
    assert tail.read() == [{"kind": "status", "robot": 1, "state": "shaping"}]
    with open(path, "a") as f:
        f.write('ot": 1}\nnot json\n')
    assert tail.read() == [{"kind": "done", "robot": 1}] and tail.malformed == 1
    path.write_text('{"kind": "x"}\n')  # truncated: read again from the start
    assert tail.read() == [{"kind": "x"}]
    tail.close()


def test_world_offers_view_frames_only_when_wanted_and_bounded():
    from world.viewout import ViewOut

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with Transport.router(endpoint), Transport.client(endpoint) as world, \
            Transport.client(endpoint) as viewer:
        out = ViewOut(world, RUN, SEALER, every=30.0)
        n = 4
        state = wire.StateBatch(7, 0.7, np.arange(n, dtype=np.int32), np.ones((n, 2)), np.zeros(n),
                                np.arange(n, dtype=np.int32), [b"pkt%d" % i for i in range(n)])
        assert not out.offer(state) and out.sent == 0  # nobody subscribes: not even encoded
        frames = viewer.channel(keys.view(RUN))
        deadline = time.monotonic() + 30
        while not out.out.wanted() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert [out.offer(state) for _ in range(20)] == [True] + [False] * 19  # one per period
        state.stop = True
        assert out.offer(state) and out.sent == 2  # the last frame always goes out
        got = [frames.recv() for _ in range(2)]
        assert SEALER.open("tick", got[0]) is None  # a view frame never passes for a tick
        first, last = (wire.decode_state(SEALER.open("view", g)) for g in got)
        assert first.t == 7 and first.xy.tolist() == [[1.0, 1.0]] * n and not first.stop
        assert first.packets == [] and first.send.tolist() == [] and last.stop
        assert state.packets == [b"pkt%d" % i for i in range(n)]  # the tick itself untouched


def test_state_seconds_are_timed_by_the_status_changes(tmp_path):
    """A state shorter than the feed's period (allocation by consensus takes 3 steps) is
    counted in full, by the times of the status changes, not by the frames the feed samples."""
    import json

    from deploy.viewer.live import EventsTail

    events = tmp_path / "events.jsonl"
    changes = [(0, 1, "task_allocation"), (0, 2, "task_allocation"), (2, 2, "shaping"),
               (3, 1, "shaping"), (3, 3, "loose")]  # (step, robot, state); robot 3 is a worker
    events.write_text("".join(json.dumps({"step": s, "time": s * 0.1, "robot": r, "kind": "status",
                                          "state": st}) + "\n" for s, r, st in changes))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with Transport.router(endpoint) as router, Transport.client(endpoint) as pub, \
            Transport.client(endpoint) as sub:
        cfg = {"run": RUN, "dt": 0.1, "robots": [{"id": i, "role": "guide" if i in (1, 2) else "worker"}
                                                 for i in range(5)]}
        feed = LiveFeed(sub, RUN, cfg, events=EventsTail(str(events)))
        _until_routed(pub, sub.channel(keys.view(RUN)))
        pub.put(keys.view(RUN), _state(10))  # the first frame the feed sees: t = 1.0 s
        _pump_until(feed, lambda f: f is not None)
        secs = feed.figures()["state_seconds"]
        assert secs == {"task_allocation": 0.3, "shaping": 0.8}  # union over guides 1, 2; not the worker
        with open(events, "a") as f:  # both guides move on at step 12
            for r in (1, 2):
                f.write(json.dumps({"step": 12, "time": 1.2, "robot": r, "kind": "status",
                                    "state": "movement"}) + "\n")
        pub.put(keys.view(RUN), _state(11))  # a frame from before the change, read after it
        _pump_until(feed, lambda f: f is not None)
        fig = feed.figures()
        assert fig["t_s"] == 1.2 and fig["distortion"] is None  # no frame from t_s on yet
        pub.put(keys.view(RUN), _state(15))
        _pump_until(feed, lambda f: f is not None)
        fig = feed.figures()
        assert fig["state_seconds"] == {"task_allocation": 0.3, "shaping": 1.0, "movement": 0.3}
        assert fig["t_s"] == 1.2  # the status change, not the frame that showed it
        assert fig["distortion"] == 0.0  # from the first frame at or after t_s: this one
        feed.close()
