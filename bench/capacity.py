"""Real-time capacity: the largest swarm of one-process-per-robot robots this machine runs on
its 10 Hz clock with fewer than a threshold of deadlines missed (``smartswarm bench
realtime-capacity``).

The workload is the ``realtime-300`` scenario's (the aggregation example, radio range 4 m,
every robot its own host process on its own 10 Hz clock), with N robots. :func:`bisect` finds
the largest N that passes between a low and a high bound, probing each N once with a whole run
of ``duration`` seconds (:func:`bench.suite.run_realtime`); it assumes that a swarm that
passes would also pass with fewer robots. Each probe's record gives the CPU per robot and per
period and the transport's share (zenoh's threads in every process, the embedded router's
included; the Python side of a put or receive counts as the host's main thread).

The figure is reported against the floor the zenoh message cost sets: ``floor_ms`` of CPU per
message end to end, ``MESSAGES_PER_ROBOT`` messages per robot per period (its tick in, its act
out), so ``cores / (floor_ms * messages * rate)`` robots at most before any robot's own work.

Units: seconds, hertz, percent of robot periods, milliseconds of CPU.
"""
from __future__ import annotations

import dataclasses
import os
import time
from typing import Callable

from runtime.platform.transport import HOST_RUNTIME, RUNTIME_ENV

RATE_HZ = 10.0  # every robot's control rate (dt = 0.1 s)
MESSAGES_PER_ROBOT = 2  # per period: the tick it receives and the act it sends
FLOOR_MS = 0.45  # ms of CPU per zenoh message end to end (tick or act), the reference floor

Probe = Callable[[int], dict]  # N -> a record with at least "missed_deadline_pct", "status"


def floor_robots(cores: int, floor_ms: float = FLOOR_MS, rate: float = RATE_HZ,
                 messages: int = MESSAGES_PER_ROBOT) -> float:
    """Robots ``cores`` can carry at ``rate`` if each costs ``messages`` x ``floor_ms`` of CPU
    per period and nothing else."""
    return cores * 1000.0 / (floor_ms * messages * rate)


def passed(rec: dict, threshold_pct: float) -> bool:
    """A probe passes when its run went to the end and missed fewer than ``threshold_pct`` %
    of its robot periods."""
    pct = rec.get("missed_deadline_pct")
    return rec.get("status") == "ok" and pct is not None and float(pct) < threshold_pct


def bisect(probe: Probe, lo: int, hi: int, threshold_pct: float, resolution: int = 1,
           log: Callable[[str], None] = lambda s: None) -> dict:
    """The largest N in ``lo..hi`` whose ``probe(N)`` passes, to within ``resolution`` robots.

    Returns ``{"capacity": N or None, "first_failing": M or None, "bound": ...,
    "trials": [(N, passed, record), ...]}``; ``bound`` is ``"below"`` (``lo`` already
    fails: capacity None), ``"above"`` (``hi`` passes: capacity ``hi``, the real one may be
    higher) or ``"within"``.
    """
    if not 1 <= lo <= hi:
        raise ValueError(f"range: {lo}..{hi}; accepted: 1 <= low <= high")
    if resolution < 1:
        raise ValueError(f"resolution: {resolution}; accepted: integers >= 1")
    trials: list[tuple[int, bool, dict]] = []

    def trial(n: int) -> bool:
        rec = probe(n)
        ok = passed(rec, threshold_pct)
        trials.append((n, ok, rec))
        log(f"N = {n}: {'pass' if ok else 'FAIL'} ({_summary(rec)})")
        return ok

    if not trial(lo):
        return {"capacity": None, "first_failing": lo, "bound": "below", "trials": trials}
    if hi == lo or trial(hi):
        return {"capacity": hi, "first_failing": None, "bound": "above", "trials": trials}
    good, bad = lo, hi
    while bad - good > resolution:
        mid = (good + bad) // 2
        log(f"capacity in {good}..{bad - 1}; trying {mid}")
        if trial(mid):
            good = mid
        else:
            bad = mid
    return {"capacity": good, "first_failing": bad, "bound": "within", "trials": trials}


def _summary(rec: dict) -> str:
    if rec.get("status") != "ok":
        return f"{rec.get('status')}: {rec.get('note')}"
    per = rec.get("cpu_ms_per_robot_period")
    share = rec.get("transport_share")
    return (f"{rec.get('missed_deadline_pct')} % missed, {rec.get('cores_busy')} cores busy"
            + (f", {per:.3f} ms CPU per robot-period" if per is not None else "")
            + (f", zenoh {100 * share:.0f} %" if share is not None else ""))


# The supervisor's main and other threads in a bench run are mostly the bench's own sampling
# (PSS and /proc CPU snapshots); its zenoh threads are the embedded router, which counts.
NOT_THE_RUN = ("supervisor_main", "supervisor_other")


def cpu_figures(rec: dict) -> dict:
    """CPU per robot per period (ms) and the transport's share of it, from a real-time
    record's breakdown (CPU ms per world period by process role and thread class), without
    the bench's own sampling (``NOT_THE_RUN``)."""
    per = {k: v for k, v in ((rec.get("breakdown") or {}).get("cpu_ms_per_step") or {}).items()
           if k not in NOT_THE_RUN}
    total = sum(per.values())
    zen = sum(v for k, v in per.items() if k.endswith("_zenoh"))
    n = max(1, int(rec.get("robots") or 1))
    return {
        "cpu_ms_per_robot_period": round(total / n, 4) if total else None,
        "host_cpu_ms_per_robot_period": round(sum(v for k, v in per.items()
                                                  if k.startswith("host_")) / n, 4) if total else None,
        "transport_share": round(zen / total, 3) if total else None,
        "zenoh_cpu_ms_per_robot_period": round(zen / n, 4) if total else None,
        "cores_busy": (rec.get("breakdown") or {}).get("cpu_cores_busy"),
    }


def realtime_probe(duration: float, log: Callable[[str], None] = lambda s: None) -> Probe:
    """``probe(N)``: the realtime-300 workload with N robot processes for ``duration`` s."""
    from bench import suite
    from bench.scenarios import SCENARIOS

    base = SCENARIOS["realtime-300"]
    periods = max(10, round(duration * RATE_HZ))

    def probe(n: int) -> dict:
        sc = dataclasses.replace(base, name=f"realtime-capacity-{n}", workers=n, guides=0,
                                 description=f"{n} robot processes at 10 Hz (aggregation)")
        load = os.getloadavg()[0]
        try:
            rec = suite.run_realtime(sc, periods, 1, log)
        except Exception as exc:  # a failed probe is a failing N, with its reason
            rec = suite.base_record(sc, periods, 0, 1)
            rec.update(status="error", note=f"{type(exc).__name__}: {exc}",
                       missed_deadline_pct=None)
        if rec.get("reason") == "interrupted":  # Ctrl-C during the run: stop the bisection
            raise KeyboardInterrupt
        rec.update(cpu_figures(rec))
        rec["load_average_before"] = round(load, 2)
        return rec

    return probe


def capacity_record(result: dict, *, lo: int, hi: int, duration: float, threshold_pct: float,
                    resolution: int, floor_ms: float, cores: int, started: float) -> dict:
    """The JSON record of one bisection."""
    best = next((rec for n, ok, rec in result["trials"] if ok and n == result["capacity"]), None)
    floor_n = floor_robots(cores, floor_ms)
    cap = result["capacity"]
    keep = ("robots", "status", "note", "missed_deadline_pct", "deadline_misses", "robot_periods",
            "world_late_periods", "ready_seconds", "pss_mb_per_robot", "cpu_ms_per_robot_period",
            "host_cpu_ms_per_robot_period", "zenoh_cpu_ms_per_robot_period", "transport_share", "cores_busy",
            "load_average_before", "breakdown")
    return {
        "scenario": "realtime-capacity", "workload": "realtime-300 (aggregation, radio 4 m), N robot processes",
        "rate_hz": RATE_HZ, "duration_seconds": duration, "threshold_pct": threshold_pct,
        "range": [lo, hi], "resolution": resolution,
        "capacity": cap, "first_failing": result["first_failing"], "bound": result["bound"],
        "floor_ms_per_message": floor_ms, "messages_per_robot_period": MESSAGES_PER_ROBOT,
        "floor_robots": round(floor_n, 1),
        "ratio_to_floor": round(cap / floor_n, 3) if cap else None,
        "cpu_ms_per_robot_period": best.get("cpu_ms_per_robot_period") if best else None,
        "transport_share": best.get("transport_share") if best else None,
        "zenoh_cpu_ms_per_robot_period": best.get("zenoh_cpu_ms_per_robot_period") if best else None,
        "trials": [{k: rec.get(k) for k in keep} | {"passed": ok} for _, ok, rec in result["trials"]],
        "cores": cores, "bench_seconds": round(time.perf_counter() - started, 1),
        "load_average_end": [round(x, 2) for x in os.getloadavg()],
        "zenoh_runtime_hosts": os.environ.get(RUNTIME_ENV, HOST_RUNTIME),
    }


def summary_lines(rec: dict) -> list[str]:
    """The printed summary of a capacity record."""
    cap, bound = rec["capacity"], rec["bound"]
    if cap is None:
        head = (f"capacity: below {rec['range'][0]} robots (N = {rec['range'][0]} already missed "
                f">= {rec['threshold_pct']:g} % of its deadlines)")
    elif bound == "above":
        head = f"capacity: at least {cap} robots (the top of the range passed; raise --range)"
    else:
        head = f"capacity: {cap} robots (N = {rec['first_failing']} failed)"
    lines = [head]
    if rec.get("cpu_ms_per_robot_period") is not None:
        lines.append(f"  at N = {cap}: {rec['cpu_ms_per_robot_period']:.3f} ms CPU per robot per "
                     f"period (all processes), zenoh threads {100 * rec['transport_share']:.0f} % "
                     "of it")
    if rec.get("zenoh_cpu_ms_per_robot_period") is not None:
        lines.append(f"  zenoh threads per robot per period: {rec['zenoh_cpu_ms_per_robot_period']:.3f} ms "
                     f"= {rec['zenoh_cpu_ms_per_robot_period'] / rec['messages_per_robot_period']:.3f} ms "
                     "per message (the Python side of put/receive counts as main threads)")
    lines.append(f"  floor: {rec['floor_ms_per_message']:g} ms CPU per message x "
                 f"{rec['messages_per_robot_period']} messages per robot per period at "
                 f"{rec['rate_hz']:g} Hz on {rec['cores']} cores = {rec['floor_robots']:.0f} robots"
                 + (f"; measured / floor = {rec['ratio_to_floor']:.2f}" if rec["ratio_to_floor"] else ""))
    lines.append(f"  {len(rec['trials'])} probes in {rec['bench_seconds']:.0f} s; load average at "
                 f"the end {', '.join(str(x) for x in rec['load_average_end'])}")
    return lines
