"""`smartswarm report DIR`: the figures of a sweep (and of a CP propagation sweep) and a
Markdown report embedding them with the results table.

DIR is a sweep's out dir (``results.csv``, ``runs.csv``, ``runs/``) and/or holds
``cpprop.csv`` (from ``smartswarm cp-propagation --sweep --out DIR``). Figures go to
``DIR/figures/*.png``; the report is ``DIR/report.md``.
"""
from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from world.metrics import GUIDE_STATES, load_recording

from . import figures
from .runner import FAILED_FILE
from .table import config_columns

TABLE_METRICS = [(f"time_{s}", s.replace("_", " ") + " (s)") for s in GUIDE_STATES] + [
    ("distortion", "Υ (m)"), ("speed", "speed (m/s)"), ("sim_seconds", "sim time (s)")]


class ReportError(ValueError):
    """DIR holds nothing to report on."""


def config_labels(results: pd.DataFrame, runs: pd.DataFrame) -> list[str]:
    """Short labels for the configurations: the fields that vary between them."""
    keys = [k for k in config_columns(runs) if k in results.columns]
    text = results[keys].astype(str)
    varying: list[str] = []
    for k in keys:
        if text[k].nunique() < 2:
            continue
        # Skip a field the ones kept already determine (a mission's shape, say).
        if varying and text.groupby(varying)[k].nunique().max() == 1:
            continue
        varying.append(k)
    varying = varying or keys[:1]
    return [", ".join(f"{k}={row[k]}" for k in varying) for _, row in results.iterrows()]


def _fmt(mean: float, std: float | None = None, digits: int = 2) -> str:
    if mean is None or not math.isfinite(mean):
        return "–"
    if std is None or not math.isfinite(std):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def markdown_table(results: pd.DataFrame, labels: list[str]) -> str:
    head = ["configuration", "n", "completed"] + [name for _, name in TABLE_METRICS] + ["Υ norm."]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, (_, row) in zip(labels, results.iterrows()):
        cells = [label, str(int(row["runs"])), f"{row['completed_rate']:.0%}"]
        for col, _ in TABLE_METRICS:
            digits = 4 if col == "speed" else (3 if col == "distortion" else 1)
            cells.append(_fmt(row.get(f"{col}_mean"), row.get(f"{col}_std"), digits))
        cells.append(_fmt(row.get("distortion_norm"), None, 2))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def cp_table(cp: pd.DataFrame) -> str:
    stats = cp.groupby(["workers", "guides"]).agg(
        steps=("steps", "mean"), steps_std=("steps", "std"), seconds=("seconds", "mean"),
        n=("steps", "size"), all_reached=("reached", "all")).reset_index()
    lines = ["| workers | guides | steps | seconds | n | all reached |", "|---|---|---|---|---|---|"]
    for _, r in stats.iterrows():
        lines.append(f"| {int(r['workers'])} | {int(r['guides'])} | {_fmt(r['steps'], r['steps_std'], 1)} "
                     f"| {_fmt(r['seconds'], None, 2)} | {int(r['n'])} | {'yes' if r['all_reached'] else 'no'} |")
    return "\n".join(lines)


def representative_runs(runs: pd.DataFrame, out: Path) -> dict[str, Path]:
    """Per shape (or mission), the completed run with the fewest workers and lowest seed."""
    by = "shape" if "shape" in runs.columns else "mission"
    picked: dict[str, Path] = {}
    ordered = runs.sort_values([c for c in ("workers", "seed") if c in runs.columns])
    for label, group in ordered.groupby(by, sort=True):
        done = group[group["completed"].astype(bool)]
        row = (done if len(done) else group).iloc[0]
        picked[str(label)] = out / "runs" / str(row["run"])
    return picked


def _last_line(path: Path) -> str:
    lines = [line for line in path.read_text(errors="replace").splitlines() if line.strip()]
    return lines[-1].strip() if lines else "(no traceback)"


def write_report(out: Path, cp_csv: Path | None = None, title: str | None = None) -> Path:
    """Make the figures and ``report.md`` under ``out``; returns the report's path.

    ``title`` defaults to "Experiment report: <the directory's name>".
    """
    out = Path(out)
    fig_dir = out / "figures"
    sections = [f"# {title or f'Experiment report: {out.name}'}", ""]
    have_sweep = (out / "results.csv").exists() and (out / "runs.csv").exists()
    cp_csv = cp_csv or (out / "cpprop.csv")
    if not have_sweep and not cp_csv.exists():
        raise ReportError(f"report: {out} holds neither results.csv + runs.csv (smartswarm sweep) "
                          "nor cpprop.csv (smartswarm cp-propagation --sweep)")
    if have_sweep:
        try:
            results, runs = pd.read_csv(out / "results.csv"), pd.read_csv(out / "runs.csv")
        except pd.errors.EmptyDataError:
            results = pd.DataFrame()
        if results.empty:
            raise ReportError(f"report: {out / 'results.csv'} has no finished runs")
        labels = config_labels(results, runs)
        recs = {k: load_recording(p) for k, p in representative_runs(runs, out).items()}
        figures.trajectories(recs, fig_dir / "trajectories.png")
        figures.state_times(results, labels, fig_dir / "state_times.png")
        figures.distortion(results, labels, fig_dir / "distortion.png")
        sections += [
            "## Results per configuration", "",
            "Mean ± sample std over seeds; times are simulated seconds per guide state (first "
            "guide to enter until last guide to leave); Υ is the workers' distortion between "
            "the end of shaping and the end of the run, normalized by the largest mean.", "",
            markdown_table(results, labels), "",
            "## Trajectories", "", "One run per shape: workers grey, guides coloured.", "",
            "![trajectories](figures/trajectories.png)", "",
            "## Time per state", "", "![time per state](figures/state_times.png)", "",
            "## Distortion", "", "![distortion](figures/distortion.png)", "",
        ]
        reasons = results[results["completed_rate"] < 1.0]
        if len(reasons):
            sections += ["## Runs that did not complete", ""]
            sections += [f"- {lab}: {r}" for lab, r in zip(
                [labels[i] for i in reasons.index], reasons["reasons"])] + [""]
    failed = sorted((out / "runs").glob(f"*/{FAILED_FILE}")) if (out / "runs").is_dir() else []
    if failed:
        sections += ["## Runs that failed (rerun them with the same sweep command)", ""]
        sections += [f"- {p.parent.name}: {_last_line(p)}" for p in failed] + [""]
    if cp_csv.exists():
        cp = pd.read_csv(cp_csv)
        figures.cp_propagation(cp, fig_dir / "cp_propagation.png")
        sections += ["## CP propagation", "",
                     "Steps (0.1 s each) from a guide's put until every worker holds the value.", "",
                     cp_table(cp), "", "![CP propagation](figures/cp_propagation.png)", ""]
    path = out / "report.md"
    path.write_text("\n".join(sections), encoding="utf-8")
    return path
