"""The guides' auction at scale: ``python -m bench.auction WORKERS GUIDES [--max-steps N]``.

Runs the bench's clover (``bench.suite.mission_config``, seed 1) in-process, the whole swarm
in one host core, from step 0 until every guide has left bidding, and prints the steps, the
guides' bids and the CPU time of this process (``time.process_time``) every 10 steps and at
the end. Every bid is a stigmergy version that the whole swarm relays once the workers hear
the guides, so this is where a large swarm's allocation spends its time (bench/README.md,
"The 2000-robot auction"). Units: steps of 0.1 s, CPU seconds.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time


def run(workers: int, guides: int, max_steps: int, every: int = 10) -> dict:
    """Step until no guide is bidding (or ``max_steps``); returns steps, bids, cpu_s, done."""
    from bench.scenarios import Scenario
    from bench.suite import mission_config
    from world.config import resolve
    from world.core import WorldCore
    from world.inprocess import inprocess_hosts, lockstep
    from world.recording import Recorder

    cfg = resolve(mission_config(Scenario("auction", "inprocess", workers, guides), max_steps, 0))
    out = tempfile.mkdtemp(prefix="smartswarm-auction-")
    recorder = Recorder(out, cfg)
    layout, hosts = inprocess_hosts(cfg)
    core = WorldCore(layout, recorder)
    try:
        for h in hosts.values():
            h.start()
        vms = [vm for h in hosts.values() for vm in h.vms if vm.robot.role == "guide"]

        def bids() -> int:
            return sum(vm.script.auction.bids for vm in vms if getattr(vm.script, "auction", None))

        c0 = time.process_time()
        done, step = False, 0
        while step < max_steps and not done:
            lockstep(core, hosts)
            step += 1
            done = all(vm.robot.status.get("phase") not in (None, "bidding") for vm in vms)
            if step % every == 0:
                print(f"step {step:5d}  bids {bids():7d}  cpu {time.process_time() - c0:8.1f} s",
                      file=sys.stderr, flush=True)
        return {"steps": step, "bids": bids(), "cpu_s": round(time.process_time() - c0, 2),
                "done": done}
    finally:
        for h in hosts.values():
            h.stop()
        recorder.close()
        shutil.rmtree(out, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.auction", description=__doc__.split("\n")[0])
    ap.add_argument("workers", type=int, help="workers (>= 1)")
    ap.add_argument("guides", type=int, help="guides (>= 1)")
    ap.add_argument("--max-steps", type=int, default=1000, help="give up after this many steps")
    args = ap.parse_args(argv)
    for name, label in (("workers", "WORKERS"), ("guides", "GUIDES"), ("max_steps", "--max-steps")):
        if getattr(args, name) < 1:
            ap.error(f"{label} must be an integer >= 1")
    r = run(args.workers, args.guides, args.max_steps)
    state = "every guide allocated" if r["done"] else f"still bidding after {r['steps']} steps"
    print(f"{args.workers}+{args.guides}: {state}: {r['steps']} steps ({r['steps'] / 10:.1f} s "
          f"simulated), {r['bids']} bids, {r['cpu_s']} s CPU ({r['cpu_s'] / r['steps']:.3f} s per step)")
    return 0 if r["done"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
