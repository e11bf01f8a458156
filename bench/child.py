"""The bench's child process: ``python -m bench.child KIND`` reads a JSON object of keyword
arguments on stdin (a run config is too big for a command line) and prints one JSON result.

Run apart from the bench so that its memory (PSS) is the measured swarm's alone.

- ``inprocess {"config", "warmup", "steps"[, "split_hosts"][, "spy"]}``: the lockstep loop of
  ``world.inprocess.run_inprocess`` (world core, its one host core, every tick and act through the wire
  codec), timed by part: world physics, the rest of the world core, the hosts' routing (the
  medium), VM steps, the rest of the host cores, the codec. The first ``warmup`` steps are not timed.
  ``spy {"output", "rate"[, "exe"]}``: py-spy records this process over the measured steps only
  (attached when they begin, stopped when they end), raw stacks to ``output``.
- ``cpprop {"workers", "guides", "seed"}``: ``deploy.experiments.cpprop.run_cp``, whole.
"""
from __future__ import annotations

import json
import os
import sys
import time
from typing import Any, Callable

from bench.measure import pss_kib


class _Timed:
    """Wraps a callable and adds its wall time to ``acc[key]`` while ``acc["on"]``."""

    def __init__(self, fn: Callable, acc: dict, key: str) -> None:
        self.fn, self.acc, self.key = fn, acc, key

    def __call__(self, *a: Any, **kw: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self.fn(*a, **kw)
        finally:
            self.acc[self.key] += time.perf_counter() - t0


def inprocess(config: dict, warmup: int, steps: int,
              on_measure: Callable[[], None] | None = None, split_hosts: bool = False,
              spy: dict | None = None) -> dict:
    """As :func:`_inprocess`; ``spy``: py-spy records the measured steps (module docs)."""
    if spy is None:
        return _inprocess(config, warmup, steps, on_measure, split_hosts)
    import signal
    import subprocess

    procs: list[subprocess.Popen] = []

    def attach() -> None:
        procs.append(subprocess.Popen(
            [spy.get("exe", "py-spy"), "record", "--format", "raw", "--rate", str(int(spy["rate"])),
             "--output", str(spy["output"]), "--pid", str(os.getpid())],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        time.sleep(1.0)  # py-spy samples from its first second on: let it attach

    try:
        return _inprocess(config, warmup, steps, attach, split_hosts)
    finally:
        for p in procs:  # py-spy writes its file on SIGINT
            p.send_signal(signal.SIGINT)
            p.wait(timeout=120)


def _inprocess(config: dict, warmup: int, steps: int,
               on_measure: Callable[[], None] | None = None, split_hosts: bool = False) -> dict:
    """Drive ``warmup + steps`` steps; seconds per part over the last ``steps``.

    The swarm runs in one host core, as ``smartswarm run --inprocess`` and sweeps run it;
    ``split_hosts`` keeps the config's hosts (the layout before the single-host driver).

    ``on_measure()`` (for profilers) is called when the measured steps begin."""
    from runtime.platform import wire
    from runtime.platform.idlegc import collect_due
    from world.config import resolve
    from world.inprocess import inprocess_swarm

    t_begin = time.perf_counter()
    cfg = resolve(config)
    with inprocess_swarm(cfg, split_hosts=split_hosts) as (core, hosts, _):
        acc = dict.fromkeys(("physics", "medium", "vm"), 0.0)
        # Instance attributes shadow the methods: the world core and VMs are not modified.
        core.physics.step = _Timed(core.physics.step, acc, "physics")
        for h in hosts.values():
            # each host core routes its robots from the world's state
            h.medium.routes = _Timed(h.medium.routes, acc, "medium")
            for vm in h.vms:
                vm.tick = _Timed(vm.tick, acc, "vm")
        startup = time.perf_counter() - t_begin
        world = host = codec = 0.0
        reason = "steps"
        done = 0
        t0 = time.perf_counter()
        for step in range(warmup + steps):
            if step == warmup:
                world = host = codec = 0.0
                for k in acc:
                    acc[k] = 0.0
                if on_measure is not None:
                    on_measure()
                t0 = time.perf_counter()
            end = core.finished()
            if end is not None:
                reason = end[1]
                break
            a = time.perf_counter()
            state = core.state()
            b = time.perf_counter()
            state = wire.decode_state(wire.encode_state(state))
            codec += time.perf_counter() - b
            world += b - a
            acts = {}
            for name in core.live_hosts():
                c1 = time.perf_counter()
                act = hosts[name].step(hosts[name].view(state))
                c2 = time.perf_counter()
                acts[name] = wire.decode_act(wire.encode_act(act))
                c3 = time.perf_counter()
                codec += c3 - c2
                host += c2 - c1
            d = time.perf_counter()
            core.apply(acts)
            world += time.perf_counter() - d
            collect_due()  # between steps, as lockstep: in loop_rest
            if step >= warmup:
                done += 1
        seconds = time.perf_counter() - t0
        pss_end = pss_kib(os.getpid())  # before the VMs are torn down
    parts = {
        "world": world, "world_physics": acc["physics"], "world_rest": world - acc["physics"],
        "host": host, "host_medium": acc["medium"], "host_vm": acc["vm"],
        "host_rest": host - acc["vm"] - acc["medium"], "codec": codec,
        "loop_rest": seconds - world - host - codec,
    }
    return {"steps": done, "seconds": seconds, "seconds_by_part": parts, "reason": reason,
            "startup_seconds": round(startup, 3), "pss_kib_run": pss_end,
            "host_cores": len(hosts)}


def cpprop(workers: int, guides: int, seed: int) -> dict:
    from deploy.experiments.cpprop import run_cp

    return run_cp(int(workers), int(guides), int(seed)).row()


KINDS: dict[str, Callable[..., dict]] = {"inprocess": inprocess, "cpprop": cpprop}


def _exit_with_parent(period: float = 0.5) -> None:
    """Exit when the bench that started us is gone: never linger as an orphan."""
    import threading

    from runtime.platform.supervised import Supervisor

    parent = Supervisor()

    def watch() -> None:
        while not parent.gone():
            time.sleep(period)
        os._exit(3)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    _exit_with_parent()
    if len(argv) != 1 or argv[0] not in KINDS:
        print(f"usage: python -m bench.child {{{','.join(KINDS)}}} < ARGS.json", file=sys.stderr)
        return 2
    result = KINDS[argv[0]](**json.load(sys.stdin))
    # The parent samples about once a second; a short run may end between two samples.
    result["pss_kib_end"] = pss_kib(os.getpid())
    sys.stdout.write(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
