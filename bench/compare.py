"""Two files of bench records side by side (``smartswarm bench --compare OLD.json NEW.json``).

A figure is compared only with the same scenario's figure measured on the same machine with
the same versions (:data:`world.environment.BENCH_KEYS`: the versions, the CPU model, its SIMD
level, the cores, the memory); records that differ there are listed with what differs
instead of a ratio. Records written before the environment carried the cores fall back to the
record's own ``cores`` field.
"""
from __future__ import annotations

import json

from world.environment import differences

# (record field, label) compared per scenario, the first one present in both records
FIGURES = (("steps_per_second", "steps/s"), ("capacity", "robots at 10 Hz"),
           ("cpu_us_per_message", "us CPU/message"))


class CompareError(ValueError):
    """A file that is not a list of bench records (one-line message)."""


def load(path: str) -> list[dict]:
    """The records of a ``--json`` file."""
    try:
        with open(path) as f:
            recs = json.load(f)
    except OSError as exc:
        raise CompareError(f"{path!r}: {exc.strerror}") from None
    except ValueError as exc:
        raise CompareError(f"{path!r}: not JSON ({exc})") from None
    if isinstance(recs, dict):
        recs = [recs]
    if not isinstance(recs, list) or not all(isinstance(r, dict) and ("scenario" in r or "variant" in r)
                                             for r in recs):
        raise CompareError(f"{path!r}: expected a list of bench records (smartswarm bench --json)")
    return recs


def _env(rec: dict) -> dict:
    env = dict(rec.get("environment") or {})
    env.setdefault("cores", rec.get("cores"))
    return env


def _name(rec: dict) -> str:
    return str(rec.get("scenario") or rec.get("variant"))


def lines(old: list[dict], new: list[dict]) -> list[str]:
    """One line per scenario in both files: the figure old -> new and the ratio, or why the
    two cannot be compared."""
    before = {_name(r): r for r in old}
    out = []
    for rec in new:
        name = _name(rec)
        prev = before.get(name)
        if prev is None:
            continue
        bare = [w for w, r in (("OLD", prev), ("NEW", rec)) if not r.get("environment")]
        diff = differences(_env(prev), _env(rec))
        if bare:
            out.append(f"{name}: not comparable (no environment recorded in {' and '.join(bare)})")
            continue
        if diff:
            out.append(f"{name}: not comparable ({'; '.join(diff)})")
            continue
        for key, label in FIGURES:
            a, b = prev.get(key), rec.get(key)
            if isinstance(a, (int, float)) and isinstance(b, (int, float)):
                ratio = f"x {b / a:.2f}" if a else "-"
                out.append(f"{name}: {label} {a:g} -> {b:g} ({ratio}; commits "
                           f"{prev.get('commit')} -> {rec.get('commit')})")
                break
        else:
            out.append(f"{name}: no figure in both records")
    if not out:
        out.append("no scenario in both files")
    return out
