"""The run config (CONTRACTS.md section 5): defaults, host assignment and validation.

``resolve(partial, pack=1, run=None)`` takes the parts a mission or a launcher gives
("robots", "world", "max_time", "seed", "finish_roles", ...) and returns the full config with
every default filled in and every field checked. Errors are :class:`ConfigError` with a
one-line message naming the field and the accepted values.
"""
from __future__ import annotations

import copy
import math
import secrets
from typing import Any

from world.physics import MODELS

VERSION = 1
DT = 0.1  # s, one control step
WORLD_DEFAULTS: dict[str, Any] = {
    "model": "khepera", "radius": 0.0704, "vmax": 0.10, "range": 4.0, "loss": 0.0,
    "range_noise": 0.0, "record_every": 10, "deadline": 2.5, "misses_lost": 5, "lease": 10.0,
    "checkpoint_every": 0.0,
}
# world.deadline (s): how long the world waits for a host's act each step; a host late is
# reported (deadline_missed) and, after world.misses_lost misses in a row, declared lost.
# world.checkpoint_every (s, simulated): world.checkpoint; 0 = none.
# world.lease (s): zenoh's liveliness lease: a process silent that long (paused, hung, cut
# off) loses its tokens and is lost. deadline < lease, so a stall is first reported late; with
# misses_lost * deadline >= lease a pause shorter than the lease is late, not lost.
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
# docs/architecture.md, "Real-time clock"; lockstep is the default
CLOCKS = ("lockstep", "realtime")


class ConfigError(ValueError):
    """An invalid run config field (one-line message)."""


def _num(where: str, v: Any, lo: float | None = None, hi: float | None = None,
         lo_open: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"{where}: expected a finite number, got {v!r}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ConfigError(f"{where}: {v!r} out of range; accepted: {'>' if lo_open else '>='} {lo}"
                          + (f" and <= {hi}" if hi is not None else ""))
    if hi is not None and v > hi:
        raise ConfigError(f"{where}: {v!r} out of range; accepted: <= {hi}")
    return float(v)


def _int(where: str, v: Any, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise ConfigError(f"{where}: expected an integer >= {lo}, got {v!r}")
    return int(v)


def assign_hosts(robots: list[dict], pack: int) -> list[dict]:
    """Place robots on hosts h0, h1, ... of at most ``pack`` VMs each, every role spread evenly.

    Robots are dealt round-robin, role by role (roles in order of their first id), so each host
    gets its share of every role: a guide costs a host about ten workers, and the lockstep
    waits for the slowest host. With ``pack = 1`` host k holds the k-th robot of that order.
    """
    ordered = sorted(robots, key=lambda r: r["id"])
    first_id: dict[str, int] = {}
    for r in ordered:
        first_id.setdefault(r["role"], r["id"])
    ordered.sort(key=lambda r: (first_id[r["role"]], r["id"]))
    n_hosts = -(-len(ordered) // pack)
    hosts: list[list[int]] = [[] for _ in range(n_hosts)]
    for i, r in enumerate(ordered):
        hosts[i % n_hosts].append(int(r["id"]))
    return [{"name": f"h{k}", "robots": sorted(ids)} for k, ids in enumerate(hosts)]


def check_connect(where: str, v: Any) -> str:
    """``v`` if it looks like a zenoh endpoint (``<protocol>/<address>``), else ConfigError.

    zenoh parses the endpoint itself when the process connects; this catches a wrong type or
    a missing protocol in the config before any process starts.
    """
    if not isinstance(v, str) or "/" not in v.strip("/") or " " in v:
        raise ConfigError(f"{where}: {v!r}; accepted: a zenoh endpoint <protocol>/<address>, "
                          "e.g. tcp/127.0.0.1:7448")
    return v


def split_hosts(hosts: list[dict], routers: list[str]) -> list[dict]:
    """``hosts`` dealt to ``routers`` in contiguous groups of (nearly) equal size: host entries
    with ``connect`` set to their group's router endpoint (group 0 on ``routers[0]``)."""
    if not routers:
        raise ConfigError("routers: expected at least one endpoint")
    for i, r in enumerate(routers):
        check_connect(f"routers[{i}]", r)
    n, k = len(hosts), len(routers)
    return [{**h, "connect": routers[min(k - 1, i * k // max(n, 1))]} for i, h in enumerate(hosts)]


def resolve(partial: dict, *, pack: int | None = None, run: str | None = None) -> dict:
    """The full, validated run config built from ``partial``."""
    cfg = copy.deepcopy(partial)
    cfg["version"] = VERSION
    cfg["run"] = run or cfg.get("run") or "r" + secrets.token_hex(3)
    if not isinstance(cfg["run"], str) or not cfg["run"].isalnum():
        raise ConfigError(f"run: {cfg['run']!r}; accepted: letters and digits only (a key chunk)")
    cfg["seed"] = _int("seed", cfg.get("seed", 1), 0)
    cfg["dt"] = _num("dt", cfg.get("dt", DT), 0.0, lo_open=True)
    cfg["max_time"] = _num("max_time", cfg.get("max_time", 60.0), 0.0, lo_open=True)
    cfg["clock"] = cfg.get("clock", CLOCKS[0])
    if cfg["clock"] not in CLOCKS:
        raise ConfigError(f"clock: {cfg['clock']!r}; accepted: {', '.join(CLOCKS)}")
    world = {**WORLD_DEFAULTS, **(cfg.get("world") or {})}
    unknown = sorted(set(world) - set(WORLD_DEFAULTS))
    if unknown:
        raise ConfigError(f"world.{unknown[0]}: unknown field; accepted: {', '.join(WORLD_DEFAULTS)}")
    if world["model"] not in MODELS:
        raise ConfigError(f"world.model: {world['model']!r}; accepted: {', '.join(MODELS)}")
    for key in ("radius", "vmax", "range", "deadline", "lease"):
        world[key] = _num(f"world.{key}", world[key], 0.0, lo_open=True)
    world["misses_lost"] = _int("world.misses_lost", world["misses_lost"], 1)
    if world["deadline"] >= world["lease"]:
        raise ConfigError(f"world.deadline: {world['deadline']} s; accepted: less than "
                          f"world.lease ({world['lease']} s), so a stall is reported late first")
    world["loss"] = _num("world.loss", world["loss"], 0.0, 1.0)
    world["range_noise"] = _num("world.range_noise", world["range_noise"], 0.0)
    world["record_every"] = _int("world.record_every", world["record_every"], 1)
    world["checkpoint_every"] = _num("world.checkpoint_every", world["checkpoint_every"], 0.0)
    if 0 < world["checkpoint_every"] < cfg["dt"]:
        raise ConfigError(f"world.checkpoint_every: {world['checkpoint_every']} s; accepted: 0 "
                          f"(no checkpoints) or at least one step (dt = {cfg['dt']} s)")
    if world["checkpoint_every"] > 0 and cfg["clock"] != "lockstep":
        raise ConfigError(f"world.checkpoint_every: {world['checkpoint_every']} s; accepted: 0 "
                          f"with clock {cfg['clock']!r} (only a lockstep run is checkpointed)")
    cfg["world"] = world
    robots = cfg.get("robots")
    if not isinstance(robots, list) or not robots:
        raise ConfigError("robots: expected a non-empty list of robot entries")
    seen = set()
    for i, r in enumerate(robots):
        where = f"robots[{i}]"
        if not isinstance(r, dict):
            raise ConfigError(f"{where}: expected a table")
        rid = _int(f"{where}.id", r.get("id"), 0)
        if rid in seen:
            raise ConfigError(f"{where}.id: duplicate id {rid}")
        seen.add(rid)
        r.setdefault("role", "worker")
        r.setdefault("localization", False)
        r.setdefault("params", {})
        r.setdefault("theta", 0.0)
        if not isinstance(r.get("script"), str) or not r["script"]:
            raise ConfigError(f"{where}.script: expected 'module:Class' or a .py path")
        for key in ("x", "y", "theta"):
            r[key] = _num(f"{where}.{key}", r.get(key), None)
        if not isinstance(r["params"], dict):
            raise ConfigError(f"{where}.params: expected a table")
    cfg["robots"] = sorted(robots, key=lambda r: r["id"])
    fr = cfg.get("finish_roles", [])
    if not isinstance(fr, list) or not all(isinstance(x, str) for x in fr):
        raise ConfigError("finish_roles: expected a list of role names")
    cfg["finish_roles"] = fr
    if pack is not None or "hosts" not in cfg:
        cfg["hosts"] = assign_hosts(cfg["robots"], _int("pack", pack or 1, 1))
    else:
        placed = [int(x) for h in cfg["hosts"] for x in h.get("robots", [])]
        if sorted(placed) != sorted(seen):
            raise ConfigError("hosts: every robot must be on exactly one host")
        for i, h in enumerate(cfg["hosts"]):
            if "connect" in h:
                check_connect(f"hosts[{i}].connect", h["connect"])
    zen = cfg.get("zenoh") or {}
    cfg["zenoh"] = {"connect": str(zen.get("connect", DEFAULT_CONNECT))}
    cfg.setdefault("mission", {})
    return cfg
