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

from world.metrics import GUIDE_STATES, Recording, all_in_state_time, load_recording

from . import figures
from .runner import FAILED_FILE
from .table import config_columns, write_tables

TABLE_METRICS = [(f"time_{s}", s.replace("_", " ") + " (s)") for s in GUIDE_STATES] + [
    ("distortion", "Υ (m)"), ("distortion_pair", "Υ/(N−1) (m)"), ("speed", "speed (m/s)"),
    ("arrival_error", "arrival error (m)"), ("arrival_along", "past (+) / short (−) (m)"),
    ("lobes_shaped", "lobes shaped"),
    ("lobes_goal", "lobes at goal"), ("left_behind", "left behind"),
    ("sim_seconds", "sim time (s)")]
DIGITS = {"speed": 4, "distortion": 2, "distortion_pair": 3, "arrival_error": 2,
          "arrival_along": 2, "lobes_shaped": 2, "lobes_goal": 2, "left_behind": 1}
#: the paper's grid missions: "<shape>-<workers>", goal 10 m along +x
GRID_MISSION = r"^(clover|dumbbell|circle)-\d+$"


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
            digits = DIGITS.get(col, 1)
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


def representative_runs(runs: pd.DataFrame, out: Path, by: str | None = None) -> dict[str, Path]:
    """Per value of ``by`` (default: the shape, else the mission), the completed run with the
    fewest workers and lowest seed."""
    by = by or ("shape" if "shape" in runs.columns else "mission")
    picked: dict[str, Path] = {}
    ordered = runs.sort_values([c for c in ("workers", "seed") if c in runs.columns])
    for label, group in ordered.groupby(by, sort=True):
        done = group[group["completed"].astype(bool)]
        row = (done if len(done) else group).iloc[0]
        picked[str(label)] = out / "runs" / str(row["run"])
    return picked


def grid_table(results: pd.DataFrame) -> pd.DataFrame:
    """The paper-grid configurations (missions ``<shape>-<workers>``), one row each, sorted by
    shape and workers; empty when the results hold none."""
    if "mission" not in results.columns or "workers" not in results.columns:
        return pd.DataFrame()
    grid = results[results["mission"].astype(str).str.match(GRID_MISSION)].copy()
    if grid.empty:
        return grid
    grid["shape"] = grid["mission"].astype(str).str.split("-").str[0]
    return grid.sort_values(["shape", "workers"]).reset_index(drop=True)


#: a difference between two configurations' means is "clear" when it exceeds this many
#: standard errors of the difference (sqrt(se_a² + se_b²), se = std / sqrt(runs))
CLEAR_SE = 2.0
SAME = 1e-9  # relative: means closer than this are equal (sums of 0.1 s steps differ in the last bits)


def _same(x: float, y: float) -> bool:
    return abs(x - y) <= SAME * max(1.0, abs(x), abs(y))


def _series(grid: pd.DataFrame, shape: str, col: str) -> list[tuple[int, float, float]]:
    """(workers, mean, standard error) of ``<col>_mean`` per N for one shape; the standard
    error is NaN with fewer than two runs."""
    rows = grid[grid["shape"] == shape]
    return [(int(w), float(m), _se(r, col)) for (_, r), w, m in
            zip(rows.iterrows(), rows["workers"], rows[f"{col}_mean"]) if math.isfinite(m)]


def _se(row: pd.Series, col: str) -> float:
    n = float(row.get(f"{col}_n", 1) or 1)
    sd = float(row.get(f"{col}_std", float("nan")))
    return sd / math.sqrt(n) if n >= 2 and math.isfinite(sd) else float("nan")


def _clear(a: tuple, b: tuple) -> bool | None:
    """Whether means a[1] and b[1] differ by more than CLEAR_SE standard errors (None: no spread)."""
    se = math.hypot(a[2], b[2])
    return None if not math.isfinite(se) else (not _same(a[1], b[1])
                                               and abs(b[1] - a[1]) > CLEAR_SE * se)


def _all(flags: list[bool | None]) -> bool | None:
    return None if not flags or None in flags else all(flags)


def _trend(points: list[tuple], rising: bool) -> tuple[bool | None, bool | None]:
    """(every step goes the way ``rising`` says, every step is clear of the spread)."""
    if len(points) < 2:
        return None, None
    pairs = list(zip(points, points[1:]))
    return (all(not _same(a[1], b[1]) and ((b[1] > a[1]) if rising else (b[1] < a[1]))
                for a, b in pairs),
            _all([_clear(a, b) for a, b in pairs]))


def _show(points: list[tuple], digits: int = 1) -> str:
    return ", ".join(f"N={w}: {m:.{digits}f}" + (f" ± {se:.{digits}f}" if math.isfinite(se) else "")
                     for w, m, se in points) or "no data"


def _extreme(grid: pd.DataFrame, n: int, col: str, shape: str, lowest: bool):
    """At N = n: (``shape`` has the lowest/highest mean, clear of the runner-up, evidence)."""
    rows = grid[grid["workers"] == n]
    pts = {sh: (n, float(r[f"{col}_mean"]), _se(r, col)) for sh, r in
           zip(rows["shape"], (r for _, r in rows.iterrows())) if math.isfinite(r[f"{col}_mean"])}
    if len(pts) < 2 or shape not in pts:
        return None
    order = sorted(pts, key=lambda sh: pts[sh][1], reverse=not lowest)
    best, second = order[0], order[1]
    # a tie with the runner-up is not "the lowest" (or highest)
    return (best == shape and not _same(pts[best][1], pts[second][1]), _clear(pts[best], pts[second]),
            f"N={n}: " + ", ".join(f"{sh} {pts[sh][1]:.{0 if col.startswith('time') else 2}f}"
                                   for sh in order))


Claim = tuple[str, "bool | None", "bool | None", str]


def paper_claims(grid: pd.DataFrame) -> list[Claim]:
    """The paper's qualitative claims checked on the grid's means: ``(claim, holds, clear,
    evidence)``; ``holds`` is None where the grid lacks the data to decide, ``clear`` whether
    every comparison it rests on is beyond CLEAR_SE standard errors (None: single runs)."""
    out: list[Claim] = []
    shapes = sorted(set(grid["shape"])) if len(grid) else []
    sizes = sorted(set(grid["workers"])) if len(grid) else []
    alloc = [(sh, _series(grid, sh, "time_task_allocation")) for sh in shapes]
    trends = [_trend(p, True) for _, p in alloc]
    out.append(("Task allocation time grows with N", _all([t[0] for t in trends]),
                _all([t[1] for t in trends]),
                "; ".join(f"{sh}: {_show(p)} s" for sh, p in alloc)))
    moves = [e for e in (_extreme(grid, n, "time_movement", "circle", True) for n in sizes) if e]
    out.append(("The circle has the shortest movement", _all([e[0] for e in moves]),
                _all([e[1] for e in moves]), "; ".join(e[2] for e in moves) + " s" if moves
                else "no data"))
    for sh in ("clover", "circle"):
        pts = _series(grid, sh, "distortion")
        holds, clear = _trend(pts, True)
        out.append((f"{sh.capitalize()} distortion grows with N", holds, clear,
                    f"Υ (m): {_show(pts, 2)}"))
    pts = _series(grid, "dumbbell", "distortion")
    falls, falls_clear = _trend(pts, False)
    out.append(("Dumbbell distortion falls with N", falls, falls_clear,
                f"dumbbell Υ (m): {_show(pts, 2)}"))
    tops = [e for e in (_extreme(grid, n, "distortion", "dumbbell", False) for n in sizes) if e]
    out.append(("Dumbbell distortion is the highest", _all([e[0] for e in tops]),
                _all([e[1] for e in tops]), "; ".join(e[2] for e in tops) + " m" if tops
                else "no data"))
    return out


def claims_section(grid: pd.DataFrame) -> list[str]:
    lines = ["## The paper's claims", "",
             "Checked on the means above (missions `<shape>-<N>`, goal 10 m along +x); a verdict "
             f"is *beyond the spread* when every difference it rests on exceeds {CLEAR_SE:g} "
             "standard errors (mean ± standard error in the evidence).", "",
             "| claim | verdict | evidence |", "|---|---|---|"]
    for claim, holds, clear, evidence in paper_claims(grid):
        verdict = "not decided (too few configurations)" if holds is None else \
            ("holds" if holds else "does not hold")
        if holds is not None:
            verdict += {True: ", beyond the spread", False: ", within the spread",
                        None: " (one run per configuration)"}[clear]
        lines.append(f"| {claim} | {verdict} | {evidence} |")
    return lines + [""]


def formed_times(recs: dict[str, Recording]) -> dict[str, float]:
    """Per recording, the end of shaping (every guide in movement), or its last frame."""
    out = {}
    for label, rec in recs.items():
        t = all_in_state_time(rec, "movement")
        out[label] = t if t is not None else float(rec.times[-1]) if len(rec.times) else 0.0
    return out


def provenance_section(runs: pd.DataFrame) -> list[str]:
    """Which code the runs ran (``runs.csv``'s ``source`` and ``commit``): one line when every
    run ran the same, else a warning with the runs per version."""
    if runs.empty:
        return []
    # an older runs.csv lacks the columns: its runs count as "code not recorded"
    keys = runs.reindex(columns=["source", "commit"]).astype(object)
    keys = keys.where(keys.notna(), "").astype(str)
    groups = keys.groupby(["source", "commit"], sort=True).size()

    def name(src: str, commit: str) -> str:
        if not src:
            return "code not recorded"
        return f"code `{src}`" + (f" (git `{commit}`)" if commit else "")

    if len(groups) == 1:
        (src, commit), n = next(iter(groups.items()))
        return ["## Code", "", f"All {n} runs ran the same {name(src, commit)} (SHA-256 of agents/, "
                "runtime/ and world/, 12 hex digits).", ""]
    lines = ["## Code", "", f"**The runs ran {len(groups)} versions of the code**: results of "
             "different versions are one experiment only if they give the same trajectories; "
             "`smartswarm reproduce DIR --until S` compares the recorded runs with the code "
             "installed now, or rerun the sweep at one commit.", ""]
    label = runs["mission"].astype(str) if "mission" in runs.columns else runs["run"].astype(str)
    for (src, commit), n in groups.items():
        mine = label[(keys["source"] == src) & (keys["commit"] == commit)]
        lines.append(f"- {name(src, commit)}: {n} run(s): {', '.join(sorted(set(mine)))}")
    return lines + [""]


def _last_line(path: Path) -> str:
    lines = [line for line in path.read_text(errors="replace").splitlines() if line.strip()]
    return lines[-1].strip() if lines else "(no traceback)"


def write_report(out: Path, cp_csv: Path | None = None, title: str | None = None) -> Path:
    """Make the figures and ``report.md`` under ``out``; returns the report's path. With a
    sweep's ``runs/`` there, its tables (runs.csv, results.csv) are written again first.

    ``title`` defaults to "Experiment report: <the directory's name>".
    """
    out = Path(out)
    fig_dir = out / "figures"
    sections = [f"# {title or f'Experiment report: {out.name}'}", ""]
    if (out / "runs").is_dir():
        # the tables from every run finished by now (a sweep still running, or interrupted,
        # last wrote them when it stopped)
        write_tables(out)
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
        shaped = {k: load_recording(p) for k, p in representative_runs(
            runs, out, "mission" if "mission" in runs.columns else None).items()}
        figures.snapshots(shaped, formed_times(shaped), fig_dir / "shapes.png")
        grid = grid_table(results)
        sections += provenance_section(runs)
        sections += [
            "## Results per configuration", "",
            "Mean ± sample std over seeds; times are simulated seconds per guide state (first "
            "guide to enter until last guide to leave); Υ is the workers' distortion between "
            "the end of shaping and the end of the run, normalized by the largest mean; "
            "\"left behind\" counts the workers outside the largest group at the end (groups "
            "linked within the bond reach, CP fov + fov_margin: no chain of bonds ties them to "
            "the formation).", "",
            markdown_table(results, labels), "",
            "## Trajectories", "", "One run per shape: workers grey, guides coloured.", "",
            "![trajectories](figures/trajectories.png)", "",
            "## Time per state", "", "![time per state](figures/state_times.png)", "",
            "## Distortion", "", "![distortion](figures/distortion.png)", "",
            "## Formed shapes", "", "One run per mission at the end of shaping: workers grey, "
            "guides red, the guides' target directions dotted.", "",
            "![formed shapes](figures/shapes.png)", "",
        ]
        if len(grid):
            figures.distortion_vs_workers(grid, fig_dir / "distortion_vs_workers.png")
            sections += ["## Distortion against swarm size", "",
                         "![distortion vs N](figures/distortion_vs_workers.png)", ""]
            sections += claims_section(grid)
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
