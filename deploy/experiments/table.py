"""The results table of a sweep: one row per run, and mean/std/n per configuration.

Columns of ``runs.csv``: the run's fields (``mission``, ``seed``, mission overrides such as
``workers``, ``guides``, ``shape``), then :func:`world.metrics.run_metrics`'s columns (times in
s, ``distortion`` Υ in m, ``speed`` in m/s, ``arrival_error`` and ``arrival_along`` in m),
``distortion_pair`` (Υ/(N−1), m: the mean change of one worker's distance to another),
``lobes_shaped`` and ``lobes_goal`` (the shape check, :func:`agents.shapecheck.lobe_ratio` of
the workers around the first stage's target angles at the end of shaping and at the end of the
run), ``left_behind`` (workers outside the largest group at the end, :func:`left_behind`) and
``distortion_norm`` (Υ over the largest Υ of the sweep), ``source`` and ``commit`` (the code
the run ran: :func:`world.environment.source`'s SHA-256, 12 hex digits, and git commit).
``results.csv`` and ``results.parquet`` hold, per configuration (the fields without the seed),
``<metric>_mean``, ``<metric>_std`` and ``<metric>_n`` (runs with a value) for every
numeric metric, ``runs`` (runs in the configuration), ``completed_rate`` and ``reasons``
(``reason:count`` pairs), and ``distortion_norm`` (the configuration's mean Υ over the largest
configuration mean).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from agents.shapecheck import groups, lobe_ratio
from world import metrics

from .runner import RUN_FILE

METRIC_COLUMNS = ("sim_seconds", "wall_seconds", "time_task_allocation", "time_shaping_setup",
                  "time_shaping", "time_movement", "distortion", "distortion_pair", "speed",
                  "arrival_error", "arrival_along", "lobes_shaped", "lobes_goal", "left_behind",
                  "n_fault", "n_error", "n_lost", "n_deadline_missed")


def collect_runs(out: Path) -> pd.DataFrame:
    """One row per finished run under ``out/runs`` (fields first, then metrics)."""
    rows: list[dict[str, Any]] = []
    for run_dir in sorted((out / "runs").glob("*")):
        if not (run_dir / RUN_FILE).exists() or not (run_dir / "summary.json").exists():
            continue
        params = json.loads((run_dir / RUN_FILE).read_text())["params"]
        row = {f: _cell(v) for f, v in params.items()}
        row["run"] = run_dir.name
        row.setdefault("shape", mission_shape(run_dir))
        for key, value in metrics.run_metrics(run_dir).items():
            row.setdefault(key, value)  # a field named like a metric (workers) keeps its value
        n = row.get("workers")
        row["distortion_pair"] = row["distortion"] / (n - 1) if isinstance(n, (int, np.integer)) \
            and n > 1 else float("nan")
        rec = read_recording(run_dir)  # read once for both checks
        row.update(shape_checks(rec))
        row["left_behind"] = left_behind(rec).get("count", float("nan"))
        row.update(run_source(run_dir))
        rows.append(row)
    df = pd.DataFrame(rows)
    if not df.empty:
        df["distortion_norm"] = metrics.normalize(df["distortion"].tolist())
    return df


def read_recording(run: Path | metrics.Recording | None) -> metrics.Recording | None:
    """A recording as read, or the one in directory ``run``; None if it cannot be read."""
    if run is None or isinstance(run, metrics.Recording):
        return run
    try:
        return metrics.load_recording(run)
    except metrics.RecordingError:
        return None


def shape_checks(run: Path | metrics.Recording | None) -> dict[str, float]:
    """``lobes_shaped`` and ``lobes_goal``: the workers' lobe ratio around the first stage's
    target angles at the end of shaping (t_s) and at the end of the run (t_f); NaN without a
    movement phase or with fewer than two distinct target angles. ``run``: a recording's
    directory or the recording read."""
    out = {"lobes_shaped": float("nan"), "lobes_goal": float("nan")}
    rec = read_recording(run)
    try:
        angles = [t[0] for t in rec.config["mission"]["stage"][0]["shape_targets"]]
    except (AttributeError, KeyError, IndexError, TypeError):
        return out
    t_s, t_f = metrics.all_in_state_time(rec, "movement"), metrics.completion_time(rec)
    workers = rec.ids_with_role("worker")
    # a handful of workers has no outline to measure
    if t_s is None or len(workers) < 10 or len({round(a, 6) for a in angles}) < 2:
        return out
    for key, t in (("lobes_shaped", t_s), ("lobes_goal", t_f)):
        xy = rec.positions(t, workers)
        out[key] = lobe_ratio(xy[~np.isnan(xy).any(axis=1)], angles)
    return out


def left_behind(run: Path | metrics.Recording | None) -> dict[str, Any]:
    """The workers' groups at the end of the run (:func:`agents.shapecheck.groups`, linked at
    the bond reach: the mission's CP ``fov`` + the worker's ``fov_margin``, m):
    ``{"count": workers outside the largest group, "groups": sizes, "link": m}``; empty for a
    run without workers or a recording that does not say the reach. ``run``: a recording's
    directory or the recording read."""
    rec = read_recording(run)
    try:
        mission = rec.config["mission"]
        link = float(mission["cp"]["fov"]) + float(mission["worker"]["fov_margin"])
    except (AttributeError, KeyError, TypeError, ValueError):
        return {}
    t_f = metrics.completion_time(rec)
    workers = metrics.survivors(rec, rec.ids_with_role("worker"), t_f)
    sizes = groups(rec.positions(t_f, workers), link) if len(workers) else []
    if not sizes:
        return {}
    return {"count": int(sum(sizes) - sizes[0]), "groups": sizes, "link": link}


def run_source(run_dir: Path) -> dict[str, str]:
    """``{"source", "commit"}`` of a recording: the code fingerprint (12 hex digits) and the
    git commit its config.json records; "" where it records none (an older recording)."""
    try:
        src = json.loads((run_dir / "config.json").read_text())["environment"]["source"]
        return {"source": str(src["sha256"])[:12], "commit": str(src.get("git") or "")}
    except (OSError, ValueError, TypeError, KeyError):
        return {"source": "", "commit": ""}


def mission_shape(run_dir: Path) -> str:
    """The shape(s) of the recorded mission ("clover", or "clover/circle" for two stages)."""
    try:
        mission = json.loads((run_dir / "config.json").read_text()).get("mission") or {}
        return "/".join(str(st["shape"]) for st in mission.get("stage", [])) or ""
    except (ValueError, TypeError, KeyError, AttributeError):
        return ""


def _cell(v: Any) -> Any:
    return json.dumps(v) if isinstance(v, (list, dict)) else v


def config_columns(runs: pd.DataFrame) -> list[str]:
    """The columns that identify a configuration: the run fields other than the seed."""
    metric_like = set(METRIC_COLUMNS) | {"run", "seed", "completed", "reason", "t_s", "t_f",
                                         "distortion_norm", "workers", "guides", "source", "commit"}
    fields = [c for c in runs.columns if c not in metric_like]
    # workers/guides identify a configuration even when they come from the mission defaults.
    return fields + [c for c in ("workers", "guides") if c in runs.columns]


def aggregate(runs: pd.DataFrame) -> pd.DataFrame:
    """Mean, std and n of every metric per configuration."""
    if runs.empty:
        return pd.DataFrame()
    keys = config_columns(runs)
    table = []
    for key, group in runs.groupby(keys, dropna=False, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        row: dict[str, Any] = dict(zip(keys, key))
        row["runs"] = len(group)
        row["completed_rate"] = float(group["completed"].astype(float).mean())
        counts = group["reason"].fillna("").value_counts()
        row["reasons"] = ";".join(f"{r}:{n}" for r, n in sorted(counts.items()))
        for col in METRIC_COLUMNS:
            if col in group:
                vals = pd.to_numeric(group[col], errors="coerce")
                row[f"{col}_mean"] = float(vals.mean()) if vals.notna().any() else float("nan")
                row[f"{col}_std"] = float(vals.std(ddof=1)) if vals.notna().sum() > 1 else float("nan")
                row[f"{col}_n"] = int(vals.notna().sum())
        table.append(row)
    df = pd.DataFrame(table)
    df["distortion_norm"] = metrics.normalize(df["distortion_mean"].tolist())
    return df


def write_tables(out: Path) -> pd.DataFrame:
    """Write runs.csv, results.csv and results.parquet under ``out``; return the results."""
    runs = collect_runs(out)
    runs.to_csv(out / "runs.csv", index=False)
    results = aggregate(runs)
    results.to_csv(out / "results.csv", index=False)
    if not results.empty:
        results.to_parquet(out / "results.parquet", index=False)
    return results
