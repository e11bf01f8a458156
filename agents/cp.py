"""The workers' control parameters (CP) as they travel in the virtual stigmergy.

Guides put, workers read every step. Distances in m; ``mode`` is one of :data:`MODES`.
``fov`` is the value the guides set; workers add their own margin (docs/algorithm.md).
"""
from __future__ import annotations

from typing import Any

CP_STIGMERGY = 1          # stigmergy id shared by every robot
KEYS = ("density", "fov", "mode", "rfov")
MODES = ("loose", "shape", "rigid")


def read_cp(stig: Any) -> dict | None:
    """The four CPs from a stigmergy replica, or None while any is still unknown."""
    out = {}
    for k in KEYS:
        v = stig.get(k)
        if v is None:
            return None
        out[k] = v
    if out["mode"] not in MODES:
        return None
    return out


class CPReader:
    """:func:`read_cp` of one replica, read again only when the replica changed (its
    ``changes`` count): a worker reads the CPs every step, they change a few times a run.
    The dict returned is shared between steps: read it, do not modify it."""

    def __init__(self, stig: Any) -> None:
        self.stig = stig
        self._seen = -1
        self._cp: dict | None = None

    def read(self) -> dict | None:
        n = self.stig.changes
        if self._cp is None or n != self._seen:
            # unknown keys are asked for on every read (Stigmergy.get), so None is not kept
            self._cp = read_cp(self.stig)
            self._seen = n
        return self._cp


def put_cp(stig: Any, **values: Any) -> None:
    """Put the given CPs; unchanged values are skipped so they do not re-flood."""
    for k, v in values.items():
        if k not in KEYS:
            raise ValueError(f"cp: unknown key {k!r}; accepted: {', '.join(KEYS)}")
        if stig.get(k) != v:
            stig.put(k, v)
