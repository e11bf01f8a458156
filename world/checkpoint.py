"""Checkpoints of a lockstep run: save the whole run every ``world.checkpoint_every`` simulated
seconds, resume it after an interruption, and get the same trajectory either way.

At a checkpoint step (after the physics step) an in-process run pickles its whole state, the
world core without its recorder and every host with its robots' scripts, to
``checkpoint.pkl`` in the out dir (atomically, with the recording's length at that step), and
goes on from the *unpickled* copy, as a resumed run does. A pickle round trip is not quite the
identity (pymunk restores a space's contacts but not all of its solver's cached state), so
going through the same round trip in both cases is what makes a run interrupted and resumed
bit-identical to one that ran straight through. A distributed world (its hosts are other
processes) round-trips its physics at the same steps, so its trajectory stays the in-process
one. ``world.checkpoint_every = 0`` (the default): no checkpoints, no round trips.

A distributed lockstep run checkpoints too, in shares: at a checkpoint step every host
process pickles its host core into ``checkpoint.<host>.part`` before it answers that step
(``runtime.platform.shares.save_part``: the file's format is there, the part a host process
needs), so the world, once it holds every answer, finds every share and writes
``checkpoint.pkl`` with the shares embedded as they are (:func:`save_distributed`). The file
reads as an in-process one (:func:`load`: the same run, resumed in this process with the
hosts of its config), and a resumed run of processes reads only its part of it
(:func:`load_core` in the world, ``runtime.platform.shares.load_share`` in each host). The shares are files in the
out dir: hosts whose directory the world does not see (another machine) write none there,
and the world then skips the checkpoint, saying so.

The file holds Python objects: load only checkpoints you wrote (pickle runs code on load).
It names the versions it was written with; resuming under others is refused, since pymunk
refuses a space of another version and numpy's random streams may differ.
"""
from __future__ import annotations

import contextlib
import gc
import json
import os
import pickle
from typing import Any, Iterable

import pymunk

from runtime.platform.shares import (FILE, FORMAT, CheckpointError, Embedded,  # noqa: F401
                                     load_share, load_state, open_checkpoint, part_path, pickled,
                                     read_header, read_part, runtime_versions, save_part,
                                     write_file)

PROCESSES = "processes"  # the header's "mode" of a distributed run's checkpoint (else in-process)


def versions() -> dict[str, str]:
    """The library versions a checkpoint's objects depend on."""
    return {**runtime_versions(), "pymunk": pymunk.version}


def _replaced() -> None:
    # The old state is garbage now, but the swarm's set-up was frozen (runtime.platform.idlegc):
    # frozen objects are never collected, so collect them and freeze the new state instead.
    gc.unfreeze()
    gc.collect()
    gc.freeze()


def roundtrip_physics(core: Any) -> None:
    """The distributed world's checkpoint: its physics through the same pickle round trip an
    in-process checkpoint puts it through."""
    core.physics = pickle.loads(pickle.dumps(core.physics, protocol=pickle.HIGHEST_PROTOCOL))


def _run_pickled(core: Any, hosts: dict) -> bytes:
    """The world core (without its recorder, which stays with the run) and ``hosts``."""
    recorder = core.recorder
    core.recorder = None
    try:
        return pickled({"core": core, "hosts": hosts}, core.t)
    finally:
        core.recorder = recorder


def _header(core: Any, recorder: Any, *, wall: float, cpu: float, resumed: int,
            sources: list | None) -> dict:
    return {"format": FORMAT, "step": core.t, "config": core.config, "wall": float(wall),
            "cpu": float(cpu), "sources": list(sources or []),
            "resumed": int(resumed), "versions": versions(),
            "recording": None if recorder is None else recorder.position()}


def save(out_dir: str | None, core: Any, hosts: dict, *, wall: float, resumed: int,
         cpu: float = 0.0, sources: list | None = None) -> tuple[Any, dict]:
    """Checkpoint an in-process run at the core's current step: returns the world core and
    hosts to go on with (the unpickled copies; ``core.recorder`` carried over). With
    ``out_dir`` None nothing is written, but the run still goes through the round trip.
    ``sources``: the code fingerprints (``world.environment.source``) the run has run with,
    one per change, first its own."""
    recorder = core.recorder
    blob = _run_pickled(core, hosts)
    if out_dir is not None:
        write_file(os.path.join(out_dir, FILE),
               _header(core, recorder, wall=wall, cpu=cpu, resumed=resumed, sources=sources), blob)
    state = pickle.loads(blob)
    del blob
    new = state["core"]
    new.recorder = recorder
    _replaced()
    return new, state["hosts"]


def run_sources(out_dir: str | None, head: dict | None) -> list[dict]:
    """The code fingerprints (``world.environment.source``) a checkpointed run has run with,
    one per change, first its own, this code last: from ``head`` (the checkpoint gone on
    from; None for a fresh run), else from the run's ``config.json``."""
    from world.environment import source

    sources = list((head or {}).get("sources") or (_started_with(out_dir) if head else []))
    here = source()
    if not sources or sources[-1].get("sha256") != here["sha256"]:
        sources.append(here)
    return sources


def _started_with(out_dir: str | None) -> list[dict]:
    """The code a run started with, from its ``config.json`` (a checkpoint that does not name
    it); empty if the file does not say."""
    if out_dir is None:
        return []
    try:
        with open(os.path.join(out_dir, "config.json")) as f:
            src = json.load(f)["environment"]["source"]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    return [src] if isinstance(src, dict) and "sha256" in src else []


# ---- a distributed run's checkpoint, in shares ---------------------------------------------

def save_distributed(out_dir: str, core: Any, hosts: list[str], *, wall: float, cpu: float,
                     resumed: int, sources: list | None = None) -> str | None:
    """The world's side of a distributed checkpoint at the core's step: ``checkpoint.pkl``
    with the world core and every host's share of this step embedded (``cpu``: the world's
    CPU s, the shares' are added); the shares are removed. Returns None, or why nothing was
    written (a host's share missing or of another step: the checkpoint before stays)."""
    shares = {}
    for name in hosts:
        try:
            head, blob = read_part(out_dir, name)
        except CheckpointError as exc:
            return f"host {name}'s share: {exc}"
        if head.get("step") != core.t:
            return f"host {name}'s share is of step {head.get('step')}, not {core.t}"
        shares[name] = Embedded(blob)
        cpu += float(head.get("cpu", 0.0))
    blob = _run_pickled(core, shares)
    header = _header(core, core.recorder, wall=wall, cpu=cpu, resumed=resumed, sources=sources)
    write_file(os.path.join(out_dir, FILE), {**header, "mode": PROCESSES}, blob)
    remove(out_dir, hosts, shares_only=True)
    return None


def remove(out_dir: str, hosts: Iterable[str] = (), shares_only: bool = False) -> None:
    """``out_dir``'s checkpoint (unless ``shares_only``) and these hosts' shares: an ended
    run is not gone on from, a fresh one holds no one else's."""
    paths = [part_path(out_dir, h) for h in hosts]
    for path in paths if shares_only else [os.path.join(out_dir, FILE), *paths]:
        with contextlib.suppress(FileNotFoundError):
            os.remove(path)


def header(out_dir: str) -> dict:
    """The header of ``out_dir``'s checkpoint (config, step, wall and CPU seconds so far,
    recording length, versions) without loading the run's state; raises CheckpointError."""
    f, path = open_checkpoint(out_dir)
    with f:
        return read_header(f, path)


def load(out_dir: str) -> tuple[dict, Any, dict]:
    """``(header, core, hosts)`` of ``out_dir``'s checkpoint (``core.recorder`` is None: the
    caller reopens the recording at ``header["recording"]``); raises CheckpointError."""
    head, state = load_state(out_dir, versions())
    return head, state["core"], state["hosts"]


def load_core(out_dir: str) -> tuple[dict, Any]:
    """``(header, world core)`` of ``out_dir``'s checkpoint, the hosts' shares of a
    distributed one left pickled; raises CheckpointError."""
    head, state = load_state(out_dir, versions(), shares_left_pickled=True)
    return head, state["core"]


def load_host(out_dir: str, name: str) -> Any:
    """Host ``name``'s host core from ``out_dir``'s checkpoint; raises CheckpointError."""
    return load_share(out_dir, name, versions())


def same_run(a: dict, b: dict) -> bool:
    """Whether two resolved run configs describe the same run: all but the run id (which
    ``world.config.resolve`` draws at random when a config does not set it), the
    ``environment`` a ``config.json`` names and the zenoh endpoints (the world's, each
    host's ``connect``): where and how it ran, not what."""
    def what(c: dict) -> dict:
        out = {k: v for k, v in c.items() if k not in ("run", "environment", "zenoh")}
        if isinstance(out.get("hosts"), list):
            out["hosts"] = [{k: v for k, v in h.items() if k != "connect"}
                            if isinstance(h, dict) else h for h in out["hosts"]]
        return out
    return what(a) == what(b)
