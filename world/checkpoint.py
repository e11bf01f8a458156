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

The file holds Python objects: load only checkpoints you wrote (pickle runs code on load).
It names the versions it was written with; resuming under others is refused, since pymunk
refuses a space of another version and numpy's random streams may differ.
"""
from __future__ import annotations

import gc
import os
import pickle
import platform
from typing import Any

import numpy as np
import pymunk

FILE = "checkpoint.pkl"
FORMAT = 1


class CheckpointError(RuntimeError):
    """A checkpoint cannot be written or resumed; the message says why."""


def versions() -> dict[str, str]:
    """The library versions a checkpoint's objects depend on."""
    return {"python": platform.python_version(), "numpy": np.__version__,
            "pymunk": pymunk.version}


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


def save(out_dir: str | None, core: Any, hosts: dict, *, wall: float, resumed: int,
         cpu: float = 0.0, sources: list | None = None) -> tuple[Any, dict]:
    """Checkpoint an in-process run at the core's current step: returns the world core and
    hosts to go on with (the unpickled copies; ``core.recorder`` carried over). With
    ``out_dir`` None nothing is written, but the run still goes through the round trip.
    ``sources``: the code fingerprints (``world.environment.source``) the run has run with,
    one per change, first its own."""
    recorder = core.recorder
    core.recorder = None
    try:
        blob = pickle.dumps({"core": core, "hosts": hosts}, protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, TypeError, AttributeError) as exc:
        raise CheckpointError(f"checkpoint at step {core.t}: the run's state does not pickle "
                              f"({exc}); accepted: scripts holding picklable values (listeners "
                              "as methods, not lambdas or local functions)") from None
    finally:
        core.recorder = recorder
    if out_dir is not None:
        header = {"format": FORMAT, "step": core.t, "config": core.config, "wall": float(wall),
                  "cpu": float(cpu), "sources": list(sources or []),
                  "resumed": int(resumed), "versions": versions(),
                  "recording": None if recorder is None else recorder.position()}
        path = os.path.join(out_dir, FILE)
        tmp = f"{path}.{os.getpid()}.tmp"
        with open(tmp, "wb") as f:
            pickle.dump(header, f, protocol=pickle.HIGHEST_PROTOCOL)
            f.write(blob)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    state = pickle.loads(blob)
    del blob
    new = state["core"]
    new.recorder = recorder
    _replaced()
    return new, state["hosts"]


def _read_header(f: Any, path: str) -> dict:
    """The header at the start of the open checkpoint ``f``; raises CheckpointError."""
    try:
        head = pickle.load(f)
    except (pickle.UnpicklingError, EOFError, ValueError) as exc:
        raise CheckpointError(f"{path}: not a checkpoint ({exc})") from None
    if not isinstance(head, dict) or head.get("format") != FORMAT:
        raise CheckpointError(f"{path}: checkpoint format {head.get('format') if isinstance(head, dict) else '?'}; "
                              f"accepted: format {FORMAT}")
    return head


def _open(out_dir: str) -> tuple[Any, str]:
    path = os.path.join(out_dir, FILE)
    try:
        return open(path, "rb"), path
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no checkpoint; accepted: the out dir of a run with "
                              "world.checkpoint_every > 0") from None


def header(out_dir: str) -> dict:
    """The header of ``out_dir``'s checkpoint (config, step, wall and CPU seconds so far,
    recording length, versions) without loading the run's state; raises CheckpointError."""
    f, path = _open(out_dir)
    with f:
        return _read_header(f, path)


def load(out_dir: str) -> tuple[dict, Any, dict]:
    """``(header, core, hosts)`` of ``out_dir``'s checkpoint (``core.recorder`` is None: the
    caller reopens the recording at ``header["recording"]``); raises CheckpointError."""
    f, path = _open(out_dir)
    with f:
        head = _read_header(f, path)
        now = versions()
        if head.get("versions") != now:
            diff = ", ".join(f"{k} {head.get('versions', {}).get(k)} (here {v})"
                             for k, v in now.items() if head.get("versions", {}).get(k) != v)
            raise CheckpointError(f"{path}: written with {diff}; accepted: the same versions")
        # a .py script's module is registered under a name made from its path: load every
        # script first so the pickle finds their classes
        from runtime.platform.hostcore import ScriptError, load_script

        for spec in sorted({r["script"] for r in head["config"]["robots"]}):
            try:
                load_script(spec)
            except ScriptError as exc:
                raise CheckpointError(f"{path}: {exc}") from None
        state = pickle.load(f)
    return head, state["core"], state["hosts"]


def same_run(a: dict, b: dict) -> bool:
    """Whether two resolved run configs describe the same run (the run id aside, which
    ``world.config.resolve`` draws at random when a config does not set it)."""
    return {k: v for k, v in a.items() if k != "run"} == {k: v for k, v in b.items() if k != "run"}
