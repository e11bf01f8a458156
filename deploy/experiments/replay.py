"""Animations of a recorded run: workers and guides coloured by role and state.

Frames are the recorded steps of ``trajectory.csv`` (subsampled to at most ``max_frames``);
a robot's state at a frame is the last ``state`` (or, for workers, ``mode``) its status events
reported up to that time. Written with matplotlib's Pillow writer (``.gif``) or ffmpeg
(``.mp4``, when ffmpeg is installed).
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from world.metrics import Recording, load_recording  # noqa: E402

from .figures import STATE_COLOURS  # noqa: E402

FORMATS = (".gif", ".mp4")
ROLE_COLOURS = {"worker": "#7f7f7f", "guide": "#000000"}
OTHER_COLOURS = ("#8172b3", "#937860", "#da8bc3", "#8c8c8c", "#ccb974", "#64b5cd")


class ReplayError(ValueError):
    """Bad replay options; the message names the option and the accepted values."""


def state_timeline(rec: Recording, frame_times: np.ndarray) -> list[list[str]]:
    """Per frame, per robot (in ``rec.ids`` order): its state label ('' when none yet)."""
    col = {int(r): k for k, r in enumerate(rec.ids)}
    current = [""] * len(rec.ids)
    out: list[list[str]] = []
    events = [e for e in rec.events if e["kind"] == "status" and e.get("robot") in col
              and ("state" in e or "mode" in e)]
    k = 0
    for t in frame_times:
        while k < len(events) and float(events[k].get("time", 0.0)) <= t + 1e-9:
            ev = events[k]
            current[col[ev["robot"]]] = str(ev.get("state", ev.get("mode")))
            k += 1
        out.append(list(current))
    return out


def _colour_map(labels: set[str]) -> dict[str, str]:
    """Guide states in mission order with their report colours, then any other label."""
    extra = iter(OTHER_COLOURS * 4)
    ordered = [s for s in STATE_COLOURS if s in labels] + sorted(labels - set(STATE_COLOURS))
    return {s: STATE_COLOURS.get(s) or next(extra) for s in ordered}


def render(run_dir: str | Path, out_path: str | Path, *, fps: int = 10,
           max_frames: int = 300, dpi: int = 80) -> Path:
    """Write an animation of the run in ``run_dir`` to ``out_path`` (.gif or .mp4)."""
    out_path = Path(out_path)
    if out_path.suffix not in FORMATS:
        raise ReplayError(f"--out: file must end in one of {', '.join(FORMATS)}")
    if not 1 <= fps <= 60:
        raise ReplayError("--fps: expected 1..60")
    if max_frames < 1:
        raise ReplayError("--max-frames: expected an integer >= 1")
    writer: animation.AbstractMovieWriter
    if out_path.suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise ReplayError("--out: .mp4 needs ffmpeg, which is not installed; use .gif")
        writer = animation.FFMpegWriter(fps=fps)
    else:
        writer = animation.PillowWriter(fps=fps)
    rec = load_recording(run_dir)
    if len(rec.steps) == 0:
        raise ReplayError(f"DIR: {run_dir} has an empty trajectory.csv")
    frames = np.unique(np.linspace(0, len(rec.steps) - 1, min(max_frames, len(rec.steps))).astype(int))
    states = state_timeline(rec, rec.times[frames])
    roles = [rec.roles.get(int(r), "worker") for r in rec.ids]
    is_guide = np.array([r == "guide" for r in roles])
    colours = _colour_map({s for row in states for s in row if s})

    def frame_colours(row: list[str]) -> list[str]:
        return [colours[s] if s else ROLE_COLOURS.get(role, "#1f77b4") for s, role in zip(row, roles)]

    finite = rec.xy[frames][np.isfinite(rec.xy[frames]).all(axis=-1)]
    lo, hi = finite.min(axis=0) - 1.0, finite.max(axis=0) + 1.0
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    xy0 = rec.xy[frames[0]]
    first = frame_colours(states[0])
    workers = ax.scatter(xy0[~is_guide, 0], xy0[~is_guide, 1], s=12,
                         c=[c for c, g in zip(first, is_guide) if not g])
    guides = ax.scatter(xy0[is_guide, 0], xy0[is_guide, 1], s=50, marker="^", edgecolors="k",
                        c=[c for c, g in zip(first, is_guide) if g] or None)
    title = ax.set_title("")
    handles = [Line2D([], [], ls="", marker="o", color=ROLE_COLOURS["worker"], label="worker"),
               Line2D([], [], ls="", marker="^", color="w", markeredgecolor="k", label="guide")]
    handles += [Line2D([], [], ls="", marker="s", color=c, label=s.replace("_", " "))
                for s, c in colours.items()]
    ax.legend(handles=handles, loc="upper left", fontsize=7)

    def update(k: int):
        xy = rec.xy[frames[k]]
        cols = frame_colours(states[k])
        workers.set_offsets(xy[~is_guide])
        workers.set_color([c for c, g in zip(cols, is_guide) if not g])
        if is_guide.any():
            guides.set_offsets(xy[is_guide])
            guides.set_facecolor([c for c, g in zip(cols, is_guide) if g])
        title.set_text(f"t = {rec.times[frames[k]]:.1f} s")
        return workers, guides, title

    anim = animation.FuncAnimation(fig, update, frames=len(frames), blit=False)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(out_path, writer=writer, dpi=dpi)
    plt.close(fig)
    return out_path
