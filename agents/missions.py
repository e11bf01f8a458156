"""Missions: TOML files describing one run of the paper's controller, and their run configs.

A mission gives the swarm (worker and guide counts, robot model, radio), the placement
(docs/algorithm.md), the workers' control parameters and gains, the guides' parameters, the
centroid knowledge ("given": the initial worker centroid is mission knowledge; "estimated":
guides share what they observe), timeouts, and one or more ``[[stage]]`` tables: a shape and the
sequence of goals (m, world frame) the worker centroid is moved to. After a stage's last goal,
the next stage's shape is formed (the paper's multi-shape transitions).

``load_mission(path_or_name, **overrides)`` reads and validates a file or a shipped mission;
``Mission.run_config(seed)`` builds the "robots" / "world" / ... part of the run config
(docs/CONTRACTS.md section 5). Every field is checked; unknown fields are rejected with a
one-line :class:`MissionError` naming the field and what is accepted.
"""
from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.allocation import ALLOCATIONS
from agents.placement import place
from agents.potential import LAWS
from agents.shapes import SHAPES, shape_targets

MISSION_DIR = Path(__file__).with_name("missions")
DEFAULT_MISSION = "demo"
WORKER_SCRIPT = "agents.worker:Worker"
GUIDE_SCRIPT = "agents.guide:Guide"


class MissionError(ValueError):
    """A mission file or override is invalid; the message names the field."""


# Field specs: name -> (kind, default, check). Kinds: "num", "int", "str", "bool".
# A check is a (description, predicate) pair or a tuple of accepted strings.
_POS = ("a number > 0", lambda v: v > 0)
_NONNEG = ("a number >= 0", lambda v: v >= 0)
_PROB = ("a number in [0, 1)", lambda v: 0 <= v < 1)
_ANGLE = ("an angle in (0, pi] rad", lambda v: 0 < v <= math.pi)
_COUNT = ("an integer >= 1", lambda v: v >= 1)

TOP = {
    "name": ("str", "", None), "description": ("str", "", None),
    "workers": ("int", 50, _COUNT), "guides": ("int", 4, _COUNT),
    "robot": ("str", "khepera", ("khepera", "holonomic")),
    "seed": ("int", 1, _NONNEG), "max_time": ("num", 3000.0, _POS),
    "loss": ("num", 0.0, _PROB), "range": ("num", 4.0, _POS), "range_noise": ("num", 0.0, _NONNEG),
    "vmax": ("num", 0.10, _POS), "radius": ("num", 0.0704, _POS),
    "centroid": ("str", "given", ("given", "estimated")),
    # how far (m) the workers' centroid may be from a goal when the guides reach it for the
    # mission to count as completed
    "arrival_tolerance": ("num", 0.5, _POS),
    # simulated seconds between checkpoints (world.checkpoint: a long in-process run resumes
    # after an interruption); 0 = none
    "checkpoint_every": ("num", 0.0, _NONNEG),
}
SECTIONS: dict[str, dict[str, tuple]] = {
    "placement": {
        "area_fraction": ("num", 0.1, ("a number in (0, 0.9]", lambda v: 0 < v <= 0.9)),
        "guide_offset": ("num", 4.0, _NONNEG), "min_gap": ("num", 0.15, _NONNEG),
    },
    # Control parameters the guides write into the stigmergy (m).
    "cp": {
        "density": ("num", 0.70, _POS), "fov": ("num", 0.70, _POS),
        "rfov": ("num", 0.80, _POS), "rfov_approach": ("num", 0.70, _POS),
        "pulse_density": ("num", 0.60, _POS), "pulse_fov": ("num", 1.10, _POS),
        "pulse_seconds": ("num", 25.0, _NONNEG), "settle_seconds": ("num", 45.0, _NONNEG),
    },
    # Worker law (docs/algorithm.md): k in (m/s)/m², speeds in m/s, distances in m.
    "worker": {
        "law": ("str", "reference", LAWS),
        "k": ("num", 2.0, _POS), "alpha": ("num", 0.1, _NONNEG), "beta": ("num", 0.9, _NONNEG),
        "guide_speed": ("num", 0.01, _POS),
        "safety": ("num", 0.30, _NONNEG), "rigid_gain": ("num", 5.0, _POS),
        "fov_margin": ("num", 0.20, _NONNEG), "shape_table": ("str", "grow", ("grow", "fixed")),
    },
    # Guide behaviour (docs/algorithm.md): distances m, speeds m/s, angles rad, times s.
    "guide": {
        "edge_distance": ("num", 0.80, _POS), "angle_tolerance": ("num", 0.01, _ANGLE),
        "edge_speed": ("num", 0.10, _POS), "approach_speed": ("num", 0.10, _POS),
        "touch_distance": ("num", 0.70, _POS), "shaping_speed": ("num", 0.02, _POS),
        "block_angle": ("num", math.pi / 8, _ANGLE), "block_distance": ("num", 0.80, _POS),
        "move_speed": ("num", 0.01, _POS), "alpha_g": ("num", 1.0, _NONNEG),
        "beta_g": ("num", 0.1, _NONNEG), "gamma_g": ("num", 0.1, _NONNEG),
        "target_tolerance": ("num", 0.1, _POS), "loose_seconds": ("num", 5.0, _NONNEG),
        "recent_size": ("int", 10, _COUNT), "recent_forget": ("num", 60.0, _POS),
        "yield_distance": ("num", 0.70, _POS), "yield_angle": ("num", math.pi / 4, _ANGLE),
        "yield_timeout": ("num", 20.0, _POS),
        "allocation": ("str", "consensus", ALLOCATIONS), "auction_eps": ("num", 0.2, _POS),
        "formation_margin": ("num", 0.05, _NONNEG), "crossing_window": ("num", 0.2, _ANGLE),
        "touch_count": ("int", 2, _COUNT),
        # the centroid a guide keeps its distance and angle to in movement: "heard" (the
        # workers it hears, SPEC section 4) or "shared" (the guides' pooled estimate)
        "movement_centroid": ("str", "heard", ("heard", "shared")),
    },
    "timeouts": {
        "barrier": ("num", 900.0, _POS), "allocation_quiet": ("num", 3.0, _POS),
        "allocation": ("num", 120.0, _POS), "waypoint_stall": ("num", 300.0, _POS),
    },
}
STAGE = {"shape": ("str", "clover", SHAPES), "distance": ("num", None, _POS)}
STAGE_LISTS = ("targets", "points")
OVERRIDES = ("shape", "workers", "guides", "seed", "robot", "loss", "max_time", "checkpoint_every")


def section_defaults(section: str) -> dict[str, Any]:
    """The default values of one mission section (``"worker"``, ``"guide"``, ``"cp"``, ...):
    the one place the controller's defaults live; scripts fill what their params lack from it."""
    return {k: spec[1] for k, spec in SECTIONS[section].items()}


def _check(where: str, spec: tuple, value: Any) -> Any:
    kind, _, check = spec
    if kind == "str":
        if not isinstance(value, str):
            raise MissionError(f"{where}: expected a string, got {value!r}")
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise MissionError(f"{where}: expected an integer, got {value!r}")
    elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MissionError(f"{where}: expected a number, got {value!r}")
    else:
        value = float(value)
    if isinstance(check, tuple) and check and isinstance(check[0], str) and callable(check[-1]):
        if not check[1](value):
            raise MissionError(f"{where}: expected {check[0]}, got {value!r}")
    elif isinstance(check, tuple) and value not in check:
        raise MissionError(f"{where}: unknown {value!r}; accepted: {', '.join(check)}")
    return value


def _table(where: str, raw: Any, specs: dict[str, tuple], extra: tuple = ()) -> dict:
    if not isinstance(raw, dict):
        raise MissionError(f"{where}: expected a table, got {raw!r}")
    unknown = sorted(set(raw) - set(specs) - set(extra))
    if unknown:
        accepted = ", ".join(list(specs) + list(extra))
        raise MissionError(f"{where}.{unknown[0]}: unknown field; accepted: {accepted}")
    out = {k: (_check(f"{where}.{k}", s, raw[k]) if k in raw else s[1]) for k, s in specs.items()}
    return out


def _points(where: str, raw: Any, allow_empty: bool = False) -> list[list[float]]:
    if not isinstance(raw, list) or (not raw and not allow_empty):
        raise MissionError(f"{where}: expected a non-empty list of [a, b] number pairs")
    out = []
    for p in raw:
        if (not isinstance(p, list) or len(p) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in p)):
            raise MissionError(f"{where}: each entry must be a pair of numbers, got {p!r}")
        out.append([float(p[0]), float(p[1])])
    return out


def _stage(where: str, raw: Any) -> dict:
    st = _table(where, raw, STAGE, STAGE_LISTS)
    if "targets" not in raw:
        raise MissionError(f"{where}.targets: required, a list of [x, y] goals in m")
    st["targets"] = _points(f"{where}.targets", raw["targets"])
    st["points"] = _points(f"{where}.points", raw["points"]) if "points" in raw else None
    if st["shape"] == "custom" and not st["points"]:
        raise MissionError(f"{where}.points: required for shape 'custom', a list of [angle, distance]")
    if st["shape"] != "custom" and st["points"]:
        raise MissionError(f"{where}.points: only for shape 'custom', got shape {st['shape']!r}")
    return st


def validate(raw: dict) -> dict:
    """Return the resolved mission dict (defaults filled in) or raise MissionError."""
    if not isinstance(raw, dict):
        raise MissionError("mission: expected a TOML table")
    m = _table("mission", {k: v for k, v in raw.items() if k in TOP}, TOP)
    unknown = sorted(set(raw) - set(TOP) - set(SECTIONS) - {"stage"})
    if unknown:
        accepted = ", ".join(list(TOP) + list(SECTIONS) + ["stage"])
        raise MissionError(f"mission.{unknown[0]}: unknown field; accepted: {accepted}")
    for sec, specs in SECTIONS.items():
        m[sec] = _table(f"mission.{sec}", raw.get(sec, {}), specs)
    stages = raw.get("stage")
    if not isinstance(stages, list) or not stages:
        raise MissionError("mission.stage: required, one or more [[stage]] tables")
    m["stage"] = [_stage(f"mission.stage[{i}]", s) for i, s in enumerate(stages)]
    for i, st in enumerate(m["stage"]):
        try:
            st["shape_targets"] = [list(t) for t in shape_targets(
                st["shape"], m["guides"], m["workers"], st["distance"], st["points"])]
        except ValueError as e:
            raise MissionError(f"mission.stage[{i}].{e}") from None
    return m


@dataclass
class Mission:
    """A validated mission; ``data`` is the resolved dict (what run configs record)."""

    data: dict

    @property
    def name(self) -> str:
        return self.data["name"]

    def run_config(self, seed: int | None = None) -> dict:
        """The mission's part of the run config (CONTRACTS.md section 5) for a run seed
        (None: the mission's own ``seed``)."""
        m = self.data
        seed = m["seed"] if seed is None else seed
        n, g = m["workers"], m["guides"]
        wpose, gpose = place(n, g, seed, **m["placement"])
        centroid = [float(wpose[:, 0].mean()), float(wpose[:, 1].mean())]
        guide_ids = list(range(n, n + g))
        worker_params = {"worker": dict(m["worker"]), "drive": m["robot"]}
        guide_params = {
            "guide_ids": guide_ids, "workers": n, "centroid_mode": m["centroid"],
            "drive": m["robot"],
            "centroid": centroid, "cp": dict(m["cp"]), "guide": dict(m["guide"]),
            "timeouts": dict(m["timeouts"]), "vmax": m["vmax"], "k": m["worker"]["k"],
            "stages": [{"shape": s["shape"], "targets": s["shape_targets"], "goals": s["targets"]}
                       for s in m["stage"]],
        }
        robots = []
        for i, (x, y, th) in enumerate(wpose):
            robots.append(_robot(i, "worker", WORKER_SCRIPT, False, x, y, th, worker_params))
        for j, (x, y, th) in enumerate(gpose):
            robots.append(_robot(n + j, "guide", GUIDE_SCRIPT, True, x, y, th, guide_params))
        world = {"model": m["robot"], "radius": m["radius"], "vmax": m["vmax"],
                 "range": m["range"], "loss": m["loss"], "range_noise": m["range_noise"],
                 "checkpoint_every": m["checkpoint_every"]}
        return {"seed": int(seed), "max_time": m["max_time"], "world": world, "robots": robots,
                "finish_roles": ["guide"], "mission": copy.deepcopy(m)}


def _robot(rid: int, role: str, script: str, loc: bool, x: float, y: float, th: float,
           params: dict) -> dict:
    return {"id": rid, "role": role, "script": script, "localization": loc,
            "x": float(x), "y": float(y), "theta": float(th), "params": copy.deepcopy(params)}


def mission_names() -> list[str]:
    """Names of the shipped missions (files in agents/missions/)."""
    return sorted(p.stem for p in MISSION_DIR.glob("*.toml"))


def _resolve(path_or_name: str | None) -> Path:
    if path_or_name is None:
        return MISSION_DIR / f"{DEFAULT_MISSION}.toml"
    p = Path(path_or_name)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise MissionError(f"mission: no such file {path_or_name!r}")
        return p
    shipped = MISSION_DIR / f"{path_or_name}.toml"
    if not shipped.is_file():
        raise MissionError(f"mission: unknown {path_or_name!r}; accepted: a .toml path or one of "
                           + ", ".join(mission_names()))
    return shipped


def load_mission(path_or_name: str | None = None, **overrides: Any) -> Mission:
    """Read, override and validate a mission (file path, shipped name, or None = the demo).

    Overrides (None values are ignored): shape (applies to every stage), workers, guides,
    seed, robot ("khepera" | "holonomic"), loss, max_time, checkpoint_every.
    """
    bad = sorted(set(overrides) - set(OVERRIDES))
    if bad:
        raise MissionError(f"override {bad[0]!r}: unknown; accepted: {', '.join(OVERRIDES)}")
    path = _resolve(path_or_name)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise MissionError(f"mission: {path.name} is not valid TOML: {e}") from None
    raw.setdefault("name", path.stem)
    for key, value in overrides.items():
        if value is None:
            continue
        if key == "shape":
            for st in raw.get("stage", []) if isinstance(raw.get("stage"), list) else []:
                if isinstance(st, dict):
                    st["shape"] = value
                    st.pop("points", None) if value != "custom" else None
        else:
            raw[key] = value
    return Mission(validate(raw))
