"""What a large swarm's stigmergy traffic is made of: ``python -m bench.flood WORKERS GUIDES
[--warmup W] [--steps N]``.

Runs the bench's clover (``bench.suite.mission_config``, seed 1) in-process, the whole swarm
in one process, ``--warmup`` steps unmeasured, then ``--steps`` steps measured: the CPU per
step and per robot-step (``time.process_time``), the packets sent and received, the
duplicate items received (versions a robot already held), the hub's digest and summary
mismatches (each queues a repair), the items sent per stigmergy, and the merges per
stigmergy and key prefix (which versions are still spreading). A phase where robots keep
hearing versions they hold, or re-send them on mismatches, is where a swarm's cost per
robot-step grows with its size (bench/README.md, "Task allocation by consensus").
Units: CPU seconds and milliseconds; steps of 0.1 s.
"""
from __future__ import annotations

import sys
import time
from collections import Counter
from typing import Any

from bench import SWARM, at_least, swarm_parser

HUB_COUNTERS = ("duplicates", "digest_mismatch", "summary_mismatch", "resends")


def run(workers: int, guides: int, warmup: int, steps: int) -> dict[str, Any]:
    """Per-step means over the measured steps: ``cpu_s``, ``cpu_ms_per_robot_step``,
    ``packets_sent``, ``packets_in``, ``bytes_sent``, the hub counters, ``items_sent``
    ({stigmergy: items}), ``merges`` ({"stigmergy key-prefix": merges}) and ``phases`` (the
    guides' phases at the end)."""
    from bench.scenarios import Scenario
    from bench.suite import mission_config
    import runtime.packet as packet
    import runtime.stigmergy as stigmergy
    from world.config import resolve
    from world.inprocess import inprocess_swarm, lockstep

    cfg = resolve(mission_config(Scenario("flood", "inprocess", workers, guides),
                                 warmup + steps, 0))
    merges: Counter = Counter()
    sent: Counter = Counter()
    items_sent: Counter = Counter()
    measuring = False
    merge, build = stigmergy.Stigmergy.merge, packet.Outbox.build

    def counted_merge(self, key, *args):  # type: ignore[no-untyped-def]
        if measuring:
            merges[f"{self.id} {str(key)[:3]}"] += 1
        return merge(self, key, *args)

    def counted_build(self):  # type: ignore[no-untyped-def]
        out = build(self)
        if measuring and out:
            sent["packets"] += 1
            sent["bytes"] += len(out)
            for it in packet.decode_shared(out).get("g") or ():
                items_sent[str(it[0])] += 1
        return out

    stigmergy.Stigmergy.merge, packet.Outbox.build = counted_merge, counted_build
    try:
        with inprocess_swarm(cfg) as (core, hosts, _):
            vms = [vm for h in hosts.values() for vm in h.vms]
            for _ in range(warmup):
                lockstep(core, hosts)

            def totals() -> dict[str, int]:
                out = {k: sum(vm.hub.stats[k] for vm in vms) for k in HUB_COUNTERS}
                out["packets_in"] = sum(vm.stats["packets_in"] for vm in vms)
                return out

            before, c0 = totals(), time.process_time()
            measuring = True
            for _ in range(steps):
                lockstep(core, hosts)
            measuring = False
            cpu = time.process_time() - c0
            after = totals()
            phases = Counter(str(vm.robot.status.get("phase")) for vm in vms
                             if vm.robot.role == "guide")
    finally:
        stigmergy.Stigmergy.merge, packet.Outbox.build = merge, build
    n = max(steps, 1)
    out: dict[str, Any] = {"cpu_s": cpu / n, "cpu_ms_per_robot_step": cpu / n / len(vms) * 1e3,
                           "packets_sent": sent["packets"] / n, "bytes_sent": sent["bytes"] / n}
    out.update({k: (after[k] - before[k]) / n for k in after})
    out["items_sent"] = {k: v / n for k, v in items_sent.most_common()}
    out["merges"] = {k: v / n for k, v in merges.most_common()}
    out["phases"] = dict(phases)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = swarm_parser("flood", __doc__)
    ap.add_argument("--warmup", type=int, default=20, help="steps before the measured ones (default 20)")
    ap.add_argument("--steps", type=int, default=5, help="measured steps (default 5)")
    ap.add_argument("--top", type=int, default=8, help="stigmergy keys to list (default 8)")
    args = ap.parse_args(argv)
    at_least(ap, args, SWARM + (("warmup", "--warmup", 0), ("steps", "--steps", 1), ("top", "--top", 1)))
    r = run(args.workers, args.guides, args.warmup, args.steps)
    w, s = args.warmup, args.steps
    print(f"{args.workers}+{args.guides}, steps {w}-{w + s}, per step: CPU {r['cpu_s']:.2f} s "
          f"({r['cpu_ms_per_robot_step']:.3f} ms per robot-step), packets sent "
          f"{r['packets_sent']:.0f} ({r['bytes_sent'] / 1024:.0f} KiB), received "
          f"{r['packets_in']:.0f}, duplicate items received {r['duplicates']:.0f}, digest / "
          f"summary mismatches {r['digest_mismatch']:.0f} / {r['summary_mismatch']:.0f}")
    print("guides' phases at the end:", ", ".join(f"{k} {v}" for k, v in r["phases"].items()))
    for sid, n in r["items_sent"].items():
        print(f"  items sent per step {n:9.1f}  stigmergy {sid}")
    for key, n in list(r["merges"].items())[:args.top]:
        print(f"  merges per step     {n:9.1f}  stigmergy, key prefix: {key}")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
