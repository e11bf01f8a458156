"""The checkpoint file's format, and a host process's share of a lockstep checkpoint.

``world.checkpoint`` writes and reads whole checkpoints; this module holds what both it and
a host process (``runtime.platform.host``, which has no world) need: the file's layout (a
pickled header, then the pickled run ``{"core": ..., "hosts": {name: ...}}``), the share a
host writes at a checkpoint step (``checkpoint.<host>.part``: a header and its host core
pickled), the embedding of a share unopened in the world's file (:class:`Embedded`: unpickling
the file unpickles it), and the partial read that leaves shares pickled (:func:`load_state`
with ``shares_left_pickled=True``), so a resumed host unpickles its own robots only.

The files hold Python objects: load only checkpoints you wrote (pickle runs code on load).
"""
from __future__ import annotations

import os
import pickle
import platform
from typing import Any

import numpy as np

from runtime.platform.idlegc import paused

FILE = "checkpoint.pkl"
FORMAT = 1


class CheckpointError(RuntimeError):
    """A checkpoint cannot be written or resumed; the message says why."""


def runtime_versions() -> dict[str, str]:
    """The library versions a host core's objects depend on (the world adds its physics')."""
    return {"python": platform.python_version(), "numpy": np.__version__}


def checkpoint_steps(config: dict) -> int:
    """Steps between checkpoints of the run ``config`` (``world.checkpoint_every`` over
    ``dt``, at least one; 0: none): the world and every host count the same steps."""
    every = float(config["world"].get("checkpoint_every", 0.0))
    return max(1, round(every / float(config["dt"]))) if every > 0 else 0


def checkpoint_at(steps_done: int, every: int) -> bool:
    """Whether the run checkpoints once ``steps_done`` steps are done (``every``:
    :func:`checkpoint_steps`)."""
    return every > 0 and steps_done % every == 0


def pickled(state: Any, step: int) -> bytes:
    """``state`` pickled; CheckpointError naming the cause if it does not pickle."""
    try:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, TypeError, AttributeError) as exc:
        raise CheckpointError(f"checkpoint at step {step}: the run's state does not pickle "
                              f"({exc}); accepted: scripts holding picklable values (listeners "
                              "as methods, not lambdas or local functions)") from None


def write_file(path: str, header: dict, blob: bytes) -> None:
    """``header`` then ``blob`` into ``path``, atomically (a reader sees the old file or this)."""
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "wb") as f:
        pickle.dump(header, f, protocol=pickle.HIGHEST_PROTOCOL)
        f.write(blob)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def part_path(out_dir: str, host: str) -> str:
    """Where host ``host`` puts its share of a checkpoint."""
    return os.path.join(out_dir, f"checkpoint.{host}.part")


def save_part(out_dir: str, name: str, step: int, host: Any, cpu: float) -> None:
    """Host process ``name``'s share of the checkpoint at ``step`` (the steps done): its host
    core after that many steps and the CPU s the process spent on the run; written before
    the host answers the step (so a world holding every answer finds every share)."""
    write_file(part_path(out_dir, name), {"format": FORMAT, "step": int(step), "host": name,
                                          "cpu": float(cpu)}, pickled(host, step))


def read_part(out_dir: str, name: str) -> tuple[dict, bytes]:
    """Host ``name``'s share as :func:`save_part` wrote it: (header, its pickled host core);
    raises CheckpointError."""
    path = part_path(out_dir, name)
    try:
        with open(path, "rb") as f:
            return read_header(f, path), f.read()
    except OSError as exc:
        raise CheckpointError(f"{path}: {exc.strerror or exc}") from None


def load_embedded(blob: bytes) -> Any:
    return pickle.loads(blob)


class Embedded:
    """A host's share as its process pickled it, embedded whole: unpickling the checkpoint
    unpickles the share (:func:`load_embedded`), so the file reads as an in-process one."""

    __slots__ = ("blob",)

    def __init__(self, blob: bytes) -> None:
        self.blob = blob

    def __reduce__(self) -> tuple:
        return load_embedded, (self.blob,)


class Deferred:
    """A share left pickled by a partial read (:func:`load_state`)."""

    def __init__(self, blob: bytes) -> None:
        self.blob = blob

    def load(self) -> Any:
        with paused():
            return pickle.loads(self.blob)


class _SharesLeftPickled(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if module == __name__ and name == "load_embedded":
            return Deferred
        return super().find_class(module, name)


def read_header(f: Any, path: str) -> dict:
    """The header at the start of the open checkpoint ``f``; raises CheckpointError."""
    try:
        head = pickle.load(f)
    except (pickle.UnpicklingError, EOFError, ValueError) as exc:
        raise CheckpointError(f"{path}: not a checkpoint ({exc})") from None
    if not isinstance(head, dict) or head.get("format") != FORMAT:
        raise CheckpointError(f"{path}: checkpoint format {head.get('format') if isinstance(head, dict) else '?'}; "
                              f"accepted: format {FORMAT}")
    return head


def open_checkpoint(out_dir: str) -> tuple[Any, str]:
    """The open checkpoint file of ``out_dir`` and its path; raises CheckpointError."""
    path = os.path.join(out_dir, FILE)
    try:
        return open(path, "rb"), path
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no checkpoint; accepted: the out dir of a run with "
                              "world.checkpoint_every > 0") from None


def load_state(out_dir: str, versions: dict[str, str], *,
               shares_left_pickled: bool = False) -> tuple[dict, dict]:
    """``(header, {"core", "hosts"})`` of ``out_dir``'s checkpoint, refused (CheckpointError)
    if it was written with other ``versions`` than these; ``shares_left_pickled``: the
    embedded shares of a distributed run's come as :class:`Deferred`."""
    f, path = open_checkpoint(out_dir)
    with f:
        head = read_header(f, path)
        was = head.get("versions") or {}
        if any(was.get(k) != v for k, v in versions.items()):
            diff = ", ".join(f"{k} {was.get(k)} (here {v})"
                             for k, v in versions.items() if was.get(k) != v)
            raise CheckpointError(f"{path}: written with {diff}; accepted: the same versions")
        # a .py script's module is registered under a name made from its path: load every
        # script first so the pickle finds their classes
        from runtime.platform.hostcore import ScriptError, load_script

        for spec in sorted({r["script"] for r in head["config"]["robots"]}):
            try:
                load_script(spec)
            except ScriptError as exc:
                raise CheckpointError(f"{path}: {exc}") from None
        with paused():  # millions of new objects, none garbage: no collection among them
            state = (_SharesLeftPickled if shares_left_pickled else pickle.Unpickler)(f).load()
    return head, state


def load_share(out_dir: str, name: str, versions: dict[str, str] | None = None) -> Any:
    """Host ``name``'s host core from ``out_dir``'s checkpoint (the other hosts' shares are
    not unpickled); raises CheckpointError."""
    _, state = load_state(out_dir, runtime_versions() if versions is None else versions,
                          shares_left_pickled=True)
    hosts = state["hosts"]
    if name not in hosts:
        raise CheckpointError(f"{os.path.join(out_dir, FILE)}: no host {name!r}; accepted: "
                              f"{', '.join(sorted(hosts))}")
    share = hosts[name]
    return share.load() if isinstance(share, Deferred) else share
