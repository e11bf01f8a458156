"""Micro-benchmark of the agent runtime: ``python -m bench.runtime [--quick]``.

Prints stigmergy puts/s and merges/s, VM steps/s for a worker-like script with 20
neighbours (idle step, and a step that hears 20 packets), a LocalSwarm flood and the radio
traffic of a dense quiet swarm, with ratios to what the platform needs: 1000 robots at 10 steps/s on 2 cores is 5000 VM steps/s
per core (``NEED_STEPS``).
"""
from __future__ import annotations

import argparse
import math
import time
from typing import Callable

import numpy as np

from runtime import VM, LocalSwarm, Medium, Robot, Script, TickIn
from runtime.packet import Outbox, encode, pack
from runtime.stigmergy import StigmergyHub

NEED_STEPS = 1000 * 10 / 2       # VM steps/s per core for 1000 robots at 10 Hz on 2 cores
CP_SID = 1
CPS = ("density", "fov", "mode", "rfov")


class BenchWorker(Script):
    """Worker-like: reads the four CPs, a vectorised harmonic law over its neighbours."""

    def init(self, robot: Robot) -> None:
        self.cp = robot.stigmergy(CP_SID)

    def step(self, robot: Robot) -> None:
        cp = [self.cp.get(k) for k in CPS]
        if None in cp:
            return  # no CP yet: stand still
        ids, dist, azi = robot.neighbors.arrays()
        near = dist < cp[1]
        if not near.any():
            return
        d = dist[near].astype(np.float64)
        a = azi[near].astype(np.float64)
        x = d - cp[0]
        mag = np.sign(x) * 2.0 * x * x / 2.0
        robot.goto(float(np.mean(mag * np.cos(a))), float(np.mean(mag * np.sin(a))))


def _rate(fn: Callable[[], int], seconds: float) -> float:
    """Operations per second of ``fn`` (which returns how many it did), over ``seconds``."""
    n = 0
    t0 = time.perf_counter()
    while True:
        n += fn()
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return n / dt


def _hub() -> StigmergyHub:
    ob = Outbox(0, 4096, {"broadcast": 64, "stigmergy": 1 << 20, "barrier": 64, "swarm": 4})
    return StigmergyHub(0, ob, digest_period=10, digest_max=8, query_backoff=0,
                        tombstone_ttl=60.0)


def bench_puts(seconds: float) -> float:
    hub = _hub()
    s = hub.open(CP_SID)
    keys = [f"k{i}" for i in range(100)]
    v = [0.0]

    def run() -> int:
        v[0] += 1.0
        hub.tick(int(v[0]), v[0] * 0.1, False)          # one step per round of puts
        for k in keys:
            s.put(k, v[0])
        hub.outbox.queues["stigmergy"].items.clear()   # as if sent
        return len(keys)
    return _rate(run, seconds)


def bench_merges(seconds: float) -> float:
    hub = _hub()
    raw = pack(0.7)
    stamp = [1]

    def run() -> int:
        st = stamp[0]
        stamp[0] += 1
        hub.tick(st, st * 0.1, False)
        hub.on_entries([[CP_SID, None, f"k{i}", st, 7, 0, None, raw] for i in range(100)])
        hub.outbox.queues["stigmergy"].items.clear()
        return 100
    return _rate(run, seconds)


def _worker_vm(rid: int = 0, script: Script | None = None) -> VM:
    vm = VM(rid, script or BenchWorker(), role="worker", seed=1, params={}, localization=False)
    vm.start()
    for k, val in zip(CPS, (0.7, 0.9, "loose", 0.8)):
        vm.robot.stigmergy(CP_SID).put(k, val)
    return vm


def bench_vm_steps(seconds: float, inbox_packets: int, script: Script | None = None) -> float:
    vm = _worker_vm(script=script)
    rng = np.random.default_rng(0)
    ids = np.arange(1, 21, dtype=np.int32)
    dist = rng.uniform(0.3, 1.2, 20).astype(np.float32)
    azi = rng.uniform(-math.pi, math.pi, 20).astype(np.float32)
    # neighbours' packets: swarm gossip, a beacon and a CP digest, as a worker hears them
    cp = vm.hub.stigs[CP_SID]
    digest = [CP_SID, None, 4, cp.digest_hash, cp.clock]
    pkts = [encode(int(i), w=[1], b=[["beacon", 0]], d=[digest]) for i in ids[:inbox_packets]]
    step = [0]

    def run() -> int:
        for _ in range(100):
            t = step[0]
            step[0] += 1
            vm.tick(TickIn(t, t * 0.1, None, ids, dist, azi, pkts, []))
        return 100
    return _rate(run, seconds)


def bench_flood(n: int) -> tuple[int, float]:
    """A CP put flooding ``n`` static workers at 0.5 robots/m²: (steps, wall seconds)."""
    side = math.sqrt(n / 0.5)
    xy = np.random.default_rng(1).uniform(-side / 2, side / 2, (n, 2))
    vms = [VM(i, BenchWorker(), role="worker", seed=1, params={}, localization=False)
           for i in range(n)]
    sw = LocalSwarm(vms, xy, np.zeros(n), Medium(4.0), kinematics="static")
    for k, val in zip(CPS, (0.6, 0.9, "loose", 0.8)):
        vms[0].robot.stigmergy(CP_SID).put(k, val)
    t0 = time.perf_counter()
    steps = sw.run(500, until=lambda s: all(v.hub.stigs.get(CP_SID) is not None
                                            and v.hub.stigs[CP_SID].size() == len(CPS)
                                            for v in s.vms))
    return steps, time.perf_counter() - t0


class _Changer(Script):
    """Robot 0 changes a CP every 50 steps; every robot is in swarm 1 (gossips it)."""

    def init(self, robot: Robot) -> None:
        self.cp = robot.stigmergy(CP_SID)
        robot.swarm(1).join()

    def step(self, robot: Robot) -> None:
        if robot.id == 0 and robot.step_count % 50 == 0:
            self.cp.put("density", 0.6 + 0.001 * robot.step_count)


def bench_traffic(n: int, steps: int = 200) -> tuple[float, float, bool]:
    """Radio traffic of ``n`` static robots packed as the paper's workers (area fraction
    0.1, so about everyone hears everyone), 10 % loss: (packets and bytes per robot-step,
    whether every replica agrees at the end)."""
    h = math.sqrt(math.pi * 0.085037 ** 2 * n / 0.1) / 2
    xy = np.random.default_rng(1).uniform(-h, h, (n, 2))
    vms = [VM(i, _Changer(), role="worker", seed=1, params={}, localization=False)
           for i in range(n)]
    sw = LocalSwarm(vms, xy, np.zeros(n), Medium(4.0, loss=0.1, seed=1), kinematics="static")
    sw.run(steps)
    pk = sum(v.outbox.sent_packets for v in vms) / (n * steps)
    by = sum(v.outbox.sent_bytes for v in vms) / (n * steps)
    agree = len({v.robot.stigmergy(CP_SID).get("density") for v in vms}) == 1
    return pk, by, agree


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.runtime", description=__doc__)
    ap.add_argument("--quick", action="store_true", help="short runs (about 3 s in all)")
    ap.add_argument("--flood", type=int, default=2000, help="robots in the flood test")
    args = ap.parse_args(argv)
    if args.flood < 2:
        ap.error(f"--flood: expected an integer >= 2, got {args.flood}")
    sec = 0.3 if args.quick else 1.5
    puts = bench_puts(sec)
    merges = bench_merges(sec)
    empty = bench_vm_steps(sec, 0, Script())
    idle = bench_vm_steps(sec, 0)
    busy = bench_vm_steps(sec, 20)
    print(f"stigmergy puts/s          {puts:12,.0f}")
    print(f"stigmergy merges/s        {merges:12,.0f}")
    print(f"VM steps/s, empty script  {empty:12,.0f}   x{empty / NEED_STEPS:.1f} of need "
          f"(the runtime's own cost per step)")
    print(f"VM steps/s, 20 nbrs idle  {idle:12,.0f}   x{idle / NEED_STEPS:.1f} of need "
          f"({NEED_STEPS:,.0f}/s per core)")
    print(f"VM steps/s, 20 nbrs, 20 packets in {busy:10,.0f}   x{busy / NEED_STEPS:.1f} of need")
    n = 500 if args.quick else args.flood
    steps, wall = bench_flood(n)
    print(f"LocalSwarm flood, {n} robots: {steps} steps in {wall:.2f} s = "
          f"{n * steps / wall:,.0f} robot-steps/s")
    n = 100 if args.quick else 300
    pk, by, agree = bench_traffic(n)
    print(f"radio traffic, {n} dense robots, a CP change every 5 s, 10 % loss: "
          f"{pk:.3f} packets and {by:.1f} bytes per robot-step; replicas agree: {agree}")
    return 0


if __name__ == "__main__":
    from deploy.pipes import run_tool

    raise SystemExit(run_tool(main))
