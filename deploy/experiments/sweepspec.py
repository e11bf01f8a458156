"""Sweep files: which runs a sweep is made of.

A sweep file is TOML::

    name = "small"
    seeds = [1, 2, 3]            # or {first = 1, count = 30}
    runner = "deploy.experiments.runner:run_mission"   # optional, this is the default
    [fixed]                      # mission fields set for every run
    max_time = 600.0
    [[grid]]                     # one cross product; several [[grid]] blocks are unioned
    seeds = {first = 1, count = 5}   # optional: this block's own seeds
    mission = ["paper"]          # an axis: a list of values for one field
    shape = ["clover", "dumbbell"]
    size = [{workers = 50, guides = 4}, {workers = 100, guides = 8}]   # linked fields

Every key of a ``[[grid]]`` block is an axis; a list of scalars sets the field named by the
key, a list of tables sets all the table's fields together (so guide counts can follow worker
counts, as in the paper's grid). The runs are the union over blocks of the cross product of
the block's axes and the seeds (the block's own ``seeds`` if it has them, else the top-level
ones). ``mission`` names a mission (or a mission file); every other
field is passed to the mission as an override. A *configuration* is a run's fields without
its seed: the results table has one row per configuration.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

DEFAULT_RUNNER = "deploy.experiments.runner:run_mission"
TOP_KEYS = ("name", "description", "seeds", "runner", "fixed", "grid")
SCALARS = (str, int, float, bool)


class SweepError(ValueError):
    """A sweep file is malformed; the message names the field and what it accepts."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its fields (mission fields and ``seed``) and its directory name."""

    params: dict[str, Any]
    name: str

    @property
    def config_key(self) -> str:
        """Identity of the configuration (all fields but the seed), as canonical JSON."""
        return json.dumps({k: v for k, v in self.params.items() if k != "seed"}, sort_keys=True)


@dataclass(frozen=True)
class Sweep:
    name: str
    runner: str
    runs: list[RunSpec]


def load_sweep(path: str | Path, overrides: dict[str, Any] | None = None) -> Sweep:
    """Parse and validate a sweep file; raise :class:`SweepError` on bad input.

    ``overrides`` are added to the file's ``[fixed]`` fields (and win over them).
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SweepError(f"sweep file {path}: not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"sweep file {path.name}: not valid TOML ({exc})") from None
    if overrides:
        fixed = data.get("fixed", {})
        data["fixed"] = {**fixed, **overrides} if isinstance(fixed, dict) else fixed
    return parse_sweep(data, default_name=path.stem)


def parse_sweep(data: dict[str, Any], default_name: str = "sweep") -> Sweep:
    unknown = sorted(set(data) - set(TOP_KEYS))
    if unknown:
        raise SweepError(f"sweep: unknown field {unknown[0]!r}; accepted: {', '.join(TOP_KEYS)}")
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise SweepError("sweep field 'name': expected a non-empty string")
    runner = data.get("runner", DEFAULT_RUNNER)
    if not isinstance(runner, str) or not re.fullmatch(r"[\w.]+:\w+", runner):
        raise SweepError("sweep field 'runner': expected 'package.module:function'")
    seeds = _seeds(data.get("seeds", [1]))
    fixed = data.get("fixed", {})
    if not isinstance(fixed, dict):
        raise SweepError("sweep field 'fixed': expected a table of mission fields")
    for key, value in fixed.items():
        _check_value(f"fixed.{key}", value)
    blocks = data.get("grid", [{}])
    if isinstance(blocks, dict):
        blocks = [blocks]
    if not isinstance(blocks, list) or not all(isinstance(b, dict) for b in blocks):
        raise SweepError("sweep field 'grid': expected [[grid]] tables of axes")
    runs: list[RunSpec] = []
    seen: set[str] = set()
    block_seeds = [_seeds(b["seeds"], f"grid[{bi}].seeds") if "seeds" in b else seeds
                   for bi, b in enumerate(blocks)]
    combos = [(bi, dict(c)) for bi, block in enumerate(blocks)
              for c in _cross({k: v for k, v in block.items() if k != "seeds"}, f"grid[{bi}]")]
    # Seeds outermost: a sweep stopped half-way has every configuration at the first seeds.
    for seed in sorted({s for bs in block_seeds for s in bs}):
        for bi, varying in combos:
            if seed not in block_seeds[bi]:
                continue
            params = {**fixed, **varying, "seed": seed}
            if "mission" not in params:
                raise SweepError(f"sweep grid[{bi}]: no 'mission' field (in [fixed] or an axis)")
            spec = RunSpec(params=params, name=run_name({**varying, "seed": seed}, params))
            if spec.name not in seen:  # identical runs from overlapping blocks run once
                seen.add(spec.name)
                runs.append(spec)
    if not runs:
        raise SweepError("sweep: no runs (every axis needs at least one value)")
    return Sweep(name=name, runner=runner, runs=runs)


def _seeds(value: Any, where: str = "seeds") -> list[int]:
    bad = f"sweep field {where!r}: expected a list of ints or {{first = int, count = int >= 1}}"
    if isinstance(value, dict):
        first, count = value.get("first", 1), value.get("count")
        if set(value) - {"first", "count"} or not isinstance(first, int) or not isinstance(count, int) \
                or count < 1:
            raise SweepError(bad)
        return list(range(first, first + count))
    if isinstance(value, int) and not isinstance(value, bool):
        return [value]
    if isinstance(value, list) and value and all(isinstance(s, int) and not isinstance(s, bool)
                                                 for s in value):
        return list(dict.fromkeys(value))
    raise SweepError(bad)


def _check_value(field: str, value: Any) -> None:
    ok = isinstance(value, SCALARS) or (
        isinstance(value, list) and all(isinstance(v, SCALARS) or isinstance(v, list) for v in value))
    if not ok:
        raise SweepError(f"sweep field {field!r}: expected a string, number, bool or list of them")


def _cross(block: dict[str, Any], where: str):
    """Yield, for one [[grid]] block, every combination as a list of (field, value) pairs."""
    axes = []
    for key, values in block.items():
        if key == "seed":
            raise SweepError(f"sweep {where}.seed: give seeds with the top-level 'seeds' field")
        if not isinstance(values, list) or not values:
            raise SweepError(f"sweep {where}.{key}: expected a non-empty list of values")
        options = []
        for v in values:
            if isinstance(v, dict):  # linked fields set together
                for k, x in v.items():
                    _check_value(f"{where}.{key}.{k}", x)
                options.append(list(v.items()))
            else:
                _check_value(f"{where}.{key}", v)
                options.append([(key, v)])
        axes.append(options)
    for combo in itertools.product(*axes):
        yield [pair for option in combo for pair in option]


def run_name(varying: dict[str, Any], params: dict[str, Any]) -> str:
    """A readable, filesystem-safe directory name for a run, unique for its full params."""
    parts = [f"{k}-{_slug(v)}" for k, v in varying.items() if k != "seed"]
    digest = hashlib.sha1(json.dumps(params, sort_keys=True).encode()).hexdigest()[:6]
    label = "_".join(parts)[:100] or "run"
    return f"{label}_seed-{varying['seed']}_{digest}"


def _slug(v: Any) -> str:
    text = json.dumps(v) if isinstance(v, list) else str(v)
    return re.sub(r"[^A-Za-z0-9.]+", "", Path(text).stem if "/" in text else text) or "x"
