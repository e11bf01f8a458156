"""The world process: ``python -m world --config OUT/config.json``.

(This doc describes the lockstep clock; with ``"clock": "realtime"`` in the config the loop
is ``world.realtime.RealtimeWorld``'s.)

Owns simulated time: a :class:`world.core.WorldCore` (physics, radio medium, recording) driven
over zenoh (through ``runtime.platform.transport``). It waits until every host's liveliness token is up,
then per step publishes one ``tick`` (the state every host routes its robots from) and waits
for every ``act/<host>`` up to
``world.deadline`` seconds (longer for hosts whose recent answers took longer:
``WorldProcess.step_deadline``). A host that misses the deadline is reported (``deadline_missed``)
and its robots get a zero command (the act, when it comes, has its reports recorded at its
step: ``WorldCore.late``); a host whose token disappears (zenoh's liveliness lease,
``world.lease``), or that misses ``world.misses_lost`` deadlines in a row, is declared lost.
Progress goes out about twice a second on ``progress``; ``control`` ``{"cmd": "stop"}``, SIGINT or SIGTERM end the run early. At the end
the hosts get a ``stop`` tick and ``summary.json`` is written (then the process exits), also
when the world fails: its reason then names the cause (``world crashed: <exception>``,
``supervisor gone``, ``interrupted`` only for SIGINT/SIGTERM; docs/reliability.md). Every
message in and out is sealed with the run's secret (``runtime.platform.auth``).
"""
from __future__ import annotations

import argparse
import collections
import json
import os
import sys
import threading
import time as _time
import traceback
from typing import Callable

import numpy as np

from runtime.platform import auth, keys, signals, wire
from runtime.platform.idlegc import IdleGC
from world import checkpoint
from world.core import WorldCore
from world.recording import Recorder
from runtime.platform.supervised import Supervisor, check_fd
from world.viewout import ViewOut

PROGRESS_EVERY = 0.5  # s wall
# s wall more for the answers of a checkpoint step: each host pickles and writes its share
# first (seconds for thousands of robots), and a late answer would change the run
CHECKPOINT_GRACE = 60.0


class _DeadlineTimer(threading.Thread):
    """Calls ``fire()`` when the armed deadline (``time.monotonic()`` s) passes."""

    def __init__(self, fire: Callable[[], None]) -> None:
        super().__init__(name="deadline", daemon=True)
        self.fire = fire
        self.cond = threading.Condition()
        self.deadline: float | None = None
        self.closed = False
        self.start()

    def arm(self, deadline: float | None) -> None:
        with self.cond:
            self.deadline = deadline
            self.cond.notify()

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify()
        self.join(timeout=1.0)

    def run(self) -> None:
        with self.cond:
            while not self.closed:
                if self.deadline is None:
                    self.cond.wait()
                    continue
                left = self.deadline - _time.monotonic()
                if left > 0:
                    self.cond.wait(left)
                    continue
                self.deadline = None
                self.fire()


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m world", description=__doc__.split("\n")[0])
    p.add_argument("--config", required=True, help="the run's config.json (its directory is the out dir)")
    p.add_argument("--connect", default=None, help="router endpoint (default: the config's zenoh.connect)")
    p.add_argument("--zenoh-config", default=None, help="a zenoh JSON5 config file to use instead")
    p.add_argument("--startup-timeout", type=float, default=120.0,
                   help="seconds to wait for every host to come up (default 120)")
    p.add_argument("--resume", action="store_true",
                   help="go on from the out dir's checkpoint (world.checkpoint) instead of "
                        "starting the run; the config must be the checkpoint's")
    p.add_argument("--parent-fd", type=int, default=None, metavar="FD",
                   help="the read end of a pipe the supervisor holds open while it lives "
                        "(given by the supervisor; its end means 'supervisor gone')")
    return p.parse_args(argv)


GONE_WAIT = 1.0  # s: how long a world that lost every robot waits to learn the supervisor died


class WorldProcess:
    """The lockstep loop over a transport (see the module doc)."""

    ACT_QUEUE = 1024  # acts waiting in the channel at most
    ANSWER_FACTOR = 2.0  # step deadline: at least this times the slowest recent answer
    ANSWER_WINDOW = 20  # steps of answers remembered

    def __init__(self, cfg: dict, out_dir: str, transport: object, stopping: threading.Event,
                 supervisor: Supervisor | None = None,
                 restore: tuple[dict, WorldCore] | None = None) -> None:
        self.cfg = cfg
        self.out_dir = out_dir
        self.run = cfg["run"]
        self.tx = transport
        self.stopping = stopping
        self.deadline = float(cfg["world"]["deadline"])
        self.misses_lost = int(cfg["world"].get("misses_lost", 5))
        self.tick_sent: dict[int, float] = {}  # step -> when its tick went out (recent steps)
        self.answer: dict[str, collections.deque] = {}  # host -> its recent answer times (s)
        self.sealer = auth.Sealer(auth.key_from_env())
        self.rejects = auth.Rejects("world")
        self.host_rejects: dict[str, dict] = {}  # per host, what it dropped (from its acts)
        # a run resumed from a checkpoint (world.checkpoint): its core, its recording cut back
        # to the checkpoint's step and appended to; the wall and CPU s and the code so far
        head = None
        if restore is None:
            self.core = self.make_core(cfg, Recorder(out_dir, cfg, config_written=True))
        else:
            head, self.core = restore
            self.core.recorder = Recorder.resume(out_dir, head["recording"])
        self.session(head)
        self.stop_reason = "interrupted"
        self.supervisor = supervisor or Supervisor()
        # The hot path: a channel read in this thread. Anything that must interrupt the wait
        # for acts (deadline, lost host, stop) wakes it with an empty payload.
        self.acts = transport.channel(keys.acts(self.run), wake_key=keys.act(self.run, "_wake"),
                                      capacity=self.ACT_QUEUE)
        self.waiting = False
        self.view = ViewOut(transport, self.run, self.sealer)  # poses for the live viewer
        self.hosts_alive = transport.watch(keys.alive_host(self.run, "*"), notify=self.nudge)
        self.control = transport.subscribe(keys.control(self.run), notify=self.nudge)
        self.timer = _DeadlineTimer(self.acts.wake)
        self.up: set[str] = set()
        self.misses: dict[str, int] = {}
        self.idle = IdleGC()

    def session(self, head: dict | None) -> None:
        """This session's accounting: the sessions before it from the checkpoint's ``head``
        (None: the first), this one's wall and CPU clocks started."""
        self.resumed = 0 if head is None else int(head["resumed"]) + 1
        self.wall0 = 0.0 if head is None else float(head["wall"])
        self.cpu0 = 0.0 if head is None else float(head.get("cpu", 0.0))
        self.sources = (checkpoint.run_sources(self.out_dir, head)
                        if self.core.checkpoint_steps else [])
        self.t0 = _time.perf_counter()
        self.c0 = _time.process_time()

    def make_core(self, cfg: dict, recorder: Recorder) -> WorldCore:
        return WorldCore(cfg, recorder)

    def nudge(self) -> None:
        """Wake the wait for acts (only while waiting: wakes must not pile up in the channel)."""
        if self.waiting:
            self.acts.wake()

    def _alive(self, ev: tuple[str, bytes]) -> None:
        host = keys.last_chunk(ev[0])
        if ev[1] == b"1":
            self.up.add(host)
        elif host in self.up:
            self.up.discard(host)
            if host in self.core.live_hosts():
                self.core.mark_lost(host, "liveliness token lost")

    def _events(self) -> None:
        """Drain liveliness and control messages."""
        while (ev := self.hosts_alive.recv(timeout=0)) is not None:
            self._alive(ev)
        while (msg := self.control.recv(timeout=0)) is not None:
            body = self.sealer.open("control", msg[1])
            if body is None:
                self.rejects.add("control", "unauthenticated")
                continue
            try:
                ctl = wire.unpack(body, "control")
            except wire.WireError as exc:
                self.rejects.add("control", "malformed", str(exc))
                continue
            if ctl.get("cmd") != "stop":
                self.rejects.add("control", "malformed", f"control.cmd: {ctl.get('cmd')!r}, "
                                 "accepted: stop")
                continue
            if isinstance(ctl.get("reason"), str):
                self.stop_reason = ctl["reason"]
            self.stopping.set()

    def accept(self, data: bytes) -> wire.ActBatch | None:
        """The act in the sealed ``data`` if it is authentic, well formed and for the robots
        of its host; else None, counted (so a bad act never takes a host's place)."""
        body = self.sealer.open("act", data)
        if body is None:
            self.rejects.add("act", "unauthenticated")
            return None
        try:
            act = wire.decode_act(body)
        except wire.WireError as exc:
            self.rejects.add("act", "malformed", str(exc))
            return None
        idx = self.core.hosts.get(act.host)
        if idx is None or not np.array_equal(act.ids, self.core.ids[idx]):
            self.rejects.add("act", "wrong_robots", f"host {act.host!r}, robots "
                             f"{act.ids.tolist()[:8]}")
            return None
        if act.rejected:
            self.host_rejects[act.host] = act.rejected
        return act

    def put_tick(self, state: wire.StateBatch) -> None:
        self.tx.put(keys.tick(self.run), self.sealer.seal("tick", wire.encode_state(state)))
        self.view.offer(state)

    def put_progress(self, info: dict) -> None:
        self.tx.put(keys.progress(self.run), self.sealer.seal("progress", wire.pack(info)))

    def wait_hosts(self, timeout: float) -> bool:
        names = set(self.core.hosts)
        end = _time.monotonic() + timeout
        while not self.stopping.is_set() and _time.monotonic() < end:
            self._events()
            if names <= self.up:
                return True
            ev = self.hosts_alive.recv(timeout=0.05)
            if ev is not None:
                self._alive(ev)
        return False

    def step_deadline(self) -> float:
        """Seconds to wait for this step's acts: ``world.deadline``, or more for a swarm whose
        hosts take longer: ANSWER_FACTOR x the slowest recent answer of a live host (late
        answers count). A host that slows down (a packed host of thousands of robots in the
        allocation's stigmergy flood) is then late once, not lost; a host that stops
        answering gets no longer a deadline than its last answers earned."""
        live = set(self.core.live_hosts())  # once, not a fresh list per host
        slowest = max((max(q) for h, q in self.answer.items() if q and h in live), default=0.0)
        return max(self.deadline, self.ANSWER_FACTOR * slowest)

    def step(self) -> None:
        core = self.core
        sent = self.tick_sent[core.t] = _time.monotonic()
        self.tick_sent.pop(core.t - self.ANSWER_WINDOW, None)
        self.put_tick(core.state())
        self.idle.collect()  # while the hosts step
        waiting = set(core.live_hosts())
        got: dict[str, wire.ActBatch | None] = {}
        end = sent + self.step_deadline()
        if core.checkpoint_due(core.t + 1):
            end += CHECKPOINT_GRACE
        self.waiting = True
        self.timer.arm(end)
        self._events()  # anything that came before the wait could be woken for
        waiting &= set(core.live_hosts())
        try:
            while waiting and not self.stopping.is_set() and _time.monotonic() < end:
                data = self.acts.recv()
                if not data:  # a wake: deadline, liveliness or control
                    self._events()
                    waiting &= set(core.live_hosts())
                    continue
                if self._take(data, waiting, got) and (later := sent + self.step_deadline()) > end:
                    end = later  # a late answer to an earlier step said how slow it is
                    self.timer.arm(end)
            # A world paused past the deadline finds the acts sent meanwhile queued: they
            # were in time.
            while waiting and not self.stopping.is_set() and (data := self.acts.try_recv()):
                self._take(data, waiting, got)
        finally:
            self.waiting = False
            self.timer.arm(None)
        if self.stopping.is_set() and waiting:
            return  # interrupted mid-step: do not record a half step
        for host in waiting:
            self.misses[host] = self.misses.get(host, 0) + 1
        for host in got:
            self.misses[host] = 0
        core.apply(got)
        if core.checkpoint_due():
            self.checkpoint()
        for host, n in self.misses.items():
            if n >= self.misses_lost and host in core.live_hosts():
                core.mark_lost(host, f"missed {n} deadlines")

    def checkpoint(self) -> None:
        """The checkpoint of this step: the hosts' shares (written before their answers,
        all in by now) and this core into ``checkpoint.pkl`` (``world.checkpoint``), then the
        physics' round trip that keeps the trajectory the in-process one. A share missing (a
        host lost, or one on another machine) skips the file, not the round trip."""
        core = self.core
        lost = sorted(set(core.hosts) - set(core.live_hosts()))
        why = (f"host {lost[0]} was lost" if lost else checkpoint.save_distributed(
            self.out_dir, core, sorted(core.hosts), wall=self.wall0 + _time.perf_counter() - self.t0,
            cpu=self.cpu0 + _time.process_time() - self.c0, resumed=self.resumed,
            sources=self.sources))
        if why is not None:
            print(f"world: no checkpoint at step {core.t}: {why}", file=sys.stderr, flush=True)
        checkpoint.roundtrip_physics(core)

    def _take(self, data: bytes, waiting: set[str], got: dict) -> bool:
        """Take an act for this step; True if it was a late answer to an earlier one."""
        act = self.accept(data)
        if act is None:
            return False
        sent = self.tick_sent.get(act.t)
        if sent is not None:
            q = self.answer.get(act.host)
            if q is None:
                q = self.answer[act.host] = collections.deque(maxlen=self.ANSWER_WINDOW)
            q.append(_time.monotonic() - sent)
        if act.t != self.core.t or act.host not in waiting:
            if act.t < self.core.t:   # a late answer to an earlier step (or a repeat)
                self.core.late(act)   # what it reports happened: recorded at its step
                return True
            return False
        got[act.host] = act
        waiting.discard(act.host)
        return False

    def loop(self, startup_timeout: float) -> dict:
        """Wait for the hosts, run the clock (:meth:`run_clock`), end the run; the summary.
        One skeleton for both clocks: start-up failure, Ctrl-C and the end are the same."""
        t0 = _time.perf_counter()
        completed, reason = False, "interrupted"
        try:
            if not self.wait_hosts(startup_timeout):
                reason = self.stop_reason if self.stopping.is_set() else "hosts did not start"
            else:
                t0 = self.t0 = _time.perf_counter()
                self.put_progress(self.core.progress(self.wall0))  # started
                end = self.run_clock(t0)
                if end is not None:
                    completed, reason = end
            if self.stopping.is_set() and reason == "interrupted":
                reason = self.stop_reason
        except Exception as exc:  # the summary says what happened, then the error is raised
            traceback.print_exc()
            completed, reason = False, f"world crashed: {type(exc).__name__}: {exc}"
            raise
        finally:
            # every robot lost at once is what the supervisor's death looks like from here
            # (its router goes with it): wait a moment for the proof
            if not reason.startswith("world crashed") and \
                    self.supervisor.gone(wait=GONE_WAIT if reason == "lost robots" else 0.0):
                completed, reason = False, "supervisor gone"
            summary = self.end(completed, reason, t0, self.end_extra())
        return summary

    def run_clock(self, t0: float) -> tuple[bool, str] | None:
        """Lockstep: step until the run ends (its (completed, reason)) or a stop (None)."""
        core = self.core
        last = t0
        with self.idle:  # collections between the ticks going out and the acts coming in
            while not self.stopping.is_set():
                self._events()
                if self.stopping.is_set():
                    break
                end = core.finished()
                if end is not None:
                    return end
                self.step()
                last = self.progress_due(last, t0)
        return None

    def end_extra(self) -> dict:
        """Clock-specific fields for summary.json (none for lockstep)."""
        return {}

    def progress_due(self, last: float, t0: float) -> float:
        """Publish progress if ``PROGRESS_EVERY`` s passed since ``last``; the new ``last``."""
        now = _time.perf_counter()
        if now - last < PROGRESS_EVERY:
            return last
        self.put_progress(self.core.progress(self.wall0 + now - t0))
        return now

    def end(self, completed: bool, reason: str, t0: float, extra: dict | None = None) -> dict:
        """Stop every host, record the last step, write ``summary.json`` (plus ``extra``
        fields) and publish the final progress; the summary."""
        core = self.core
        self.put_tick(core.state(stop=True))
        core.record()
        wall = _time.perf_counter() - t0
        base = core.summary(completed, reason, self.wall0 + wall)
        if self.resumed:
            base["resumed"] = self.resumed
        if len(self.sources) > 1:  # resumed with other code than it started with
            base["sources"] = self.sources
        base["rejected"] = auth.merge(self.rejects.counts, *self.host_rejects.values())
        base["malformed_acts"] = base["rejected"].get("act", {}).get("malformed", 0)
        base.update(extra or {})
        summary = core.recorder.finish(base)
        if reason != "interrupted" and core.checkpoint_steps:
            # an ended run is not gone on from (and a stop mid-checkpoint leaves shares)
            checkpoint.remove(self.out_dir, core.hosts)
        self.put_progress({**core.progress(self.wall0 + wall), "final": True})
        return summary


def resumed_core(cfg: dict, out_dir: str) -> tuple[dict, WorldCore]:
    """``(header, world core)`` of the checkpoint in ``out_dir`` of the run ``cfg`` (a lockstep
    run's); raises ``world.checkpoint.CheckpointError``."""
    if cfg.get("clock", "lockstep") != "lockstep":
        raise checkpoint.CheckpointError(f"clock {cfg.get('clock')!r}; accepted: a lockstep run")
    head = checkpoint.header(out_dir)
    if not checkpoint.same_run(head["config"], cfg) or head["config"]["run"] != cfg["run"]:
        raise checkpoint.CheckpointError(
            f"{os.path.join(out_dir, checkpoint.FILE)}: the checkpoint of another run; accepted: "
            "the config it was written with (its hosts and run id too)")
    return checkpoint.load_core(out_dir)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        with open(args.config) as f:
            cfg = json.load(f)
    except (OSError, ValueError) as exc:
        print(f"world: error: --config: {exc}", file=sys.stderr)
        return 2
    try:
        auth.key_from_env()
    except auth.AuthError as exc:
        print(f"world: error: {exc}", file=sys.stderr)
        return 2
    bad_fd = None if args.parent_fd is None else check_fd(args.parent_fd)
    if bad_fd:
        print(f"world: error: --parent-fd: {bad_fd}", file=sys.stderr)
        return 2
    out_dir = os.path.dirname(os.path.abspath(args.config))
    restore = None
    if args.resume:
        try:
            restore = resumed_core(cfg, out_dir)
        except checkpoint.CheckpointError as exc:
            print(f"world: error: --resume: {exc}", file=sys.stderr)
            return 2
    stopping = threading.Event()
    signals.block()  # the main thread blocks in zenoh: signals go to a watch thread
    from runtime.platform.transport import Transport

    supervisor = Supervisor(args.parent_fd)
    tx = Transport.client(args.connect or cfg["zenoh"]["connect"], args.zenoh_config,
                          lease=cfg["world"].get("lease"))
    world = None
    try:
        tx.token(keys.alive_world(cfg["run"]))
        if cfg.get("clock", "lockstep") == "realtime":
            from world.realtime import RealtimeWorld

            world = RealtimeWorld(cfg, out_dir, tx, stopping, supervisor)
        else:
            world = WorldProcess(cfg, out_dir, tx, stopping, supervisor, restore=restore)

        def on_signal() -> None:
            stopping.set()
            world.nudge()

        def check_parent() -> None:
            if supervisor.gone():  # and its router with it
                on_signal()

        watch = signals.SignalWatch(on_signal, tick=check_parent)
        watch.start()
        summary = world.loop(args.startup_timeout)
        watch.stop()
    finally:
        if world is not None:
            world.timer.close()
        tx.close()
    return 0 if summary.get("completed") else 1


if __name__ == "__main__":
    sys.exit(main())
