"""Robot host process: ``python -m runtime.platform.host --config OUT/config.json --host h0``.

Runs the VMs of one host of the run config (one robot by default, K with ``--pack K``). In
lockstep (the default clock) it waits for the world's ``tick`` (every robot's pose and last
step's packets), routes its robots from it (``runtime.platform.hostcore.HostCore.view``), steps every VM
and answers with one ``act/<host>`` message. In real time (config ``"clock": "realtime"``) it
steps every ``dt`` s of wall time on its own clock, on the ``tick`` deliveries since its last
step (``runtime.platform.rtclock``), and sends one ``act/<host>`` per step.
It declares liveliness tokens for itself and for each of its robots, serves
``robot/<id>/state`` (the VM snapshot, msgpack) and exits cleanly, closing its zenoh session,
when the world sends ``stop``, when the world's token disappears, when its parent process
dies, or on SIGINT/SIGTERM. Malformed, unauthenticated and replayed ticks are counted and
dropped (``runtime.platform.auth``; the counts ride on the acts to the world's summary). A host whose
robots the world declared lost (it stalled past the deadlines or the liveliness lease) exits,
saying so.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time as _time
from typing import Callable

from runtime.platform import auth, keys, signals, wire
from runtime.platform.hostcore import HostCore, ScriptError
from runtime.platform.idlegc import IdleGC
from runtime.medium import Medium
from runtime.platform.rtclock import PeriodClock, merge_ticks, quiet
from runtime.platform.shares import (CheckpointError, checkpoint_at, checkpoint_steps,
                                     load_share, save_part)
from runtime.platform.supervised import Supervisor

POLL = 0.5  # s: how often the host checks that its parent and the world are still there


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m runtime.platform.host", description=__doc__.split("\n")[0])
    p.add_argument("--config", required=True, help="the run's config.json")
    p.add_argument("--host", required=True, help="host name in the config's hosts list")
    p.add_argument("--connect", default=None, help="router endpoint (default: the host's connect in the config, else zenoh.connect)")
    p.add_argument("--zenoh-config", default=None, help="a zenoh JSON5 config file to use instead")
    p.add_argument("--resume", action="store_true",
                   help="go on from this host's share of the checkpoint in the config's "
                        "directory (world.checkpoint) instead of starting its robots")
    return p.parse_args(argv)


def read_config(path: str, who: str) -> dict | None:
    """The run config at ``path``, or None after a one-line error on stderr naming ``who``."""
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError) as exc:
        print(f"{who}: error: {exc}", file=sys.stderr)
        return None


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    cfg = read_config(args.config, f"host {args.host}")
    if cfg is None:
        return 2
    return run_host(cfg, args.host, connect=args.connect, zenoh_config=args.zenoh_config,
                    out_dir=os.path.dirname(os.path.abspath(args.config)), resume=args.resume)


def run_host(cfg: dict, host: str, *, connect: str | None = None,
             zenoh_config: str | None = None, ready: Callable[[], None] | None = None,
             out_dir: str | None = None, resume: bool = False) -> int:
    """Serve ``host`` of the run config ``cfg`` until the run ends; the exit code.

    ``python -m runtime.platform.host`` and the forking launcher (``deploy.launcher``) both end here.
    The clock is the config's ``clock``: ``lockstep`` (the world's ticks) or ``realtime``
    (every host on its own ``dt`` period, :mod:`runtime.platform.rtclock`). ``ready()`` is called
    once the host is up (its liveliness token declared). ``out_dir`` (the run's, where the
    config is): where this host puts its share of each checkpoint (``world.checkpoint``; none
    without it); ``resume``: go on from its share of the checkpoint there.
    """
    try:
        hosts = {h["name"]: h for h in cfg["hosts"]}
        if host not in hosts:
            print(f"host: --host {host!r} not in config; accepted: {', '.join(hosts)}", file=sys.stderr)
            return 2
        mine = set(int(i) for i in hosts[host]["robots"])
        sealer = auth.Sealer(auth.key_from_env())
        if resume:
            core = _resumed(out_dir, host, mine)
        else:
            core = HostCore(host, [r for r in cfg["robots"] if int(r["id"]) in mine],
                            seed=int(cfg["seed"]), medium=Medium.of_run(cfg))
    except (OSError, ValueError, KeyError, ScriptError) as exc:
        print(f"host {host}: error: {exc}", file=sys.stderr)
        return 2
    stopping = threading.Event()
    signals.block()  # the main thread blocks in zenoh: signals go to a watch thread
    from runtime.platform.transport import Transport  # after the imports of scripts: no fork after zenoh

    run = cfg["run"]
    realtime = cfg.get("clock", "lockstep") == "realtime"
    parent = Supervisor()
    lock = threading.Lock()  # snapshot queries arrive on zenoh's threads
    lease = cfg["world"].get("lease")
    # A host of a split swarm names its own router (hosts[i].connect), else the run's.
    transport = Transport.client(connect or hosts[host].get("connect") or cfg["zenoh"]["connect"],
                                 zenoh_config, lease=lease)
    try:
        ticks = transport.channel(keys.tick(run))

        def stop() -> None:
            stopping.set()
            ticks.wake()

        world = None  # the watch below may call check() before it returns

        def check() -> None:
            while world is not None and (ev := world.recv(timeout=0)) is not None:
                if ev[1] == b"0" and not stopping.is_set():
                    print(f"host {host}: the world's liveliness token is gone (the run ended, "
                          f"or this host was cut off or paused past the {lease} s lease and the "
                          "world declared it lost); exiting", file=sys.stderr, flush=True)
                    stop()
            if parent.gone() and not stopping.is_set():
                print(f"host {host}: the supervisor is gone; exiting", file=sys.stderr, flush=True)
                stop()  # do not linger as an orphan

        world = transport.watch(keys.alive_world(run), notify=check)

        def snapshot(rid: int) -> bytes | None:
            with lock:
                snap = core.snapshot(rid)
            return None if snap is None else wire.pack({"robot": rid, "state": snap})

        for rid in core.ids.tolist():
            transport.serve(keys.robot_state(run, rid), lambda rid=rid: snapshot(rid))
            transport.token(keys.alive_robot(run, rid))
        if not resume:  # a resumed host's scripts ran their init in the first session
            core.start()
        watch = signals.SignalWatch(on_signal=stop, tick=check, poll=POLL)
        watch.start()
        transport.token(keys.alive_host(run, host))  # last: the world starts on it
        if ready is not None:
            ready()
        act_key = keys.act(run, host)
        put = lambda data: transport.put(act_key, sealer.seal("act", data))  # noqa: E731
        inbox = _Ticks(core, sealer)
        try:
            if realtime:
                _realtime_loop(core, inbox, ticks, put, stopping, lock, float(cfg["dt"]))
            else:
                every = checkpoint_steps(cfg)
                c0 = _time.process_time()

                def share(steps: int) -> None:  # before the answer: see world.checkpoint
                    if out_dir is not None and checkpoint_at(steps, every):
                        try:
                            save_part(out_dir, host, steps, core, _time.process_time() - c0)
                        except (CheckpointError, OSError) as exc:
                            # the robots go on; the world, missing this share, skips the file
                            print(f"host {host}: no share of the checkpoint at step {steps}: "
                                  f"{exc}", file=sys.stderr, flush=True)

                _lockstep_loop(core, inbox, ticks, put, stopping, lock, share)
        except _Lost as lost:
            print(f"host {host}: {lost}; exiting", file=sys.stderr, flush=True)
        watch.stop()
    finally:
        with lock:
            core.stop()
        transport.close()
    return 0


def _resumed(out_dir: str | None, host: str, mine: set[int]) -> HostCore:
    """This host's core from its share of the checkpoint in ``out_dir``; ValueError if there
    is none."""
    try:
        if out_dir is None:
            raise CheckpointError("no out dir to resume from")
        core = load_share(out_dir, host)
    except CheckpointError as exc:
        raise ValueError(f"--resume: {exc}") from None
    if set(core.ids.tolist()) != mine:
        raise ValueError(f"--resume: the checkpoint's host {host} holds robots "
                         f"{core.ids.tolist()[:8]}, not the config's")
    return core


class _Lost(Exception):
    """The world declared every robot of this host lost."""


class _Ticks:
    """Opens, decodes and routes the world's ticks for this host; counts what it drops."""

    def __init__(self, core: HostCore, sealer: auth.Sealer) -> None:
        self.core = core
        self.sealer = sealer
        self.rejects = auth.Rejects(f"host {core.name}")
        self.last_t = -1

    def decode(self, data: bytes) -> wire.TickBatch | None:
        """This host's tick routed from the world's sealed state ``data``; None for a dropped
        one. Raises :class:`_Lost` once the world lists every robot of the host as lost."""
        core = self.core
        body = self.sealer.open("tick", data)
        if body is None:
            self.rejects.add("tick", "unauthenticated")
            return None
        try:
            state = wire.decode_state(body)
        except ValueError as exc:
            self.rejects.add("tick", "malformed", str(exc))
            return None
        # Steps only go forward: an older tick (or this one again) is a replay; the stop
        # tick may repeat the last step (a run stopped in the middle of it).
        if state.t < self.last_t or (state.t == self.last_t and not state.stop):
            self.rejects.add("tick", "replayed", f"step {state.t} after {self.last_t}")
            return None
        self.last_t = state.t
        if core.lost(state):  # also on the stop tick: a host back too late says so too
            raise _Lost(f"the world declared its robots {core.ids.tolist()} lost (step {state.t})")
        try:
            return core.view(state)
        except ValueError as exc:  # a state without this host's robots
            self.rejects.add("tick", "malformed", str(exc))
            return None

    def answer(self, act: wire.ActBatch) -> bytes:
        """``act`` encoded, with this host's counts of dropped messages."""
        if self.rejects.counts:
            act.rejected = self.rejects.counts
        return wire.encode_act(act)


def _lockstep_loop(core: HostCore, inbox: _Ticks, ticks, put,  # noqa: ANN001
                   stopping: threading.Event, lock: threading.Lock,
                   share: Callable[[int], None]) -> None:
    """One step per world tick, answered at once (``share(steps done)`` first: this host's
    part of a checkpoint due then); garbage is collected after the answer, while the world
    steps (``runtime.platform.idlegc``), not inside the step."""
    with IdleGC() as idle:
        while not stopping.is_set():
            data = ticks.recv()
            if stopping.is_set():
                break
            if not data:
                continue  # a wake
            tick = inbox.decode(data)
            if tick is None:
                continue
            if tick.stop:
                break
            with lock:
                act = core.step(tick)
                share(tick.t + 1)
            put(inbox.answer(act))
            idle.collect()


def _realtime_loop(core: HostCore, inbox: _Ticks, ticks, put,  # noqa: ANN001
                   stopping: threading.Event, lock: threading.Lock, period: float) -> None:
    """Step every ``period`` s of wall time on whatever the world delivered meanwhile.

    The clock starts when the world's first delivery arrives (the world starts when every
    host is up). A step ends when its act is encoded; a late one is reported to the world as
    ``deadline_missed`` events of each robot of this host (``missed`` this time, ``total``).
    """
    first = None
    while first is None and not stopping.is_set():
        data = ticks.recv()
        if data and not stopping.is_set():
            first = inbox.decode(data)
    if first is None or first.stop:
        return
    clock = PeriodClock(period, _time.monotonic())
    last = first
    pending = [first]
    ids = core.ids.tolist()
    while not stopping.is_set():
        clock.wait()  # a stop waits at most one period
        while (data := ticks.try_recv()) is not None:
            if not data:
                continue  # a wake (stop) or an empty sample
            tick = inbox.decode(data)
            if tick is not None:
                pending.append(tick)
        if any(tk.stop for tk in pending) or stopping.is_set():
            break
        tick = merge_ticks(pending) if pending else quiet(last)
        if pending:
            last = pending[-1]
            pending = []
        k = clock.k
        tick.t, tick.time = k, round(k * period, 9)
        with lock:
            act = core.step(tick)
        data = inbox.answer(act)
        late = clock.close(_time.monotonic())
        if late is not None:
            act.events.extend([rid, "deadline_missed", dict(late)] for rid in ids)
            data = inbox.answer(act)
        put(data)


if __name__ == "__main__":
    sys.exit(main())
