"""The guides' task allocation at scale: ``python -m bench.auction WORKERS GUIDES
[--allocation consensus|auction] [--max-steps N]``.

Runs the bench's clover (``bench.suite.mission_config``, seed 1) in-process, the whole swarm
in one host core, from step 0 until every guide has left bidding (and ``--after N`` steps
more, to see the allocation barrier reach everyone), and prints every ``--every`` steps the
guides' bids so far, the new stigmergy versions all robots stored in that step and its CPU
time (``time.process_time``), then the totals. Every bid is a stigmergy version that the whole swarm relays once the workers hear
the guides, so this is where a large swarm's allocation spends its time (bench/README.md,
"The 2000-robot auction"). Units: steps of 0.1 s, CPU seconds.
"""
from __future__ import annotations

import sys
import time

from agents.allocation import ALLOCATIONS
from bench import SWARM, at_least, swarm_parser


def run(workers: int, guides: int, max_steps: int, every: int = 10, after: int = 0,
        allocation: str | None = None) -> dict:
    """Step until no guide is bidding (or ``max_steps``), then ``after`` steps more; returns
    steps (to the allocation's end), bids, cpu_s (likewise), done. ``allocation`` overrides
    the mission's ``[guide] allocation``."""
    from bench.scenarios import Scenario
    from bench.suite import mission_config
    from world.config import resolve
    from world.inprocess import inprocess_swarm, lockstep

    raw = mission_config(Scenario("auction", "inprocess", workers, guides), max_steps, 0)
    if allocation is not None:
        for r in raw["robots"]:
            if r["role"] == "guide":
                r["params"]["guide"] = {**r["params"].get("guide", {}), "allocation": allocation}
    cfg = resolve(raw)
    with inprocess_swarm(cfg) as (core, hosts, _):
        every_vm = [vm for h in hosts.values() for vm in h.vms]
        vms = [vm for vm in every_vm if vm.robot.role == "guide"]

        def bids() -> int:
            return sum(vm.script.allocator.bids for vm in vms if getattr(vm.script, "allocator", None))

        def stored() -> int:  # versions that changed a replica, all robots
            return sum(vm.hub.stats["merges"] for vm in every_vm)

        c0 = time.process_time()
        done, step, end, cpu_end, extra = False, 0, 0, 0.0, 0
        while step < max_steps and extra < after + (not done):
            t0, v0 = time.process_time(), stored()
            lockstep(core, hosts)
            step += 1
            if done:
                extra += 1
            elif all(vm.robot.status.get("phase") not in (None, "bidding") for vm in vms):
                done, end, cpu_end = True, step, time.process_time() - c0
            if step % every == 0:
                print(f"step {step:5d}  bids {bids():7d}  versions stored {stored() - v0:7d}  "
                      f"cpu {time.process_time() - t0:6.2f} s", file=sys.stderr, flush=True)
        if not done:
            end, cpu_end = step, time.process_time() - c0
        return {"steps": end, "bids": bids(), "cpu_s": round(cpu_end, 2), "done": done}


def main(argv: list[str] | None = None) -> int:
    ap = swarm_parser("auction", __doc__)
    ap.add_argument("--max-steps", type=int, default=1000, help="give up after this many steps")
    ap.add_argument("--after", type=int, default=0, help="steps to run on after the auction (default 0)")
    ap.add_argument("--every", type=int, default=10, help="print a line every N steps (default 10)")
    ap.add_argument("--allocation", choices=ALLOCATIONS, default=None,
                    help="allocation method (default: the mission's, consensus)")
    args = ap.parse_args(argv)
    at_least(ap, args, SWARM + (("max_steps", "--max-steps", 1), ("after", "--after", 0),
                                ("every", "--every", 1)))
    r = run(args.workers, args.guides, args.max_steps, every=args.every, after=args.after,
            allocation=args.allocation)
    state = "every guide allocated" if r["done"] else f"still bidding after {r['steps']} steps"
    print(f"{args.workers}+{args.guides}: {state}: {r['steps']} steps ({r['steps'] / 10:.1f} s "
          f"simulated), {r['bids']} bids, {r['cpu_s']} s CPU ({r['cpu_s'] / r['steps']:.3f} s per step)")
    return 0 if r["done"] else 1


if __name__ == "__main__":
    from deploy.pipes import run_tool

    raise SystemExit(run_tool(main))
