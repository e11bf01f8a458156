"""The transport-free part of a robot host: a set of VMs stepped by the world's state.

A host (``runtime.platform.host``, one OS process) and the in-process driver (``world.inprocess``) both
hold a :class:`HostCore`: it builds the VMs of its robots from the run config, routes the
world's :class:`~runtime.platform.wire.StateBatch` into its robots' :class:`~runtime.platform.wire.TickBatch`
(neighbour tables and inboxes, by the run's :class:`~runtime.medium.Medium`: ``view``), turns
that into one ``TickIn`` per VM (in robot id order), steps them and gathers their
``TickOut``s into one :class:`~runtime.platform.wire.ActBatch`. Nothing here imports zenoh.

Scripts are named ``"package.module:Class"`` or ``"path/to/file.py"`` (the file's only
``Script`` subclass) or ``"path/to/file.py:Class"``.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import math
import os
import sys
import traceback
from typing import Any

import numpy as np

from runtime.medium import Medium
from runtime.neighbors import relative_xy
from runtime.robot import Deferred, resolve
from runtime.platform.wire import ActBatch, StateBatch, TickBatch


class ScriptError(ValueError):
    """A script spec that cannot be loaded (one-line message)."""


def load_script(spec: str) -> type:
    """The ``Script`` subclass named by ``spec`` ("module:Class", "file.py" or "file.py:Class")."""
    from runtime import Script

    if not isinstance(spec, str) or not spec:
        raise ScriptError("script: expected 'module:Class' or a path to a .py file")
    path, _, name = spec.partition(":") if not spec.endswith(".py") else (spec, "", "")
    if path.endswith(".py"):
        if not os.path.isfile(path):
            raise ScriptError(f"script: file {path!r} not found")
        # One module per file (not per basename: two users' "robot.py" must not collide).
        mod_name = "_smartswarm_script_" + hashlib.sha1(os.path.abspath(path).encode()).hexdigest()[:12]
        if mod_name in sys.modules:
            module = sys.modules[mod_name]
        else:
            sp = importlib.util.spec_from_file_location(mod_name, path)
            module = importlib.util.module_from_spec(sp)  # type: ignore[arg-type]
            sys.modules[mod_name] = module
            try:
                sp.loader.exec_module(module)  # type: ignore[union-attr]
            except Exception as exc:
                del sys.modules[mod_name]
                raise ScriptError(f"script: {path}: {type(exc).__name__}: {exc}") from None
    else:
        if not name:
            raise ScriptError(f"script: {spec!r} is not 'module:Class' or a .py file")
        try:
            module = importlib.import_module(path)
        except ImportError as exc:
            raise ScriptError(f"script: cannot import {path!r}: {exc}") from None
    if name:
        cls = getattr(module, name, None)
        if not (isinstance(cls, type) and issubclass(cls, Script)):
            raise ScriptError(f"script: {spec!r} does not name a runtime.Script subclass")
        return cls
    found = [
        v for v in vars(module).values()
        if isinstance(v, type) and issubclass(v, Script) and v is not Script
        and v.__module__ == module.__name__
    ]
    if len(found) != 1:
        raise ScriptError(f"script: {spec!r} defines {len(found)} Script subclasses; name one with ':Class'")
    return found[0]


class HostCore:
    """The VMs of one host, in robot id order.

    ``robots`` are the run config's robot entries for this host; ``seed`` the run seed;
    ``medium`` the run's radio (:meth:`Medium.of_run`; the default: 4 m, lossless, exact).
    """

    def __init__(self, name: str, robots: list[dict], *, seed: int,
                 medium: Medium | None = None) -> None:
        from runtime.vm import VM

        self.name = name
        self.robots = sorted(robots, key=lambda r: int(r["id"]))
        self.ids = np.array([int(r["id"]) for r in self.robots], dtype=np.int32)
        self.vms: list[Any] = []
        for r in self.robots:
            cls = load_script(r["script"])
            self.vms.append(
                VM(
                    int(r["id"]),
                    cls(),
                    role=str(r.get("role", "worker")),
                    seed=int(seed),
                    params=dict(r.get("params") or {}),
                    localization=bool(r.get("localization", False)),
                )
            )
        for vm in self.vms:
            vm.defer = True  # goto_by commands computed per law for all the robots (step)
            vm.shared_decode = len(self.vms) > 1  # alone, a VM hears each packet once
        self._rids = self.ids.tolist()
        self.medium = medium if medium is not None else Medium(seed=int(seed))
        self._localized = np.array([bool(r.get("localization")) for r in self.robots], dtype=bool)
        self._state_ids: bytes | None = None  # the state's ids the rows were found in
        self._rows = np.zeros(0, np.int64)         # this host's robots' rows in the state
        self._by_id = {int(i): vm for i, vm in zip(self.ids, self.vms)}
        self.started = False

    def start(self) -> None:
        for vm in self.vms:
            vm.start()
        self.started = True

    def stop(self) -> None:
        if not self.started:
            return
        self.started = False
        for vm in self.vms:
            try:
                vm.stop()
            except Exception:  # destroy() of one script must not keep the others alive
                traceback.print_exc()

    def snapshot(self, robot_id: int) -> dict | None:
        vm = self._by_id.get(int(robot_id))
        return None if vm is None else vm.snapshot()

    def _rows_in(self, ids: np.ndarray) -> np.ndarray:
        key = ids.tobytes()  # the world's robots: the same every step (a bytes compare)
        if key != self._state_ids:
            rows = np.minimum(np.searchsorted(ids, self.ids), max(len(ids) - 1, 0))
            if not len(ids) or not np.array_equal(ids[rows], self.ids):
                raise ValueError(f"tick.ids: robots of host {self.name} missing from the world's state")
            self._state_ids, self._rows = key, rows.astype(np.int64)
        return self._rows

    def lost(self, state: StateBatch) -> bool:
        """True if every robot of this host is among the state's lost robots."""
        return bool(state.dead) and set(self._rids) <= set(state.dead)

    def view(self, state: StateBatch) -> TickBatch:
        """This host's robots' tick: poses (NaN rows for robots without localization),
        neighbour tables and inboxes, routed from the world's ``state``. Raises ``ValueError``
        if the state lacks some robot of this host."""
        rows = self._rows_in(state.ids)
        n = len(state.ids)
        sending = np.zeros(n, dtype=bool)
        sending[state.send] = True
        alive = ~np.isin(state.ids, state.dead) if state.dead else None
        r = self.medium.routes(state.ids, state.xy, state.theta, sending, step=state.t,
                               rows=rows, alive=alive)
        # Each packet this host's robots hear, once (by sender id); per robot indices into it.
        slot = np.searchsorted(state.send, r.send[r.heard])  # into state.packets
        if len(rows) == 1:  # one receiver: its packets are distinct and in order already
            uniq, inbox_idx = slot, np.arange(len(slot), dtype=np.int32)
            inbox_off = np.array([0, len(slot)], np.int64)
        else:
            used = np.zeros(len(state.send), dtype=bool)
            used[slot] = True
            uniq = np.flatnonzero(used)
            inbox_idx = (np.cumsum(used, dtype=np.int32) - 1)[slot]
            hc = np.zeros(len(r.heard) + 1, np.int64)
            np.cumsum(r.heard, out=hc[1:])
            inbox_off = hc[r.off]
        pose = np.empty((len(rows), 3), np.float32)
        pose[:, :2] = state.xy[rows]
        pose[:, 2] = state.theta[rows]
        pose[~self._localized] = np.nan
        pk = state.packets
        return TickBatch(state.t, state.time, self.ids, pose, dead=state.dead, stop=state.stop,
                         nbr_off=r.off, nbr_ids=r.nbr_ids, nbr_dist=r.nbr_dist, nbr_azi=r.nbr_azi,
                         packets=[pk[j] for j in uniq.tolist()], inbox_off=inbox_off,
                         inbox_idx=inbox_idx)

    def step(self, tick: TickBatch) -> ActBatch:
        """Run every VM for ``tick`` and gather the answers."""
        from runtime.vm import TickIn

        if not np.array_equal(tick.ids, self.ids):
            raise ValueError(f"tick.ids: {tick.ids.tolist()} are not host {self.name}'s robots")
        n = len(self.vms)
        cmds: list[tuple[float, float]] = [_ZERO] * n
        pkt: list[bytes | None] = [None] * n
        status: list[dict | None] = [None] * n
        events: list[list[Any]] = []
        done: list[list[Any]] = []
        errors: list[list[Any]] = []
        poses = tick.pose.tolist()
        dead = list(tick.dead)
        # Per robot: views of the flat neighbour arrays and the shared packet objects (one
        # decoded copy per packet per host, so the VMs' packet cache hashes each only once).
        no = tick.nbr_off.tolist()
        io = tick.inbox_off.tolist()
        heard = tick.inbox_idx.tolist()
        pkts = tick.packets
        nbr_ids, nbr_dist, nbr_azi = tick.nbr_ids, tick.nbr_dist, tick.nbr_azi
        nbr_xy = relative_xy(nbr_dist, nbr_azi)  # one call for the host, not one per robot
        t, time = tick.t, tick.time
        isnan = math.isnan
        for k, vm in enumerate(self.vms):
            p = poses[k]
            a, b = no[k], no[k + 1]
            tin = TickIn(t, time, None if isnan(p[0]) else (p[0], p[1], p[2]),
                         nbr_ids[a:b], nbr_dist[a:b], nbr_azi[a:b],
                         [pkts[j] for j in heard[io[k]:io[k + 1]]], dead, nbr_xy[a:b])
            try:
                out = vm.tick(tin)
            except Exception:  # a VM bug: report it, command zero, keep the others going
                errors.append([self._rids[k], traceback.format_exc()])
                continue
            cmds[k] = out.cmd
            pkt[k] = out.packet
            status[k] = out.status
            if out.events:
                rid = self._rids[k]
                events.extend([rid, kind, dict(fields)] for kind, fields in out.events)
            if out.done is not None:
                done.append([self._rids[k], str(out.done)])
            if out.error is not None:
                errors.append([self._rids[k], str(out.error)])
        # the goto_by commands, each law once for all the robots that used it
        pending = [k for k, c in enumerate(cmds) if type(c) is Deferred]
        if pending:
            for k, (c, error) in zip(pending, resolve([cmds[k] for k in pending])):
                cmds[k] = _ZERO if c is None else c
                if error is not None:
                    self.vms[k].stats["errors"] += 1
                    errors.append([self._rids[k], f"robot {self._rids[k]}: {error}"])
        # one conversion for the host (float64 -> float32, as row by row)
        cmd = np.array(cmds, dtype=np.float32).reshape(n, 2)
        return ActBatch(tick.t, self.name, self.ids, cmd, pkt, status, events, done, errors)


_ZERO = (0.0, 0.0)
