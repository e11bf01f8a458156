"""Running a sweep: runs in parallel worker processes, resumable, with progress and an ETA.

Layout of a sweep's out dir::

    sweep.toml            the sweep file, copied
    runs/<run name>/      one recording per run (CONTRACTS.md section 6) plus run.json
    runs.csv              one row per finished run (fields and metrics)
    results.csv/.parquet  one row per configuration: mean, std and n of every metric

A run is *finished* when its directory holds ``summary.json`` and a ``run.json`` whose fields
equal the sweep's; finished runs are not rerun. An unfinished directory (a crash, an
interrupted sweep) is emptied and run again, or, when it holds a checkpoint of the same run
(missions with ``checkpoint_every``; ``world.checkpoint``), goes on from it.
"""
from __future__ import annotations

import importlib
import json
import multiprocessing
import queue
import shutil
import signal
import sys
import time
import traceback
from pathlib import Path
from typing import Any, Callable, TextIO

from .sweepspec import RunSpec, Sweep

RUN_FILE = "run.json"
CHECKPOINT = "checkpoint.pkl"  # world.checkpoint.FILE (the sweep parent does not import world)
FAILED_FILE = "failed.txt"


def resolve(target: str) -> Callable[..., Any]:
    """Import ``package.module:function``."""
    module, _, func = target.partition(":")
    return getattr(importlib.import_module(module), func)


def _mission_config(params: dict[str, Any]) -> dict[str, Any]:
    from agents.missions import load_mission  # late: the sweep parent never needs agents

    overrides = {k: v for k, v in params.items() if k not in ("mission", "seed")}
    return load_mission(params["mission"], **overrides).run_config(int(params["seed"]))


def run_mission(params: dict[str, Any], out_dir: Path) -> dict[str, Any]:
    """The default runner: one run in this process with ``world.inprocess`` (no zenoh).

    ``params["mission"]`` names the mission, ``params["seed"]`` is the run seed, every other
    field overrides the mission's. The in-process driver passes every tick through the wire
    codec, so the recording is that of ``smartswarm run`` with the same seed. Returns the
    run's summary.
    """
    from world.inprocess import resumable, run_inprocess

    cfg = _mission_config(params)
    return run_inprocess(cfg, str(out_dir), resume=resumable(cfg, str(out_dir)))


def run_mission_zenoh(params: dict[str, Any], out_dir: Path) -> dict[str, Any]:
    """Like :func:`run_mission`, but a full ``smartswarm run``: router, world and robot hosts
    as processes over zenoh (select it with ``runner = "deploy.experiments.runner:run_mission_zenoh"``);
    a run with a checkpoint of it in ``out_dir`` goes on from there, as processes."""
    from deploy import supervisor

    cfg = _mission_config(params)
    return supervisor.run(cfg, str(out_dir), resume=supervisor.resumable(cfg, str(out_dir)))


def is_finished(run_dir: Path, spec: RunSpec) -> bool:
    try:
        recorded = json.loads((run_dir / RUN_FILE).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return False
    return (run_dir / "summary.json").exists() and recorded.get("params") == spec.params


def run_state(run_dir: Path, spec: RunSpec) -> tuple[str, str]:
    """Where run ``spec`` stands in ``run_dir``, as ``(kind, text)``: kind ``finished``,
    ``checkpoint`` (the sweep goes on from it), ``rerun`` (started or failed, no checkpoint: run
    again from the start) or ``todo``; text the line a user reads (simulated seconds)."""
    if is_finished(run_dir, spec):
        try:
            summary = json.loads((run_dir / "summary.json").read_text())
        except (OSError, json.JSONDecodeError) as exc:
            return "finished", f"finished (summary.json unreadable: {exc})"
        how = "completed" if summary.get("completed") else \
            f"not completed: {summary.get('reason') or 'no reason given'}"
        sim = summary.get("sim_seconds")
        return "finished", f"finished, {how}" + (f", {float(sim):.1f} s simulated" if sim is not None else "")
    if (run_dir / CHECKPOINT).exists():
        from world import checkpoint  # only here: the sweep's parent otherwise needs no world

        try:
            head = checkpoint.header(str(run_dir))
            cfg = head["config"]
            at = int(head["step"]) * float(cfg["dt"])
            return "checkpoint", (f"checkpoint at {at:.1f} of {float(cfg['max_time']):.0f} s simulated "
                                  "(running, or goes on from it)")
        except (checkpoint.CheckpointError, KeyError, TypeError, ValueError) as exc:
            return "rerun", f"checkpoint unreadable ({exc}): runs again from the start"
    if (run_dir / FAILED_FILE).exists():
        lines = (run_dir / FAILED_FILE).read_text().strip().splitlines()
        return "rerun", f"failed: runs again ({lines[-1] if lines else 'no traceback'})"
    if run_dir.exists():
        return "rerun", "started, no checkpoint (running, or runs again from the start)"
    return "todo", "to run"


def _run_one(runner: str, spec: RunSpec, run_dir: Path) -> dict[str, Any]:
    """Worker-process body: run one configuration; never raises (failures are reported).
    An unfinished directory is emptied, but for a checkpoint the runner may go on from."""
    if (run_dir / CHECKPOINT).exists():  # the recording so far goes with it
        (run_dir / FAILED_FILE).unlink(missing_ok=True)
    elif run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    try:
        summary = resolve(runner)(dict(spec.params), run_dir) or {}
        if not (run_dir / "summary.json").exists():
            raise RuntimeError("the runner wrote no summary.json")
        (run_dir / RUN_FILE).write_text(json.dumps({"name": spec.name, "params": spec.params}))
        return {"ok": True, "completed": bool(summary.get("completed")),
                "reason": str(summary.get("reason", "")),
                "sim_seconds": summary.get("sim_seconds"), "wall": time.monotonic() - started}
    except Exception as exc:  # a failed run must not stop the sweep
        (run_dir / FAILED_FILE).write_text(traceback.format_exc())
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}".splitlines()[0],
                "wall": time.monotonic() - started}


def _child(runner: str, spec: RunSpec, run_dir: Path, results: Any) -> None:
    try:
        results.put((spec.name, _run_one(runner, spec, run_dir)))
    except KeyboardInterrupt:
        # Ctrl-C reaches the whole process group: the run has recorded what it had (its
        # summary says interrupted) and the parent reports the interruption; no traceback
        sys.exit(130)


def _run_parallel(runner: str, todo: list[RunSpec], runs_dir: Path, jobs: int):
    """Yield ``(spec, outcome)`` as runs finish, at most ``jobs`` child processes at a time.

    One spawned process per run (never fork: a runner may hold zenoh sessions), so runs
    cannot leak state into each other. On an interrupt (Ctrl-C, SIGTERM) the children are
    terminated; their half-written directories are rerun next time.
    """
    ctx = multiprocessing.get_context("spawn")
    results = ctx.Queue()
    pending = list(reversed(todo))
    running: dict[str, tuple[RunSpec, Any]] = {}
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        while pending or running:
            while pending and len(running) < jobs:
                spec = pending.pop()
                if is_finished(runs_dir / spec.name, spec):  # another sweep on this dir did it
                    yield spec, {"ok": True, "skipped": True, "wall": 0.0}
                    continue
                proc = ctx.Process(target=_child, args=(runner, spec, runs_dir / spec.name, results),
                                   name=f"sweep-{spec.name}")
                proc.start()
                running[spec.name] = (spec, proc)
            try:
                name, outcome = results.get(timeout=1.0)
            except queue.Empty:
                for name, (spec, proc) in list(running.items()):
                    if not proc.is_alive() and proc.exitcode not in (0, None):  # died hard
                        del running[name]
                        yield spec, {"ok": False, "wall": 0.0,
                                     "error": f"run process exited with code {proc.exitcode}"}
                continue
            if name not in running:  # already reported as dead (it crashed while exiting)
                continue
            spec, proc = running.pop(name)
            proc.join(timeout=30.0)
            if proc.is_alive():  # finished its run but hangs at exit: the result stands
                proc.terminate()
            yield spec, outcome
    finally:
        signal.signal(signal.SIGTERM, previous)
        for _, proc in running.values():
            proc.terminate()
        for _, proc in running.values():
            proc.join(timeout=10.0)


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _fmt_duration(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s"


class Progress:
    """Prints one line per finished run with counts, elapsed time and an ETA."""

    def __init__(self, total: int, skipped: int, jobs: int, stream: TextIO = sys.stderr):
        self.total, self.done, self.jobs, self.stream = total, skipped, jobs, stream
        self.new, self.failed, self.started = 0, 0, time.monotonic()

    def eta(self) -> float | None:
        if self.new == 0:
            return None
        return (time.monotonic() - self.started) / self.new * (self.total - self.done)

    def report(self, name: str, outcome: dict[str, Any]) -> None:
        self.done += 1
        if outcome.get("skipped"):
            print(f"[{self.done}/{self.total}] {name}: finished meanwhile by another sweep, kept",
                  file=self.stream, flush=True)
            return
        self.new += 1
        if not outcome["ok"]:
            self.failed += 1
            what = f"FAILED ({outcome['error']})"
        else:
            sim = outcome.get("sim_seconds")
            sim_txt = f", {sim:.1f} s simulated" if isinstance(sim, (int, float)) else ""
            what = ("completed" if outcome["completed"] else f"not completed: {outcome['reason']}") + sim_txt
        eta = self.eta()
        print(f"[{self.done}/{self.total}] {name}: {what} in {outcome['wall']:.1f} s wall | "
              f"elapsed {_fmt_duration(time.monotonic() - self.started)}, "
              f"ETA {_fmt_duration(eta) if eta is not None else '?'}",
              file=self.stream, flush=True)


def run_sweep(sweep: Sweep, out: Path, jobs: int, *, stream: TextIO = sys.stderr,
              sweep_text: str | None = None) -> dict[str, int]:
    """Run every unfinished run of ``sweep`` under ``out`` over ``jobs`` processes.

    Returns counts ``{"total", "skipped", "ran", "failed"}``. Tables are written by
    :func:`deploy.experiments.table.write_tables` afterwards.
    """
    out.mkdir(parents=True, exist_ok=True)
    if sweep_text is not None:
        (out / "sweep.toml").write_text(sweep_text, encoding="utf-8")
    runs_dir = out / "runs"
    todo = [s for s in sweep.runs if not is_finished(runs_dir / s.name, s)]
    skipped = len(sweep.runs) - len(todo)
    progress = Progress(len(sweep.runs), skipped, jobs, stream)
    print(f"sweep {sweep.name}: {len(sweep.runs)} runs, {skipped} already finished, "
          f"{len(todo)} to run on {jobs} process(es)", file=stream, flush=True)
    if todo:
        for spec, outcome in _run_parallel(sweep.runner, todo, runs_dir, jobs):
            progress.report(spec.name, outcome)
    return {"total": len(sweep.runs), "skipped": len(sweep.runs) - progress.new, "ran": progress.new,
            "failed": progress.failed}
