"""Run bench scenarios and turn each into one record (a flat dict, JSON-able).

A mission scenario runs ``warmup + steps`` lockstep steps of the mission's run config (the
config's ``max_time`` is cut to that), never a whole mission. Rates are taken over the
``steps`` after the warm-up, so process start-up and the first allocation round are not
counted (start-up is reported on its own, ``startup_seconds``).

- ``process`` / ``packed``: :func:`deploy.supervisor.run` in this process (which then holds the
  embedded zenoh router). The rate comes from the world's progress messages (step count and
  arrival time, about 2 Hz). Where the time goes is read from ``/proc`` (:mod:`bench.measure`):
  CPU seconds of the world's and the hosts' main threads and of zenoh's threads in every
  process, over the measured window, per step. ``deadline_misses``: the run's late host-steps.
- ``inprocess``: the world core and the host cores driven through the wire codec exactly as
  ``world.inprocess.run_inprocess`` does, in a child process (``python -m bench.child``) so its
  memory is measured alone; the driver times the world core (physics, medium, the rest), the
  hosts (VM steps, the rest) and the codec directly.
- ``localsim``: the CP propagation experiment (``deploy.experiments.cpprop``), whole, in a child.
- ``realtime``: :func:`deploy.supervisor.run` with ``"clock": "realtime"``: every robot process
  on its own 10 Hz clock for the whole run (no warm-up is cut: start transients count). The
  record adds ``missed_deadline_pct`` (robot periods without a step done by its deadline, from
  the run's summary), ``deadline_misses``, ``robot_periods``, ``world_late_periods`` and
  ``ready_seconds`` (from the command to every host up and the world's first period, the same
  as ``startup_seconds``); ``steps_per_second`` is the world's periods per wall second
  (10 when it keeps up) and ``robot_steps_done_per_second`` the robot steps done in time or
  late, per wall second.

Units in records: seconds, MiB (2**20 bytes), milliseconds per step (``*_ms_per_step``).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from typing import Any, Callable

from bench import measure
from bench.scenarios import DT, REALTIME_STEPS, SEED, STEPS, WARMUP_STEPS, Scenario

MIB = 1024.0  # KiB per MiB
CPU_EVERY = 2.0  # s between CPU snapshots of a run's processes
REALTIME_PSS_HOSTS = 4  # robot hosts whose PSS a real-time run's sample reads (measure.Sampler)
# The platform's targets on a 2-core machine: (description, check(record) -> bool).
TARGETS: dict[str, tuple[str, Callable[[dict], bool]]] = {
    "clover-50-process": (">= 150 steps/s", lambda r: r["steps_per_second"] >= 150),
    "clover-300-packed": (">= 50 steps/s", lambda r: r["steps_per_second"] >= 50),
    "clover-1000-packed": (">= 10 steps/s and < 4 GiB",
                           lambda r: r["steps_per_second"] >= 10 and r["pss_mb_total"] < 4096),
    "cpprop-5000": ("whole experiment < 60 s", lambda r: r["wall_seconds"] < 60),
    "realtime-300": ("< 1 % missed deadlines, ready < 10 s",
                     lambda r: r["missed_deadline_pct"] < 1.0 and r["ready_seconds"] < 10.0),
    "realtime-300-packed": ("< 1 % missed deadlines", lambda r: r["missed_deadline_pct"] < 1.0),
}

Log = Callable[[str], None]


def mission_config(sc: Scenario, steps: int, warmup: int) -> dict:
    """The scenario's run config, cut to ``warmup + steps`` steps (dt = 0.1 s)."""
    if sc.script:
        from agents.placement import place

        poses, _ = place(sc.robots, 0, SEED)
        cfg = {"seed": SEED, "finish_roles": [], "mission": {"name": "bench"},
               "robots": [{"id": i, "role": "worker", "script": sc.script, "x": float(x),
                           "y": float(y), "theta": float(t)} for i, (x, y, t) in enumerate(poses)]}
    else:
        from agents.missions import load_mission

        cfg = load_mission(sc.mission, workers=sc.workers, guides=sc.guides).run_config(SEED)
    cfg["max_time"] = round((warmup + steps) * DT, 6)
    if sc.world:
        cfg["world"] = {**(cfg.get("world") or {}), **dict(sc.world)}
    return cfg


def base_record(sc: Scenario, steps: int, warmup: int, pack: int) -> dict:
    return {
        "scenario": sc.name, "group": sc.group, "description": sc.description,
        "robots": sc.robots, "workers": sc.workers, "guides": sc.guides, "mode": sc.mode,
        "pack": pack, "hosts": None, "seed": SEED, "dt": DT, "warmup_steps": warmup, "steps": steps,
        "status": "ok", "note": "",
        "steps_per_second": None, "robot_steps_per_second": None, "realtime_factor": None,
        "pss_mb_per_robot": None, "pss_mb_total": None, "startup_seconds": None,
        "wall_seconds": None, "world_ms_per_step": None, "host_ms_per_step": None,
        "transport_ms_per_step": None, "breakdown": {},
        "cores": os.cpu_count(),
    }


def _rates(rec: dict, steps_per_second: float) -> None:
    rec["steps_per_second"] = round(steps_per_second, 3)
    rec["robot_steps_per_second"] = round(steps_per_second * rec["robots"], 1)
    rec["realtime_factor"] = round(steps_per_second * DT, 3)


def _memory(rec: dict, peak_kib: int) -> None:
    rec["pss_mb_total"] = round(peak_kib / MIB, 1)
    rec["pss_mb_per_robot"] = round(peak_kib / MIB / rec["robots"], 3)


def _sample_period(processes: int) -> float:
    """PSS sampling period (s): reading smaps_rollup walks page tables, so space the samples
    out for large trees (about 1 % of a core)."""
    return max(1.0, 0.02 * processes)


# ---- process and packed modes ---------------------------------------------------------------
def _tail(path: str) -> str:
    """The last non-empty line of a log file ('' if none)."""
    try:
        with open(path, errors="replace") as f:
            lines = [ln.strip() for ln in f if ln.strip()]
    except OSError:
        return ""
    return lines[-1][-300:] if lines else ""


def run_processes(sc: Scenario, steps: int, warmup: int, pack: int, log: Log,
                  routers: int = 1) -> dict:
    """A mission scenario as processes over zenoh (supervisor in this process; ``routers``
    embedded routers, linked, the hosts dealt to them in groups)."""
    rec = base_record(sc, steps, warmup, pack)
    rec["routers"] = routers
    cfg = mission_config(sc, steps, warmup)
    me = os.getpid()
    marks: list[tuple[float, int]] = []  # (arrival perf_counter, step) of progress messages
    cpu: dict[str, measure.CpuSnapshot] = {}
    roles: dict[int, str] = {}
    t_start = time.perf_counter()
    started: list[float] = []

    last_step = warmup + steps

    def progress(info: dict) -> None:
        now = time.perf_counter()
        if info.get("final"):
            return
        if not started:
            started.append(now)
        t = int(info.get("t", 0))
        if t < warmup:
            return
        marks.append((now, t))
        # Reading every thread's counters of a few hundred processes costs CPU of its own:
        # snapshot at the start of the window, every CPU_EVERY s, and when the next progress
        # message (0.5 s on) may come after the last step.
        rate = (t - marks[0][1]) / (now - marks[0][0]) if now > marks[0][0] else 0.0
        near_end = t + rate * 0.75 >= last_step
        if "first" not in cpu or near_end or now - cpu["last"].wall >= CPU_EVERY:
            snap = measure.CpuSnapshot.take(me, roles)
            snap.wall, snap.step = now, t
            cpu.setdefault("first", snap)
            cpu["last"] = snap

    n_proc = -(-sc.robots // pack) + 1
    summary, world_log, peak = _supervised(cfg, pack, n_proc, progress, routers)
    rec["hosts"] = n_proc - 1
    rec["deadline_misses"] = summary.get("deadline_misses")  # lockstep: steps a host was late
    rec["wall_seconds"] = round(time.perf_counter() - t_start, 3)
    if started:
        rec["startup_seconds"] = round(started[0] - t_start, 3)
    reason = summary.get("reason")
    if summary.get("steps", 0) < warmup + steps or reason not in ("timeout", "max_time", "done"):
        rec["status"] = "error"
        rec["note"] = f"run ended early: {reason} after {summary.get('steps', 0)} steps" + (
            f"; world log: {world_log}" if world_log else "")
    _memory(rec, peak)
    if len(marks) >= 2 and marks[-1][1] > marks[0][1]:
        (w0, t0), (w1, t1) = marks[0], marks[-1]
        measured = t1 - t0
        _rates(rec, measured / (w1 - w0))
    elif summary.get("wall_seconds"):
        measured = int(summary.get("steps", 0))
        _rates(rec, measured / float(summary["wall_seconds"]))
        rec["note"] = (rec["note"] + "; " if rec["note"] else "") + "rate includes warm-up (run too short for two progress marks)"
    else:
        return rec
    _cpu_split(rec, cpu)
    return rec


def _supervised(cfg: dict, pack: int, n_proc: int, progress: Callable[[dict], None],
                routers: int = 1, pss_every: float | None = None,
                pss_hosts: int | None = None) -> tuple[dict, str, int]:
    """Run ``cfg`` under the supervisor in this process, PSS sampled (every ``pss_every`` s,
    default :func:`_sample_period`; ``pss_hosts``: hosts read per sample, as
    :class:`measure.Sampler`): (summary, the world log's last line, peak PSS KiB)."""
    from deploy.supervisor import run

    me = os.getpid()
    sampler = measure.Sampler(lambda: measure.descendants(me),
                              period=pss_every or _sample_period(n_proc), hosts=pss_hosts)
    sampler.start()
    try:
        with tempfile.TemporaryDirectory(prefix="smartswarm-bench-") as out:
            summary = run(cfg, out, pack=pack, progress=progress, routers=routers,
                          startup_timeout=max(120.0, 0.5 * n_proc))
            world_log = _tail(os.path.join(out, "logs", "world.log"))
    finally:
        peak = sampler.stop()
    return summary, world_log, peak


def _cpu_split(rec: dict, cpu: dict[str, measure.CpuSnapshot]) -> None:
    """CPU ms per step by (process role, thread class) between the first and last snapshot."""
    cpu_steps = cpu["last"].step - cpu["first"].step if "first" in cpu else 0
    if cpu_steps <= 0:
        return
    spent = cpu["last"].minus(cpu["first"])
    per = {f"{role}_{cls}": round(1e3 * sec / cpu_steps, 3) for (role, cls), sec in sorted(spent.items())}
    rec["breakdown"] = {"cpu_ms_per_step": per,
                        "cpu_cores_busy": round(sum(spent.values()) / (cpu["last"].wall - cpu["first"].wall), 2)}
    rec["world_ms_per_step"] = per.get("world_main", 0.0)
    rec["host_ms_per_step"] = round(per.get("host_main", 0.0), 3)
    rec["transport_ms_per_step"] = round(sum(v for k, v in per.items() if k.endswith("_zenoh")), 3)


# ---- real-time mode ----------------------------------------------------------------------------
def run_realtime(sc: Scenario, steps: int, pack: int, log: Log, routers: int = 1) -> dict:
    """The scenario with every host process (``pack`` VMs) on its own 10 Hz clock for
    ``steps`` periods."""
    rec = base_record(sc, steps, 0, pack)
    rec["routers"] = routers
    rec.update({"missed_deadline_pct": None, "ready_seconds": None, "deadline_misses": None,
                "robot_periods": None, "world_late_periods": None})
    cfg = mission_config(sc, steps, 0)
    cfg["clock"] = "realtime"
    me = os.getpid()
    cpu: dict[str, measure.CpuSnapshot] = {}
    roles: dict[int, str] = {}
    t_start = time.perf_counter()
    started: list[float] = []

    def progress(info: dict) -> None:
        now = time.perf_counter()
        if not started:
            started.append(now)
        if info.get("final") or int(info.get("t", 0)) < 10:
            return  # the window: from 1 s after the start to the last progress message
        if "first" not in cpu or now - cpu["last"].wall >= CPU_EVERY:
            snap = measure.CpuSnapshot.take(me, roles)
            snap.wall, snap.step = now, int(info["t"])
            cpu.setdefault("first", snap)
            cpu["last"] = snap

    hosts = -(-sc.robots // pack)
    # PSS every 5 s at least, of REALTIME_PSS_HOSTS hosts per sample standing for the others:
    # reading smaps_rollup walks a process's page tables, CPU taken at once from the run being
    # measured (every host at once: a stall of a few periods), and a real-time run's memory
    # is flat.
    summary, world_log, peak = _supervised(cfg, pack, hosts + 2, progress, routers,  # + launcher, world
                                           pss_every=max(5.0, _sample_period(hosts + 2)),
                                           pss_hosts=REALTIME_PSS_HOSTS)
    rec["pss_hosts_read_per_sample"] = min(hosts, REALTIME_PSS_HOSTS)
    rec["hosts"] = hosts
    rec["reason"] = summary.get("reason")
    rec["wall_seconds"] = round(time.perf_counter() - t_start, 3)
    if started:
        rec["startup_seconds"] = rec["ready_seconds"] = round(started[0] - t_start, 3)
    if summary.get("steps", 0) < steps or summary.get("reason") not in ("max_time", "done"):
        rec["status"] = "error"
        rec["note"] = (f"run ended early: {summary.get('reason')} after {summary.get('steps', 0)} "
                       "periods" + (f"; world log: {world_log}" if world_log else ""))
    _memory(rec, peak)
    wall = float(summary.get("wall_seconds") or 0.0)
    if wall > 0:
        _rates(rec, int(summary.get("steps", 0)) / wall)
        rec["robot_steps_done_per_second"] = round(int(summary.get("robot_steps", 0)) / wall, 1)
    for key in ("missed_deadline_pct", "deadline_misses", "robot_periods", "world_late_periods"):
        rec[key] = summary.get(key)
    _cpu_split(rec, cpu)
    rec["note"] = "; ".join(x for x in (rec["note"], f"missed deadlines {rec['missed_deadline_pct']} %, "
                                        f"ready in {rec['ready_seconds']} s") if x)
    return rec


# ---- child-process modes ---------------------------------------------------------------------
def run_child(kind: str, payload: dict, log: Log) -> tuple[dict, int, float]:
    """Run ``python -m bench.child`` for ``kind``; returns (its result, peak PSS KiB, wall s)."""
    argv = [sys.executable, "-m", "bench.child", kind]
    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=err, stdin=subprocess.PIPE)
        sampler = measure.Sampler(lambda: [proc.pid, *measure.descendants(proc.pid)], period=1.0)
        sampler.start()
        try:
            out, _ = proc.communicate(json.dumps(payload).encode())
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        finally:
            peak = sampler.stop()
        err.seek(0)
        text = err.read().decode(errors="replace")
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        last = text.strip().splitlines()[-1] if text.strip() else f"exit code {proc.returncode}"
        raise RuntimeError(f"bench child {kind} failed: {last}")
    res = json.loads(out.decode())
    peak = max(peak, int(res.get("pss_kib_end", 0)), int(res.get("pss_kib_run", 0)))
    return res, peak, wall


def run_inprocess(sc: Scenario, steps: int, warmup: int, log: Log) -> dict:
    rec = base_record(sc, steps, warmup, 1)
    cfg = mission_config(sc, steps, warmup)
    res, peak, wall = run_child("inprocess", {"config": cfg, "warmup": warmup, "steps": steps}, log)
    rec["hosts"] = 0
    rec["wall_seconds"] = round(wall, 3)
    rec["startup_seconds"] = res["startup_seconds"]
    _memory(rec, peak)
    _rates(rec, res["steps"] / res["seconds"])
    per = {k: round(1e3 * v / res["steps"], 3) for k, v in res["seconds_by_part"].items()}
    rec["breakdown"] = {"ms_per_step": per, "host_cores": res["host_cores"]}
    rec["world_ms_per_step"] = round(per["world"], 3)
    rec["host_ms_per_step"] = round(per["host"], 3)
    rec["transport_ms_per_step"] = 0.0
    if res["steps"] < steps:
        rec["status"] = "error"
        rec["note"] = f"run ended early: {res['reason']} after {warmup + res['steps']} steps"
    return rec


def run_cpprop(sc: Scenario, log: Log) -> dict:
    rec = base_record(sc, 0, 0, 1)
    res, peak, wall = run_child("cpprop", {"workers": sc.workers, "guides": sc.guides, "seed": SEED}, log)
    # run_cp steps phase 1 for setup_steps + 1 steps and phase 2 for steps + 1 steps.
    total = int(res["setup_steps"]) + int(res["steps"]) + 2
    rec["steps"] = total
    rec["wall_seconds"] = round(float(res["wall_seconds"]), 3)
    _memory(rec, peak)
    _rates(rec, total / float(res["wall_seconds"]))
    rec["breakdown"] = {"experiment": res, "child_wall_seconds": round(wall, 3)}
    rec["note"] = (f"{res['steps']} steps ({res['seconds']} s) for the change to reach every "
                   f"worker; setup {res['setup_steps']} steps; rate over the whole experiment")
    if not res.get("reached"):
        rec["status"] = "error"
        rec["note"] += "; the new value did not reach every worker"
    return rec


# ---- dispatch ---------------------------------------------------------------------------------
def run_scenario(sc: Scenario, *, steps: int = STEPS, warmup: int = WARMUP_STEPS,
                 pack: int | None = None, max_processes: int = 400,
                 log: Log = lambda s: None, realtime_steps: int = REALTIME_STEPS,
                 routers: int = 1) -> dict:
    """Run one scenario; always returns a record (``status`` ok, error, skipped, not available).
    ``routers``: embedded zenoh routers of the process modes (linked, hosts dealt to them)."""
    p = sc.pack_size(pack)
    try:
        if sc.mode.startswith("realtime"):
            rec = run_realtime(sc, realtime_steps, p, log, routers)
        elif sc.mode == "localsim":
            rec = run_cpprop(sc, log)
        elif sc.mode == "inprocess":
            rec = run_inprocess(sc, steps, warmup, log)
        elif sc.mode == "process" and sc.robots > max_processes:
            rec = base_record(sc, steps, warmup, p)
            rec["status"] = "skipped"
            rec["note"] = (f"{sc.robots} robot processes > --max-processes {max_processes} "
                           "(start-up and memory grow with the process count; raise the cap to run it)")
        else:
            rec = run_processes(sc, steps, warmup, p, log, routers)
    except Exception as exc:  # one failing scenario must not lose the others' records
        rec = base_record(sc, steps, warmup, p)
        rec["status"] = "error"
        rec["note"] = f"{type(exc).__name__}: {exc}"
    return apply_target(rec, sc.name)


def apply_target(rec: dict, name: str) -> dict:
    """Set ``target`` and ``target_met`` if scenario ``name`` has one of the platform's targets."""
    rec.pop("target", None)
    rec.pop("target_met", None)
    target = TARGETS.get(name)
    if target is not None:
        rec["target"] = target[0]
        rec["target_met"] = bool(rec["status"] == "ok" and target[1](rec))
    return rec


# ---- output -----------------------------------------------------------------------------------
COLUMNS: list[tuple[str, str, int, str]] = [
    # (record key, header, width, format)
    ("scenario", "scenario", 22, "s"), ("robots", "robots", 6, "d"), ("mode", "mode", 15, "s"),
    ("pack", "pack", 4, "d"), ("steps_per_second", "steps/s", 8, ".1f"),
    ("robot_steps_per_second", "rsteps/s", 9, ".0f"), ("realtime_factor", "x real", 6, ".2f"),
    ("pss_mb_per_robot", "MiB/rob", 7, ".2f"), ("pss_mb_total", "MiB", 7, ".0f"),
    ("world_ms_per_step", "world ms", 8, ".2f"), ("host_ms_per_step", "host ms", 8, ".2f"),
    ("transport_ms_per_step", "zenoh ms", 8, ".2f"), ("startup_seconds", "start s", 7, ".1f"),
]


def header() -> str:
    return "  ".join(f"{h:>{w}}" if f != "s" else f"{h:<{w}}" for _, h, w, f in COLUMNS) + "  target"


def row(rec: dict) -> str:
    cells = []
    for key, _, w, f in COLUMNS:
        v = rec.get(key)
        if v is None:
            cells.append(f"{'-':>{w}}" if f != "s" else f"{'-':<{w}}")
        elif f == "s":
            cells.append(f"{v:<{w}}")
        else:
            cells.append(f"{v:>{w}{f}}")
    tail = ""
    if "target" in rec:
        tail = f"{rec['target']}: {'met' if rec['target_met'] else 'NOT met'}"
    if rec["status"] != "ok":
        tail = (tail + "  " if tail else "") + f"[{rec['status']}] {rec['note']}"
    elif rec.get("note"):
        tail = (tail + "  " if tail else "") + f"({rec['note']})"
    return "  ".join(cells) + "  " + tail


def breakdown_lines(rec: dict) -> list[str]:
    """Where the time goes, one line per record that has a breakdown."""
    b = rec.get("breakdown") or {}
    if "cpu_ms_per_step" in b:
        parts = ", ".join(f"{k} {v:.2f}" for k, v in b["cpu_ms_per_step"].items() if v >= 0.005)
        return [f"  {rec['scenario']}: CPU ms/step {parts}; cores busy {b['cpu_cores_busy']}"]
    if "ms_per_step" in b:
        parts = ", ".join(f"{k} {v:.2f}" for k, v in b["ms_per_step"].items())
        return [f"  {rec['scenario']}: ms/step {parts}"]
    return []


def git_commit() -> str | None:
    """The short commit of the code measured, ``+dirty`` if the sources differ from it."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=root, timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                                "runtime", "world", "agents", "deploy", "bench"],
                               capture_output=True, text=True, cwd=root, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return (head + ("+dirty" if dirty else "")) or None


def jsonable(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return json.loads(json.dumps(records, default=str))
