"""The paper's figures as PNG files (matplotlib, headless Agg backend).

Every function takes data already loaded (recordings, tables) and a PNG path, draws one
figure and returns the path. Lengths are in m, times in s.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")  # headless: reports are made on servers and in CI
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from world.metrics import GUIDE_STATES, Recording  # noqa: E402

STATE_COLOURS = {"task_allocation": "#4c72b0", "shaping_setup": "#dd8452",
                 "shaping": "#55a868", "movement": "#c44e52"}


def _save(fig: plt.Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def mission_goals(rec: Recording) -> np.ndarray:
    """The goals (m, world frame) of the recorded mission's stages, float[k, 2] (maybe empty)."""
    mission = rec.config.get("mission") or {}
    pts = [t for st in mission.get("stage", []) if isinstance(st, dict)
           for t in st.get("targets", []) if isinstance(t, (list, tuple)) and len(t) == 2]
    return np.array(pts, dtype=float).reshape(-1, 2)


def trajectories(recordings: dict[str, Recording], path: Path) -> Path:
    """One panel per label (shape): worker paths in grey, guide paths in colour."""
    n = max(1, len(recordings))
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 4.2), squeeze=False, layout="constrained")
    for ax, (label, rec) in zip(axes[0], recordings.items()):
        workers, guides = set(rec.ids_with_role("worker")), set(rec.ids_with_role("guide"))
        for col, rid in enumerate(rec.ids):
            xy = rec.xy[:, col]
            if rid in workers:
                ax.plot(xy[:, 0], xy[:, 1], color="0.6", lw=0.4, alpha=0.6)
                ax.plot(xy[-1, 0], xy[-1, 1], "o", color="0.3", ms=2)
            elif rid in guides:
                line, = ax.plot(xy[:, 0], xy[:, 1], lw=1.0)
                ax.plot(xy[-1, 0], xy[-1, 1], "^", color=line.get_color(), ms=5)
        goals = mission_goals(rec)
        if len(goals):
            ax.plot(goals[:, 0], goals[:, 1], "*", color="gold", mec="k", ms=12, label="goal")
            ax.legend(loc="best", fontsize=8)
        ax.set_title(label)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.3)
    return _save(fig, path)


def state_times(results: pd.DataFrame, labels: Sequence[str], path: Path) -> Path:
    """Stacked bars: mean seconds per guide state, one bar per configuration."""
    fig, ax = plt.subplots(figsize=(max(5.0, 0.6 * len(labels) + 2), 4.0))
    x = np.arange(len(labels))
    bottom = np.zeros(len(labels))
    for state in GUIDE_STATES:
        col = f"time_{state}_mean"
        vals = results[col].fillna(0.0).to_numpy() if col in results else np.zeros(len(labels))
        ax.bar(x, vals, bottom=bottom, color=STATE_COLOURS[state], label=state.replace("_", " "))
        bottom += vals
    ax.set_xticks(x, labels, rotation=45, ha="right")
    ax.set_ylabel("time (s, simulated)")
    # Above the axes: the bars fill the plot to the top, a legend inside would hide them.
    ax.legend(fontsize=8, ncol=len(GUIDE_STATES), loc="lower center", bbox_to_anchor=(0.5, 1.0),
              frameon=False)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


def distortion(results: pd.DataFrame, labels: Sequence[str], path: Path) -> Path:
    """Bars of mean Υ (m) with one std, and the normalized Υ on the right axis."""
    fig, ax = plt.subplots(figsize=(max(5.0, 0.6 * len(labels) + 2), 4.0))
    x = np.arange(len(labels))
    ax.bar(x, results["distortion_mean"].to_numpy(), yerr=results["distortion_std"].fillna(0.0),
           color="#8172b3", capsize=3)
    ax.set_xticks(x, labels, rotation=45, ha="right")
    ax.set_ylabel("distortion Υ (m)")
    top = np.nanmax(results["distortion_mean"].to_numpy()) if len(results) else 0.0
    right = ax.twinx()
    lo, hi = ax.get_ylim()
    right.set_ylim(lo / top, hi / top) if np.isfinite(top) and top > 0 else right.set_ylim(0, 1)
    right.set_ylabel("normalized Υ")
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


def cp_propagation(cp: pd.DataFrame, path: Path) -> Path:
    """CP propagation time (s) against worker count, one series per guide count (offset)."""
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    stats = cp.groupby(["guides", "workers"])["seconds"].agg(["mean", "std"]).reset_index()
    guide_counts = sorted(stats["guides"].unique())
    for k, g in enumerate(guide_counts):
        s = stats[stats["guides"] == g]
        # Markers offset a little along x, as in the paper, so series do not hide each other.
        offset = 1.0 + 0.04 * (k - (len(guide_counts) - 1) / 2)
        ax.errorbar(s["workers"] * offset, s["mean"], yerr=s["std"].fillna(0.0), marker="o",
                    capsize=3, label=f"{g} guide{'s' if g > 1 else ''}")
    ax.set_xscale("log")
    ax.set_xlabel("workers")
    ax.set_ylabel("propagation time (s)")
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)


def distortion_vs_workers(results: pd.DataFrame, path: Path) -> Path:
    """Mean Υ (m, one std as error bars) against the number of workers, one line per shape;
    ``results`` needs the columns ``shape``, ``workers``, ``distortion_mean`` and
    ``distortion_std``."""
    fig, ax = plt.subplots(figsize=(5.0, 3.8))
    for shape, group in results.sort_values("workers").groupby("shape", sort=True):
        ax.errorbar(group["workers"], group["distortion_mean"],
                    yerr=group["distortion_std"].fillna(0.0), marker="o", capsize=3, label=shape)
    ax.set_xscale("log")
    ax.set_xlabel("workers")
    ax.set_ylabel("distortion Υ (m)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def snapshots(recordings: dict[str, Recording], times: dict[str, float], path: Path) -> Path:
    """One panel per label at ``times[label]`` (s): the robots as discs of their true size
    (workers grey, guides red), the workers' outline as the shape check measures it
    (agents.shapecheck.outline) and the guides' target directions from the workers' centroid;
    the title gives the lobe ratio (a round cluster about 1, a lobed shape formed above
    FORMED; for the circle, whose guides press a round rear arc, about 1)."""
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle, Polygon

    from agents.shapecheck import FORMED, lobe_ratio, outline

    n = max(1, len(recordings))
    cols = min(n, 4)
    rows = (n + cols - 1) // cols
    # constrained: a two-line title does not run into the panel above it
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.6 * rows), squeeze=False,
                             layout="constrained")
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, (label, rec) in zip(axes.flat, recordings.items()):
        t = times[label]
        w = rec.positions(t, rec.ids_with_role("worker"))
        g = rec.positions(t, rec.ids_with_role("guide"))
        w, g = w[~np.isnan(w).any(axis=1)], g[~np.isnan(g).any(axis=1)]
        radius = float((rec.config.get("world") or {}).get("radius", 0.0704))
        stage = ((rec.config.get("mission") or {}).get("stage") or [{}])[0]
        targets = stage.get("shape_targets", [])
        title = f"{label} (t = {t:.0f} s)"
        if len(w) >= 3:
            c = w.mean(axis=0)
            ax.add_patch(Polygon(outline(w), closed=True, facecolor="#4c72b0", alpha=0.12,
                                 edgecolor="#4c72b0", lw=1.0))
            reach = float(np.hypot(*(w - c).T).max()) * 1.3
            for angle, _ in targets:
                ax.plot([c[0], c[0] + reach * np.cos(angle)], [c[1], c[1] + reach * np.sin(angle)],
                        ":", color="#c44e52", lw=0.8)
            if len({round(a, 6) for a, _ in targets}) >= 2:
                ratio = lobe_ratio(w, [a for a, _ in targets])
                if stage.get("shape") == "circle":  # no lobes: a round cluster is the shape
                    title += f"\nlobes {ratio:.2f} (a circle: about 1)"
                else:
                    title += f"\nlobes {ratio:.2f} ({'formed' if ratio > FORMED else 'not formed'})"
        ax.add_collection(PatchCollection([Circle(p, radius) for p in w], facecolor="0.45",
                                          edgecolor="none"))
        ax.add_collection(PatchCollection([Circle(p, radius) for p in g], facecolor="#c44e52",
                                          edgecolor="0.15", lw=0.6))
        ax.autoscale_view()
        ax.set_title(title, fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    return _save(fig, path)
