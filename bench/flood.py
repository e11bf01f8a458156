"""What a large swarm's stigmergy traffic is made of, per step, and what queued it.

``python -m bench.flood WORKERS GUIDES [--warmup W] [--steps N]`` runs the bench's clover
(``bench.suite.mission_config``, seed 1) in-process, the whole swarm in one process,
``--warmup`` steps unmeasured, then ``--steps`` steps measured: the CPU per
step and per robot-step (``time.process_time``), the packets sent and received, the
duplicate items received (versions a robot already held), the hub's digest and summary
mismatches (each queues a repair), the items sent per stigmergy, and the versions offered
to the merge per stigmergy and key prefix (new ones and ones older than the version held:
which versions are still spreading, and how often they are heard again). A phase where robots keep
hearing versions they hold, or re-send them on mismatches, is where a swarm's cost per
robot-step grows with its size (bench/README.md, "Task allocation by consensus").
The items sent are also split by the cause that queued them: a robot's own put, the relay
of a version just merged, the answer to an older one, the echo check's resend, a digest
repair sending the versions a digest's filter says its sender lacks, or (a digest without
a filter) the versions newer than the neighbour's clock or, when none is, the whole
replica, and the answer to a query. Packets dropped as malformed are counted (there should
be none).

``python -m bench.flood --from DIR [--warmup W] [--steps N]`` measures the same from the
checkpoint in DIR (``world.checkpoint``: a run with ``checkpoint_every``, the grid's long
runs), so a later phase of a long run (shaping, movement) is looked at without running up
to it; DIR is only read (the measured steps are recorded into a temporary directory).
Units: CPU seconds and milliseconds; steps of 0.1 s.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections import Counter
from typing import Any

HUB_COUNTERS = ("duplicates", "digest_mismatch", "summary_mismatch", "resends")
CAUSES = ("own put", "relay", "answer", "echo resend", "repair: missing", "repair: newer",
          "repair: whole replica", "query answer")


def run(workers: int, guides: int, warmup: int, steps: int) -> dict[str, Any]:
    """Per-step means over the measured steps of the bench's clover: ``cpu_s``,
    ``cpu_ms_per_robot_step``, ``packets_sent``, ``packets_in``, ``bytes_sent``, the hub
    counters, ``items_sent`` ({stigmergy: items}), ``items_by_cause`` ({cause: items queued},
    :data:`CAUSES`), ``merges`` ({"stigmergy key-prefix": versions offered to the merge, new
    or older than the one held}) and ``phases`` (the
    guides' phases at the end)."""
    from bench.scenarios import Scenario
    from bench.suite import mission_config
    from world.config import resolve
    from world.inprocess import inprocess_swarm

    cfg = resolve(mission_config(Scenario("flood", "inprocess", workers, guides),
                                 warmup + steps, 0))
    with inprocess_swarm(cfg) as (core, hosts, _):
        return measure(core, hosts, warmup, steps)


def run_from(run_dir: str, warmup: int, steps: int) -> dict[str, Any]:
    """:func:`run`'s figures from the checkpoint in ``run_dir`` on (``step``: the checkpoint's
    step, ``robots``); raises ``world.checkpoint.CheckpointError`` without one."""
    from world import checkpoint
    from world.inprocess import inprocess_swarm

    head, core, hosts = checkpoint.load(run_dir)
    with tempfile.TemporaryDirectory(prefix="smartswarm-flood-") as tmp:
        # the steps go on recording into empty streams here, not into the run's own
        for name in ("trajectory.csv", "events.jsonl"):
            open(os.path.join(tmp, name), "w").close()
        head = {**head, "recording": {**head["recording"], "trajectory": 0, "events": 0}}
        with inprocess_swarm(core.config, tmp, restore=(head, core, hosts)) as (core, hosts, _):
            out = measure(core, hosts, warmup, steps)
    return {"step": int(head["step"]), **out}


def measure(core: Any, hosts: dict, warmup: int, steps: int) -> dict[str, Any]:
    """:func:`run`'s figures over ``steps`` locksteps of an in-process swarm, after ``warmup``."""
    import runtime.packet as packet
    import runtime.stigmergy as stigmergy
    from world.inprocess import lockstep

    merges: Counter = Counter()
    sent: Counter = Counter()
    items_sent: Counter = Counter()
    by_cause: Counter = Counter()
    cause: list[str] = []   # innermost cause of the items queued now (an answer in a merge)
    on = [False]
    S, H, O = stigmergy.Stigmergy, stigmergy.StigmergyHub, packet.Outbox
    saved = {(cls, name): getattr(cls, name) for cls, name in (
        (S, "merge"), (S, "_local"), (S, "repair"), (S, "repair_missing"), (H, "answer"),
        (H, "resend"),
        (H, "on_queries"), (O, "build"), (O, "push"), (O, "relay"))}

    def caused(cls: type, name: str, what: str) -> None:
        fn = saved[(cls, name)]

        def wrapped(*args: Any) -> Any:
            cause.append(what)
            try:
                return fn(*args)
            finally:
                cause.pop()
        setattr(cls, name, wrapped)

    def counted_merge(self, key, *args):  # type: ignore[no-untyped-def]
        if on[0]:
            merges[f"{self.id} {str(key)[:3]}"] += 1
        cause.append("relay")
        try:
            return saved[(S, "merge")](self, key, *args)
        finally:
            cause.pop()

    def counted_repair(self, their_clock, *rest):  # type: ignore[no-untyped-def]
        # Stigmergy.repair's own test: entries newer than the neighbour's clock, else the whole
        newer = any(e.stamp > their_clock for e in self.entries.values())
        cause.append("repair: newer" if newer else "repair: whole replica")
        try:
            return saved[(S, "repair")](self, their_clock, *rest)
        finally:
            cause.pop()

    def queued(name: str) -> Any:
        fn = saved[(O, name)]

        def wrapped(self, cls, key, field, data, *rest):  # type: ignore[no-untyped-def]
            if on[0] and field == "g":
                by_cause[cause[-1] if cause else "other"] += 1
            return fn(self, cls, key, field, data, *rest)
        return wrapped

    def counted_build(self):  # type: ignore[no-untyped-def]
        out = saved[(O, "build")](self)
        if on[0] and out:
            sent["packets"] += 1
            sent["bytes"] += len(out)
            for it in packet.decode_shared(out).get("g") or ():
                items_sent[str(it[0])] += 1
        return out

    try:
        caused(S, "_local", "own put")
        caused(S, "repair_missing", "repair: missing")
        caused(H, "answer", "answer")
        caused(H, "resend", "echo resend")
        caused(H, "on_queries", "query answer")
        S.merge, S.repair = counted_merge, counted_repair
        O.build, O.push, O.relay = counted_build, queued("push"), queued("relay")
        vms = [vm for h in hosts.values() for vm in h.vms]
        for _ in range(warmup):
            lockstep(core, hosts)

        def totals() -> dict[str, int]:
            out = {k: sum(vm.hub.stats[k] for vm in vms) for k in HUB_COUNTERS}
            out["packets_in"] = sum(vm.stats["packets_in"] for vm in vms)
            out["malformed"] = sum(vm.stats["malformed"] for vm in vms)
            return out

        before, c0 = totals(), time.process_time()
        on[0] = True
        for _ in range(steps):
            lockstep(core, hosts)
        on[0] = False
        cpu = time.process_time() - c0
        after = totals()
        phases = Counter(str(vm.robot.status.get("phase")) for vm in vms
                         if vm.robot.role == "guide")
    finally:
        for (cls, name), fn in saved.items():
            setattr(cls, name, fn)
    n = max(steps, 1)
    out: dict[str, Any] = {"robots": len(vms), "cpu_s": cpu / n,
                           "cpu_ms_per_robot_step": cpu / n / len(vms) * 1e3,
                           "packets_sent": sent["packets"] / n, "bytes_sent": sent["bytes"] / n}
    out.update({k: (after[k] - before[k]) / n for k in after})
    out["items_sent"] = {k: v / n for k, v in items_sent.most_common()}
    out["items_by_cause"] = {k: v / n for k, v in by_cause.most_common()}
    out["merges"] = {k: v / n for k, v in merges.most_common()}
    out["phases"] = dict(phases)
    return out


def main(argv: list[str] | None = None) -> int:
    from bench import at_least

    ap = argparse.ArgumentParser(prog="python -m bench.flood", description=__doc__.split("\n")[0])
    ap.add_argument("workers", type=int, nargs="?", help="workers of the bench's clover (>= 1)")
    ap.add_argument("guides", type=int, nargs="?", help="guides (>= 1)")
    ap.add_argument("--from", dest="run_dir", metavar="DIR",
                    help="measure from the checkpoint in DIR instead (read only)")
    ap.add_argument("--warmup", type=int, default=20, help="steps before the measured ones (default 20)")
    ap.add_argument("--steps", type=int, default=5, help="measured steps (default 5)")
    ap.add_argument("--top", type=int, default=8, help="stigmergy keys to list (default 8)")
    args = ap.parse_args(argv)
    swarm = (args.workers is not None, args.guides is not None)
    if args.run_dir is None and swarm != (True, True):
        ap.error("WORKERS GUIDES: expected both, or --from DIR")
    if args.run_dir is not None and any(swarm):
        ap.error("--from: a checkpoint's swarm is its own; accepted: --from DIR without WORKERS GUIDES")
    checks = (("warmup", "--warmup", 0), ("steps", "--steps", 1), ("top", "--top", 1))
    if args.run_dir is None:
        checks = (("workers", "WORKERS", 1), ("guides", "GUIDES", 1)) + checks
    at_least(ap, args, checks)
    w, s = args.warmup, args.steps
    if args.run_dir is None:
        r = run(args.workers, args.guides, w, s)
        print(f"{args.workers}+{args.guides}, steps {w}-{w + s}, per step: ", end="")
    else:
        from world.checkpoint import CheckpointError

        try:
            r = run_from(args.run_dir, w, s)
        except CheckpointError as exc:
            ap.error(f"--from: {exc}")
        t0 = r["step"] + w
        print(f"{args.run_dir}: {r['robots']} robots, steps {t0}-{t0 + s}, per step: ", end="")
    print(f"CPU {r['cpu_s']:.2f} s ({r['cpu_ms_per_robot_step']:.3f} ms per robot-step), packets "
          f"sent {r['packets_sent']:.0f} ({r['bytes_sent'] / 1024:.0f} KiB), received "
          f"{r['packets_in']:.0f}, duplicate items received {r['duplicates']:.0f}, digest / "
          f"summary mismatches {r['digest_mismatch']:.0f} / {r['summary_mismatch']:.0f}, "
          f"malformed {r['malformed']:.0f}")
    print("guides' phases at the end:", ", ".join(f"{k} {v}" for k, v in r["phases"].items()))
    for sid, n in r["items_sent"].items():
        print(f"  items sent per step {n:9.1f}  stigmergy {sid}")
    for what, n in r["items_by_cause"].items():
        print(f"  items queued per step {n:7.1f}  {what}")
    for key, n in list(r["merges"].items())[:args.top]:
        print(f"  merge calls per step {n:8.1f}  stigmergy, key prefix: {key}")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    from deploy.pipes import run_tool

    raise SystemExit(run_tool(main))
