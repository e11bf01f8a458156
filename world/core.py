"""The world's lockstep core: physics + recording, one step at a time.

:class:`WorldCore` knows nothing of zenoh. Each step ``t`` it hands out one
:class:`~runtime.platform.wire.StateBatch` for every host (every robot's pose and the packets sent at
step ``t - 1``; each host routes its own robots from it with the run's
:class:`runtime.medium.Medium`, the packets of step ``t - 1`` with the poses of step ``t``: one
hop per step), then takes every host's :class:`~runtime.platform.wire.ActBatch` (or ``None`` for a host
that missed the deadline: its robots get a zero command and send nothing; if that act comes
later, what it reports is recorded at its own step, :meth:`WorldCore.late`), records and steps
physics by ``dt``.

Everything is ordered by robot id, so the result does not depend on how robots are spread
over hosts. Lost robots (their host died) stay in the world as obstacles, are neither heard
nor perceived, and are listed in every later tick's ``dead``.
"""
from __future__ import annotations

import math

import numpy as np

from runtime.platform.shares import checkpoint_at, checkpoint_steps
from runtime.platform.wire import ActBatch, StateBatch
from world.physics import Physics
from world.recording import Recorder


class WorldCore:
    """Lockstep world for a validated run config (see :func:`world.config.validate`)."""

    MISSED_KEPT = 1024   # missed (host, step) acts whose late reports are still recorded
    _missed: set | None = None   # (host, step) of acts missed; a class default: older checkpoints

    def __init__(self, config: dict, recorder: Recorder | None = None) -> None:
        w = config["world"]
        self.config = config
        self.dt = float(config["dt"])
        self.max_steps = int(math.ceil(float(config["max_time"]) / self.dt - 1e-9))
        self.record_every = int(w["record_every"])
        self.checkpoint_steps = checkpoint_steps(config)
        robots = sorted(config["robots"], key=lambda r: int(r["id"]))
        self.robots = robots
        self.ids = np.array([int(r["id"]) for r in robots], dtype=np.int32)
        self.n = len(robots)
        self.index = {int(i): k for k, i in enumerate(self.ids)}
        self.roles = [str(r["role"]) for r in robots]
        self.localized = np.array([bool(r.get("localization")) for r in robots])
        self.hosts: dict[str, np.ndarray] = {
            h["name"]: np.array(sorted(self.index[int(i)] for i in h["robots"]), dtype=np.int64)
            for h in config["hosts"]
        }
        xy = np.array([[float(r["x"]), float(r["y"])] for r in robots]).reshape(-1, 2)
        theta = np.array([float(r["theta"]) for r in robots])
        self.physics = Physics(
            xy, theta, model=w["model"], radius=float(w["radius"]), vmax=float(w["vmax"]), dt=self.dt
        )
        self.recorder = recorder
        self.finish_roles = set(config.get("finish_roles") or [])
        self.finishers = {int(self.ids[k]) for k in range(self.n) if self.roles[k] in self.finish_roles}
        # A status change of these robots records a frame: the finishing roles' statuses are
        # the run's phases (the metrics' exact times); every robot's when no role finishes.
        # Other robots' changes (a worker's mode) are events only, or 1000 workers would
        # write a frame at nearly every step.
        self.frame_on_status = [not self.finish_roles or r in self.finish_roles for r in self.roles]
        self.t = 0
        self.dead: set[int] = set()
        self.done: dict[int, str] = {}
        self.status: list[dict] = [{} for _ in range(self.n)]
        self.errors = 0
        self.deadline_misses = 0
        self._live = dict.fromkeys(self.hosts)  # ordered set of hosts with live robots
        self._dead_mask = np.zeros(self.n, dtype=bool)
        self._packets: list[bytes | None] = [None] * self.n  # sent at the last step

    # ---- ticks out -------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.t * self.dt

    def state(self, stop: bool = False) -> StateBatch:
        """The state of the current step for every host: poses and last step's packets (lost
        robots send nothing)."""
        pk = self._packets
        send = [k for k, p in enumerate(pk) if p is not None and not self._dead_mask[k]]
        return StateBatch(self.t, self.time, self.ids, self.physics.xy, self.physics.theta,
                          np.array(send, dtype=np.int32), [pk[k] for k in send],
                          sorted(self.dead), stop)

    def checkpoint_due(self, steps_done: int | None = None) -> bool:
        """Whether the step just taken (or the one that makes ``steps_done``) is a
        checkpoint step (world.checkpoint)."""
        return checkpoint_at(self.t if steps_done is None else steps_done, self.checkpoint_steps)

    def live_hosts(self) -> list[str]:
        """Hosts with at least one robot not lost, in config order."""
        return list(self._live)

    # ---- acts in ---------------------------------------------------------------------------
    def apply(self, acts: dict[str, ActBatch | None]) -> None:
        """Take the hosts' answers for step ``t``, record, step physics, route; ``t += 1``."""
        t, time = self.t, self.time
        cmd = np.zeros((self.n, 2), dtype=np.float64)
        packets: list[bytes | None] = [None] * self.n
        rows: list[dict] = []
        status_changed = False
        for name in self._live:
            act = acts.get(name)
            idx = self.hosts[name]
            if act is None:
                self.deadline_misses += 1
                if self._missed is None or len(self._missed) > self.MISSED_KEPT:
                    self._missed = set()   # answers this late are not waited for
                self._missed.add((name, t))
                rows.append({"step": t, "time": time, "robot": None, "kind": "deadline_missed",
                             "host": name, "robots": self.ids[idx].tolist()})
                continue
            if act.t != t or not np.array_equal(act.ids, self.ids[idx]):
                raise ValueError(f"act from {name}: step {act.t} / robots do not match step {t}")
            # float32 on the wire: the physics uses exactly what the host sent.
            cmd[idx] = act.cmd
            for j, k in enumerate(idx):
                packets[k] = act.pkt[j]
            status_changed |= self._absorb(act, idx, rows)
        if self.dead:
            cmd[self._dead_mask] = 0.0
        if self.recorder is not None:
            self.recorder.events(rows)
            if status_changed or t % self.record_every == 0:
                self.record()
        self.physics.step(cmd)
        self.t += 1
        self._packets = packets

    def late(self, act: ActBatch) -> bool:
        """An act that missed its step's deadline and came afterwards: its reports (status
        changes, events, done, errors) are recorded at their own step, since they happened,
        while its commands and packets stay unused (the step went on without them). Only an
        act whose step was recorded as missed, once; True if it was one."""
        key = (act.host, act.t)
        if self._missed is None or key not in self._missed:
            return False
        self._missed.remove(key)
        rows: list[dict] = []
        frame = self._absorb(act, self.hosts[act.host], rows, act.t)
        if self.recorder is not None:
            self.recorder.events(rows)
            if frame:
                self.record()
        return True

    def _absorb(self, act: ActBatch, idx: np.ndarray, rows: list[dict],
                t: int | None = None) -> bool:
        """Status changes, events, done and errors of ``act`` (robots ``idx``) as event rows
        of step ``t`` (default the current one); True if a status that records a frame
        changed."""
        t = self.t if t is None else t
        time = t * self.dt
        status_changed = False
        for j, k in enumerate(idx):
            st = act.status[j]
            if st:
                changed = {key: v for key, v in st.items() if self.status[k].get(key, _MISSING) != v}
                if changed:
                    self.status[k].update(changed)
                    status_changed |= self.frame_on_status[k]
                    rows.append({"step": t, "time": time, "robot": int(self.ids[k]),
                                 "kind": "status", **changed})
        for robot, kind, fields in act.events:
            rows.append({"step": t, "time": time, "robot": robot, "kind": kind, **fields})
        for robot, reason in act.done:
            if robot not in self.done:
                self.done[int(robot)] = str(reason)
                rows.append({"step": t, "time": time, "robot": robot, "kind": "done", "reason": reason})
        for robot, text in act.errors:
            self.errors += 1
            rows.append({"step": t, "time": time, "robot": robot, "kind": "error", "text": text})
        return status_changed

    def mark_lost(self, host: str, why: str) -> list[int]:
        """Declare every robot of ``host`` lost (its process is gone); returns their ids."""
        lost = [int(self.ids[k]) for k in self.hosts[host] if int(self.ids[k]) not in self.dead]
        self.dead.update(lost)
        self._dead_mask[self.hosts[host]] = True
        self._live.pop(host, None)
        if self.recorder is not None:
            self.recorder.events([{"step": self.t, "time": self.time, "robot": r, "kind": "lost",
                                   "host": host, "why": why} for r in lost])
        return lost

    # ---- end of run ------------------------------------------------------------------------
    def record(self) -> None:
        if self.recorder is not None:
            self.recorder.trajectory(self.t, self.time, self.ids, self.physics.xy, self.physics.theta)

    def finished(self) -> tuple[bool, str] | None:
        """``(completed, reason)`` once the run is over, else ``None``."""
        if self.n and len(self.dead) == self.n:
            return False, "lost robots"
        if self.finishers:
            alive = self.finishers - self.dead
            if not alive:
                return False, "lost robots"
            if alive <= set(self.done):
                short = [f"robot {r}: {self.done[r]}" for r in sorted(alive) if self.done[r] != "done"]
                return True, "; ".join(["done"] + short)
        elif set(int(i) for i in self.ids) - self.dead <= set(self.done):
            return True, "done"
        if self.t >= self.max_steps:
            # Nothing to wait for (no finishing role): running to the end is the mission.
            return (not self.finishers), "max_time" if not self.finishers else "timeout"
        return None

    @property
    def degraded(self) -> bool:
        """Robots were lost, or a finisher ended short of its task (a reason other than "done")."""
        return bool(self.dead) or any(self.done.get(r, "done") != "done" for r in self.finishers)

    def progress(self, wall: float) -> dict:
        """The ``progress`` message body (CONTRACTS.md section 4) after ``wall`` s of stepping."""
        return {"t": self.t, "time": round(self.time, 6), "robots": self.n - len(self.dead),
                "rsps": self.t * self.n / wall if wall > 0 else 0.0, "states": self.states()}

    def summary(self, completed: bool, reason: str, wall: float) -> dict:
        """The summary fields the world knows (the recording adds digest and metrics)."""
        return {
            "completed": bool(completed), "reason": reason, "sim_seconds": round(self.time, 6),
            "steps": self.t, "wall_seconds": round(wall, 3), "robots": self.n,
            "robot_steps_per_second": round(self.t * self.n / wall, 1) if wall > 0 else 0.0,
            "lost": sorted(self.dead), "degraded": self.degraded,
            "errors": self.errors, "deadline_misses": self.deadline_misses,
            "done": {str(k): v for k, v in sorted(self.done.items())},
        }

    def states(self) -> dict[str, int]:
        """How many robots are in each ``status["state"]`` (for progress lines)."""
        counts: dict[str, int] = {}
        for st in self.status:
            s = st.get("state")
            if s is not None:
                counts[str(s)] = counts.get(str(s), 0) + 1
        return counts


_MISSING = object()

