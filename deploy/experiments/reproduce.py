"""Rerun a recorded run and compare trajectories: is this recording reproducible with this code?

A lockstep run's trajectory is a function of its resolved config (``config.json``: seed,
robots, mission, world) and of the code; on one machine with the same library versions it is
bit-identical between runs, in-process or over zenoh (docs/architecture.md). So rerunning
``config.json`` in this process (``world.inprocess``) and comparing ``trajectory.csv`` byte
for byte says whether the code that runs now gives the recorded run, also across commits.
With ``until`` (simulated s) only the steps before it are rerun and compared: a cheap check
of a long run. Real-time and physical runs depend on wall-clock timing and are not
reproducible this way.
"""
from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

TRAJECTORY = "trajectory.csv"


class ReproduceError(Exception):
    """A directory that cannot be reproduced (the message says why)."""


@dataclass
class Outcome:
    """One run's comparison: ``identical`` over ``rows`` trajectory rows up to ``time`` (s);
    else the first differing row (1-based, header excluded) and both versions of it."""

    run: str
    identical: bool
    rows: int
    time: float
    recorded_code: str
    code: str
    row: int | None = None
    recorded: str | None = None
    now: str | None = None


def run_dirs(paths: list[Path]) -> list[Path]:
    """The run directories among ``paths``: a run's out dir itself, or every run of a sweep
    dir (``DIR/runs/*`` holding a summary), in name order."""
    out: list[Path] = []
    for p in paths:
        if (p / "config.json").is_file():
            out.append(p)
        elif (p / "runs").is_dir():
            found = sorted(d for d in (p / "runs").iterdir() if (d / "summary.json").is_file())
            if not found:
                raise ReproduceError(f"{p}: a sweep dir without finished runs")
            out.extend(found)
        else:
            raise ReproduceError(f"{p}: neither a run's out dir (config.json) nor a sweep dir "
                                 "(runs/)")
    return out


def _code(src: dict[str, Any] | None) -> str:
    if not src:
        return "not recorded"
    git = src.get("git")
    return f"{str(src.get('sha256', ''))[:12]}" + (f" (git {git})" if git else "")


def _lines(path: Path) -> Iterator[str]:
    with open(path, encoding="utf-8", newline="") as f:
        yield from f


def reproduce(run_dir: Path, until: float | None = None,
              progress: Callable[[float, float], None] | None = None) -> Outcome:
    """Rerun ``run_dir``'s config in this process (to ``until`` s if given) and compare;
    ``progress(simulated s, of s)`` about every 10 s of wall time."""
    from world.environment import source
    from world.inprocess import run_inprocess

    try:
        cfg = json.loads((run_dir / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ReproduceError(f"{run_dir}: config.json unreadable: {exc}") from None
    if not isinstance(cfg, dict):
        raise ReproduceError(f"{run_dir}: config.json: expected an object")
    if cfg.get("clock", "lockstep") != "lockstep":
        raise ReproduceError(f"{run_dir}: a {cfg.get('clock')!r} run depends on wall-clock "
                             "timing; only lockstep runs are reproducible")
    recorded = run_dir / TRAJECTORY
    if not recorded.is_file():
        raise ReproduceError(f"{run_dir}: no {TRAJECTORY}")
    if until is not None:
        cfg["max_time"] = min(float(until), float(cfg.get("max_time", until)))
    env = cfg.get("environment") if isinstance(cfg.get("environment"), dict) else {}
    out = Path(tempfile.mkdtemp(prefix="smartswarm-reproduce-"))
    try:
        end = float(cfg.get("max_time", 0.0))
        run_inprocess(cfg, str(out), progress_every=10.0,
                      progress=None if progress is None else lambda i: progress(i["time"], end))
        return _compare(run_dir.name, recorded, out / TRAJECTORY, until is None,
                        _code(env.get("source")), _code(source()))
    finally:
        shutil.rmtree(out, ignore_errors=True)


def _last_line(path: Path) -> str:
    """The file's last line (read from its end: a recording can be hundreds of MB)."""
    with open(path, "rb") as f:
        f.seek(0, 2)
        pos, tail = f.tell(), b""
        while pos > 0 and tail.count(b"\n") < 2:
            step = min(pos, 1 << 16)
            pos -= step
            f.seek(pos)
            tail = f.read(step) + tail
    return tail.rstrip(b"\r\n").rsplit(b"\n", 1)[-1].decode("utf-8")


def _compare(name: str, recorded: Path, now: Path, whole: bool, recorded_code: str,
             code: str) -> Outcome:
    """Row by row, streaming both files; a partial rerun is compared up to the step before its
    last (the step it was cut at)."""
    cut = None if whole else _last_line(now).split(",", 1)[0]
    rows, last = 0, None
    old_iter = _lines(recorded)
    for i, line in enumerate(_lines(now)):
        if i and line.split(",", 1)[0] == cut:
            break
        old = next(old_iter, None)
        if old != line:
            return Outcome(name, False, rows, _time_of(last), recorded_code, code, row=i,
                           recorded=None if old is None else old.rstrip("\r\n"),
                           now=line.rstrip("\r\n"))
        if i:
            rows, last = rows + 1, line
    if whole:
        extra = next(old_iter, None)
        if extra is not None:  # the recording goes on where the rerun ended
            return Outcome(name, False, rows, _time_of(last), recorded_code, code, row=rows + 1,
                           recorded=extra.rstrip("\r\n"), now=None)
    return Outcome(name, True, rows, _time_of(last), recorded_code, code)


def _time_of(line: str | None) -> float:
    """The simulated time (s) of a trajectory row, 0 before the first."""
    return 0.0 if line is None else float(line.split(",", 2)[1])
