"""What sealing costs a lockstep step: ``python -m bench.auth [ROBOTS ...]``.

For a world of N robots every one of which sent a packet last step (the largest tick), times
encoding the world's state, sealing it (``runtime.platform.auth.Sealer.seal``), opening it (what every
host does once per step) and decoding it, and the same for one host's act (1 robot). Prints
microseconds per call (best of 7 runs of ``timeit``) and the seal + open share of the
encode + decode time. Units: us, bytes.
"""
from __future__ import annotations

import argparse
import timeit

import numpy as np

from runtime.platform import auth, wire

PACKET = 48  # bytes of a typical robot packet (a few stigmergy entries)


def _best(fn, number: int) -> float:
    return min(timeit.repeat(fn, number=number, repeat=7)) / number * 1e6


def measure(n: int) -> dict:
    """us per call of each part for a tick of ``n`` robots and a 1-robot act."""
    sealer = auth.Sealer(bytes(32))
    rng = np.random.default_rng(1)
    state = wire.StateBatch(0, 0.0, np.arange(n, dtype=np.int32), rng.uniform(-5, 5, (n, 2)),
                            rng.uniform(-3, 3, n), np.arange(n, dtype=np.int32),
                            [rng.bytes(PACKET) for _ in range(n)])
    tick = wire.encode_state(state)
    sealed = sealer.seal("tick", tick)
    act = wire.encode_act(wire.ActBatch(0, "h0", np.array([0], np.int32),
                                        np.zeros((1, 2), np.float32), [rng.bytes(PACKET)],
                                        [{"state": "shaping"}]))
    sealed_act = sealer.seal("act", act)
    k = max(20, 20000 // max(n, 1))
    out = {
        "robots": n, "tick_bytes": len(tick), "act_bytes": len(act),
        "tick_encode": _best(lambda: wire.encode_state(state), k),
        "tick_seal": _best(lambda: sealer.seal("tick", tick), k),
        "tick_open": _best(lambda: sealer.open("tick", sealed), k),
        "tick_decode": _best(lambda: wire.decode_state(tick), k),
        "act_encode_decode": _best(lambda: wire.decode_act(wire.encode_act(
            wire.decode_act(act))), 2000),
        "act_seal_open": _best(lambda: sealer.open("act", sealer.seal("act", act)), 2000),
    }
    out["tick_share_pct"] = 100 * (out["tick_seal"] + out["tick_open"]) / (
        out["tick_encode"] + out["tick_decode"])
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.auth", description=__doc__.split("\n")[0])
    p.add_argument("robots", nargs="*", type=int, default=[34, 316, 1032])
    args = p.parse_args(argv)
    print("robots  tick B  encode  seal  open  decode  (us)  seal+open/codec   act: codec  seal+open")
    for n in args.robots:
        m = measure(n)
        print(f"{m['robots']:6d} {m['tick_bytes']:7d} {m['tick_encode']:7.1f} {m['tick_seal']:5.1f} "
              f"{m['tick_open']:5.1f} {m['tick_decode']:7.1f}        {m['tick_share_pct']:5.1f} %"
              f"          {m['act_encode_decode']:6.1f}  {m['act_seal_open']:6.1f}")
    return 0


if __name__ == "__main__":
    from deploy.pipes import run_tool

    raise SystemExit(run_tool(main))
