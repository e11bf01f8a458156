"""Process-tree measurements for the bench: memory (PSS) and CPU time per thread class.

Everything is read from ``/proc`` (Linux), from outside the measured processes, so the world
and the hosts need no instrumentation:

- :func:`pss_kib` reads ``Pss`` from ``/proc/<pid>/smaps_rollup``: the proportional set size,
  where a page shared by k processes counts 1/k in each, so the sum over a process tree is the
  memory the tree really costs (RSS would count numpy's and zenoh's shared pages once per
  process).
- :func:`cpu_by_class` reads the CPU time of every thread (``/proc/<pid>/task/<tid>/schedstat``,
  nanoseconds; ``utime + stime`` from ``stat``, in clock ticks, where schedstat is missing)
  and files it under ``main`` (the Python main thread: the world's or host's own work, plus the
  codec and the Python side of zenoh calls), ``zenoh`` (zenoh's runtime threads, named
  ``rx-N``, ``tx-N``, ``net-N``, ``app-N``, ``acc-N``: the transport) or ``other``.
- :class:`Sampler` samples the summed PSS of a process tree in a background thread and keeps
  the peak.
"""
from __future__ import annotations

import os
import re
import threading
import time
from dataclasses import dataclass, field

CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
ZENOH_THREAD = re.compile(r"^(rx|tx|net|app|acc)-\d+$")


def _stat_fields(path: str) -> list[str] | None:
    """The fields of a ``stat`` file after the command name (which may hold spaces)."""
    try:
        with open(path) as f:
            raw = f.read()
    except OSError:
        return None
    return raw[raw.rfind(")") + 2:].split()


def children(pid: int) -> list[int]:
    """Direct children of ``pid``."""
    out = []
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tasks:
        try:
            with open(f"/proc/{pid}/task/{tid}/children") as f:
                out.extend(int(x) for x in f.read().split())
        except OSError:
            continue
    return out


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (not ``pid`` itself), breadth first."""
    found: list[int] = []
    todo = children(pid)
    seen = set()
    while todo:
        p = todo.pop(0)
        if p in seen:
            continue
        seen.add(p)
        found.append(p)
        todo.extend(children(p))
    return found


def pss_kib(pid: int) -> int:
    """PSS of one process in KiB (0 if it is gone)."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def _thread_cpu(base: str) -> float | None:
    """CPU seconds of one thread: schedstat's run time (ns) is exact, where stat's clock ticks
    (10 ms) would round a host's short bursts of work to nothing."""
    try:
        with open(f"{base}/schedstat") as f:
            return int(f.read().split()[0]) * 1e-9
    except (OSError, ValueError, IndexError):
        pass
    fields = _stat_fields(f"{base}/stat")
    if fields is None:
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime


def cpu_by_class(pid: int) -> dict[str, float]:
    """CPU seconds (user + system) of ``pid``'s threads: ``{"main", "zenoh", "other"}``."""
    out = {"main": 0.0, "zenoh": 0.0, "other": 0.0}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        base = f"/proc/{pid}/task/{tid}"
        cpu = _thread_cpu(base)
        if cpu is None:
            continue
        try:
            with open(f"{base}/comm") as f:
                comm = f.read().strip()
        except OSError:
            continue
        if int(tid) == pid:
            out["main"] += cpu
        elif ZENOH_THREAD.match(comm):
            out["zenoh"] += cpu
        else:
            out["other"] += cpu
    return out


def cmdline(pid: int) -> list[str]:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return [a.decode(errors="replace") for a in f.read().split(b"\0") if a]
    except OSError:
        return []


def role_of(pid: int) -> str:
    """``world``, ``host`` or ``other``, from the command line of a run's child process."""
    argv = cmdline(pid)
    if "-m" in argv:
        mod = argv[argv.index("-m") + 1] if argv.index("-m") + 1 < len(argv) else ""
        if mod == "world":
            return "world"
        if mod == "runtime.platform.host":
            return "host"
    return "other"


def cached_role(pid: int, cache: dict[int, str]) -> str:
    """:func:`role_of`, remembered in ``cache`` once known ("other" may be a child caught
    between fork and exec: looked at again next time)."""
    role = cache.get(pid)
    if role is None:
        role = role_of(pid)
        if role != "other":
            cache[pid] = role
    return role


@dataclass
class CpuSnapshot:
    """CPU seconds per process and thread class of a process tree at one instant."""

    wall: float
    step: int = 0  # the lockstep step the snapshot was taken at (set by the caller)
    per_pid: dict[int, tuple[str, dict[str, float]]] = field(default_factory=dict)

    @classmethod
    def take(cls, root: int, roles: dict[int, str] | None = None) -> "CpuSnapshot":
        """Snapshot ``root`` (role ``supervisor``) and its descendants. ``roles`` caches each
        pid's role across snapshots (a command line read once, not at every snapshot)."""
        snap = cls(time.perf_counter())
        roles = {} if roles is None else roles
        snap.per_pid[root] = ("supervisor", cpu_by_class(root))
        for pid in descendants(root):
            snap.per_pid[pid] = (cached_role(pid, roles), cpu_by_class(pid))
        return snap

    @property
    def processes(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for role, _ in self.per_pid.values():
            out[role] = out.get(role, 0) + 1
        return out

    def minus(self, earlier: "CpuSnapshot") -> dict[tuple[str, str], float]:
        """CPU seconds spent per (role, thread class) since ``earlier``, over the processes
        present in both snapshots (take both while the run is going)."""
        out: dict[tuple[str, str], float] = {}
        for pid, (role, cpu) in self.per_pid.items():
            before = earlier.per_pid.get(pid)
            if before is None:
                continue
            for cls_, sec in cpu.items():
                key = (role, cls_)
                out[key] = out.get(key, 0.0) + max(0.0, sec - before[1].get(cls_, 0.0))
        return out


class Sampler(threading.Thread):
    """Samples the summed PSS of ``pids()`` every ``period`` s; ``peak_kib`` is the maximum.

    ``pids`` is called at each sample, so processes that start or end during the run are
    followed. ``hosts``: read at most this many robot hosts per sample (in turn, so every
    host is read over the run) and count each unread host as the mean of those read; None
    reads them all. Reading a process's PSS walks its page tables, CPU taken at once from
    the run being measured, which a real-time run counts as missed deadlines (figures:
    bench/README.md). One-robot hosts forked from one launcher are alike, so a few stand for
    the rest (``estimated`` says a sample did).
    """

    def __init__(self, pids, period: float = 0.5, hosts: int | None = None) -> None:
        super().__init__(name="pss-sampler", daemon=True)
        self.pids = pids
        self.period = period
        self.hosts = hosts
        self.peak_kib = 0
        self.samples = 0
        self.estimated = False
        self._roles: dict[int, str] = {}
        self._halt = threading.Event()

    def sample(self) -> int:
        pids = self.pids()
        total = 0
        if self.hosts is not None:
            roles = {p: cached_role(p, self._roles) for p in pids}
            hosts = [p for p in pids if roles[p] == "host"]
            if len(hosts) > self.hosts:
                start = (self.samples * self.hosts) % len(hosts)
                read = (hosts + hosts)[start:start + self.hosts]
                total = round(sum(pss_kib(p) for p in read) * len(hosts) / len(read))
                pids = [p for p in pids if roles[p] != "host"]
                self.estimated = True
        total += sum(pss_kib(p) for p in pids)
        self.peak_kib = max(self.peak_kib, total)
        self.samples += 1
        return total

    def run(self) -> None:
        while not self._halt.is_set():
            self.sample()
            # until the processes are up (nothing measured yet), look again soon: a run
            # shorter than one period still gets its peak
            self._halt.wait(self.period if self.peak_kib else min(self.period, 0.5))

    def stop(self) -> int:
        self._halt.set()
        self.join(timeout=5.0)
        return self.peak_kib
