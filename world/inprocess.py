"""Run a whole swarm in this Python process, without zenoh.

``run_inprocess(config, out_dir)`` steps every robot in one :class:`runtime.platform.hostcore.HostCore`
driven by :class:`world.core.WorldCore`, passing every tick and act through the wire codec
(``runtime.platform.wire``) exactly as the zenoh world does. The result does not depend on how robots
are spread over hosts (the world orders everything by robot id), so the result, and the
``trajectory_sha256``, are those of the distributed run with the same seed, whatever its
``hosts``: use it to develop scripts and for fast determinism checks. One host instead of the
config's (one per robot below a few hundred robots) makes one tick and one act per step, not
one per robot, so the codec is paid once per step rather than once per host.
``split_hosts=True`` keeps the config's hosts (to check that packing does not matter).
The recording (``robots.csv``) still names the config's hosts.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time as _time
from contextlib import contextmanager
from typing import Callable, Iterator

from runtime.platform import wire
from runtime.platform.idlegc import IdleGC, collect_due
from runtime.platform.hostcore import HostCore
from runtime.medium import Medium
from world import checkpoint
from world.config import resolve
from world.core import WorldCore
from world.recording import Recorder

Progress = Callable[[dict], None]


def _layout(cfg: dict, split_hosts: bool) -> dict:
    return cfg if split_hosts else {**cfg, "hosts": [
        {"name": "inprocess", "robots": [r["id"] for r in cfg["robots"]]}]}


def inprocess_hosts(cfg: dict, split_hosts: bool = False) -> tuple[dict, dict[str, HostCore]]:
    """The layout the world core is given (one host named ``inprocess`` unless ``split_hosts``)
    and its host cores by name, not yet started. ``cfg`` is a resolved run config."""
    layout = _layout(cfg, split_hosts)
    hosts = {}
    for h in layout["hosts"]:
        ids = set(h["robots"])
        hosts[h["name"]] = HostCore(h["name"], [r for r in cfg["robots"] if r["id"] in ids],
                                    seed=cfg["seed"], medium=Medium.of_run(cfg))
    return layout, hosts


def lockstep(core: WorldCore, hosts: dict[str, HostCore]) -> None:
    """One control step: the world's state and every live host's act through the wire codec,
    as over zenoh; then the garbage collection due, between two steps (``collect_due``)."""
    _step(core, hosts)
    collect_due()  # after the step's state and acts are gone: fewer objects to scan


def _step(core: WorldCore, hosts: dict[str, HostCore]) -> None:
    state = wire.decode_state(wire.encode_state(core.state()))
    acts = {}
    for name in core.live_hosts():
        acts[name] = wire.decode_act(wire.encode_act(hosts[name].step(hosts[name].view(state))))
    core.apply(acts)


@contextmanager
def inprocess_swarm(cfg: dict, out_dir: str | None = None, *, split_hosts: bool = False,
                    restore: tuple[dict, WorldCore, dict[str, HostCore]] | None = None,
                    ) -> Iterator[tuple[WorldCore, dict[str, HostCore], Recorder]]:
    """The world core, its host cores (started: every script's ``init`` has run) and the
    recorder of resolved ``cfg``; step it with :func:`lockstep`. In the block the automatic
    garbage collector is off and the set-up frozen (``runtime.platform.idlegc.IdleGC``; each
    lockstep collects what is due). ``out_dir`` None records into a temporary directory
    removed at the end. On exit the hosts in the yielded dict are stopped and the recorder
    closed (a caller that wants ``summary.json`` calls ``recorder.finish`` inside the block).
    ``restore``: a checkpoint's ``(header, core, hosts)`` (``world.checkpoint.load``) to go
    on from, recorded into ``out_dir`` from the checkpoint's step."""
    tmp = tempfile.mkdtemp(prefix="smartswarm-") if out_dir is None else None
    try:
        if restore is None:
            recorder = Recorder(out_dir if tmp is None else tmp, cfg)
            layout, hosts = inprocess_hosts(cfg, split_hosts)
            core = WorldCore(layout, recorder)
        else:
            head, core, hosts = restore
            recorder = Recorder.resume(out_dir, head["recording"])
            core.recorder = recorder
        try:
            if restore is None:
                for h in hosts.values():
                    h.start()
            with IdleGC(unfreeze=True):
                yield core, hosts, recorder
        finally:
            for h in hosts.values():
                h.stop()
            recorder.close()
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def resumable(config: dict, out_dir: str, *, split_hosts: bool = False) -> bool:
    """Whether ``out_dir`` holds a checkpoint of the run ``config`` describes (then
    ``run_inprocess(config, out_dir, resume=True)`` goes on from it)."""
    try:
        head = checkpoint.header(out_dir)
    except checkpoint.CheckpointError:
        return False
    return checkpoint.same_run(head["config"], _layout(resolve(config), split_hosts))


def run_inprocess(
    config: dict,
    out_dir: str | None = None,
    *,
    progress: Progress | None = None,
    progress_every: float = 0.5,
    should_stop: Callable[[], bool] | None = None,
    split_hosts: bool = False,
    resume: bool = False,
) -> dict:
    """Run ``config`` (a full or partial run config) to the end; returns the summary dict.

    ``out_dir`` None records into a temporary directory that is removed afterwards.
    ``progress(info)`` is called about every ``progress_every`` wall seconds.
    With ``world.checkpoint_every`` > 0 the run checkpoints into ``out_dir``
    (``world.checkpoint``); ``resume=True`` goes on from ``out_dir``'s checkpoint, which must be
    of this same run (:func:`resumable`; else CheckpointError). The summary's ``wall_seconds``
    adds the earlier sessions' (so does ``cpu_seconds``, this process's CPU time) and
    ``resumed`` says how many times the run was resumed.
    """
    cfg = resolve(config)
    restore, head, wall0, cpu0, resumed = None, None, 0.0, 0.0, 0
    if resume:
        if out_dir is None:
            raise checkpoint.CheckpointError("resume: no out dir to resume from")
        head = checkpoint.header(out_dir)
        if not checkpoint.same_run(head["config"], _layout(cfg, split_hosts)):
            raise checkpoint.CheckpointError(
                f"{os.path.join(out_dir, checkpoint.FILE)}: the checkpoint of another run; "
                "accepted: the config the run was started with")
        restore = checkpoint.load(out_dir)
        wall0, resumed = float(head["wall"]), int(head["resumed"]) + 1
        cpu0 = float(head.get("cpu", 0.0))
        cfg = {**cfg, "run": head["config"]["run"]}
        with contextlib.suppress(FileNotFoundError):  # an interrupted session's
            os.remove(os.path.join(out_dir, "summary.json"))
    elif out_dir is not None:
        checkpoint.remove(out_dir)  # a fresh run holds no one else's
    # the code the run goes on with, noted where it changes: a resumed run says so
    sources = checkpoint.run_sources(out_dir, head) if cfg["world"]["checkpoint_every"] > 0 else []
    with inprocess_swarm(cfg, out_dir, split_hosts=split_hosts, restore=restore) as (core, hosts, recorder):
        t0, c0 = _time.perf_counter(), _time.process_time()
        last = t0
        completed, reason = False, "interrupted"
        try:
            while True:
                end = core.finished()
                if end is not None:
                    completed, reason = end
                    break
                if should_stop is not None and should_stop():
                    break
                lockstep(core, hosts)
                if core.checkpoint_due():
                    core, new = checkpoint.save(out_dir, core, hosts, resumed=resumed,
                                                wall=wall0 + _time.perf_counter() - t0,
                                                cpu=cpu0 + _time.process_time() - c0,
                                                sources=sources)
                    hosts.clear()  # the dict the context manager stops on exit
                    hosts.update(new)
                now = _time.perf_counter()
                if progress is not None and now - last >= progress_every:
                    last = now
                    progress(core.progress(wall0 + now - t0))
        finally:
            core.record()
            summary = core.summary(completed, reason, wall0 + _time.perf_counter() - t0)
            # this process's CPU time (all of it is the run's): comparable across sessions
            # of a resumed run and beside other work, where wall time is not
            summary["cpu_seconds"] = round(cpu0 + _time.process_time() - c0, 3)
            if resumed:
                summary["resumed"] = resumed
            if len(sources) > 1:  # resumed with other code than it started with
                summary["sources"] = sources
            summary = recorder.finish(summary)
            if reason != "interrupted" and out_dir is not None:
                # an ended run is not gone on from: its checkpoint would only take room
                checkpoint.remove(out_dir)
    return summary
