"""Where the time goes, by part: ``python -m bench.profile ...``.

Two sources, one set of categories (world physics, medium routing, codec, VM runtime, worker
law, guide law, world core and recording, zenoh's Python side, other):

- ``python -m bench.profile inprocess WORKERS GUIDES [--warmup W] [--steps N] [--pack K]``:
  runs the clover in-process (``python -m bench.child inprocess``) with py-spy (``pip install
  py-spy``) attached over the ``--steps`` measured steps only (not the warmup, not imports
  and set-up). py-spy samples from outside the process, so the GIL does not bias the samples
  and time in numpy, scipy or pymunk is charged to the code of ours that called it.
- ``python -m bench.profile collapsed FILE ...``: the same table from py-spy's collapsed
  stacks (``py-spy record --format raw -p PID -o FILE``), e.g. of a running world or host
  process of a ``smartswarm bench`` scenario.

A sample is charged to the worker (guide) law when its stack passes through
``agents/worker.py`` (``agents/guide.py``), runtime calls the script makes included; otherwise
to the innermost frame from ``runtime/``, ``world/``, ``agents/`` or ``bench/``.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections import Counter

# (path fragment, category), checked in order against the innermost frame of ours.
FILES: list[tuple[str, str]] = [
    ("world/physics.py", "world physics"),
    ("runtime/medium.py", "medium routing"),
    ("runtime/platform/wire.py", "codec"),
    ("runtime/platform/transport.py", "zenoh (python side)"),
    ("runtime/platform/host.py", "host loop"),
    ("world/world.py", "world loop"),
    ("world/core.py", "world core + recording"),
    ("world/recording.py", "world core + recording"),
    ("runtime/", "VM runtime"),
    ("agents/", "agent scripts (shared)"),
    ("bench/", "bench driver"),
]
LAWS: list[tuple[str, str]] = [("agents/worker.py", "worker law"), ("agents/guide.py", "guide law")]
OURS = ("runtime/", "world/", "agents/", "bench/")


def categorize(files: list[str]) -> str:
    """Category of one sample from its stack's file names, outermost first."""
    for frag, cat in LAWS:
        if any(frag in f for f in files):
            return cat
    for f in reversed(files):
        if any(o in f for o in OURS):
            for frag, cat in FILES:
                if frag in f:
                    return cat
    if any("zenoh" in f for f in files):
        return "zenoh (python side)"
    return "other"


def table(counts: Counter, title: str) -> str:
    total = sum(counts.values()) or 1
    lines = [f"{title}: {total} samples"]
    for cat, n in counts.most_common():
        lines.append(f"  {cat:<26} {100.0 * n / total:5.1f} %")
    return "\n".join(lines)


_FRAME = re.compile(r"(.+) \(([^():]+):\d+\)$")
# A lockstep-loop sample has one of these frames (set-up such as WorldCore.__init__ has not).
LOOP_FUNCS = {"WorldCore.apply", "WorldCore.state", "HostCore.step", "HostCore.view",
              "encode_state", "decode_state", "encode_act", "decode_act"}


def collapsed(paths: list[str], loop_only: bool = False) -> tuple[Counter, Counter]:
    """(category counts, innermost-function-of-ours counts) from py-spy raw stack files.

    ``loop_only``: keep only samples of the lockstep loop (a frame of ``LOOP_FUNCS``), not
    imports and set-up."""
    counts: Counter = Counter()
    funcs: Counter = Counter()
    for path in paths:
        with open(path) as f:
            for line in f:
                stack, _, n = line.rstrip().rpartition(" ")
                if not stack or not n.isdigit():
                    continue
                frames = [m.groups() for fr in stack.split(";") if (m := _FRAME.match(fr))]
                files = [fl for _, fl in frames]
                if loop_only and not any(fn in LOOP_FUNCS for fn, _ in frames):
                    continue
                counts[categorize(files)] += int(n)
                for fn, fl in reversed(frames):
                    if any(o in fl for o in OURS):
                        funcs[f"{fl}:{fn}"] += int(n)
                        break
    return counts, funcs


def profile_inprocess(workers: int, guides: int, steps: int, warmup: int, pack: int | None,
                      rate: int) -> tuple[Counter, Counter]:
    """Run the clover in a child under py-spy; returns its loop samples by category.

    ``pack`` None: one host core for the swarm (as in-process runs step it); K: hosts of K."""
    from bench.scenarios import Scenario
    from bench.suite import mission_config
    from world.config import resolve

    spy = shutil.which("py-spy")
    if spy is None:
        raise SystemExit("bench.profile: py-spy not found (pip install py-spy)")
    cfg = resolve(mission_config(Scenario("profile", "inprocess", workers, guides), steps, warmup),
                  pack=pack or 1)
    fd, out = tempfile.mkstemp(prefix="smartswarm-profile-", suffix=".txt")
    os.close(fd)
    payload = json.dumps({"config": cfg, "warmup": warmup, "steps": steps,
                          "split_hosts": pack is not None,
                          "spy": {"exe": spy, "output": out, "rate": rate}}).encode()
    try:
        subprocess.run([sys.executable, "-m", "bench.child", "inprocess"],
                       input=payload, stdout=subprocess.DEVNULL, check=True)
        return collapsed([out], loop_only=True)
    finally:
        os.unlink(out)


def print_tables(counts: Counter, funcs: Counter, title: str, top: int) -> None:
    print(table(counts, title))
    total = sum(funcs.values()) or 1
    print("innermost functions of ours:")
    for fn, n in funcs.most_common(top):
        print(f"  {100.0 * n / total:5.1f} %  {fn}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.profile", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="kind", required=True)
    p = sub.add_parser("inprocess", help="profile an in-process clover run under py-spy")
    p.add_argument("workers", type=int)
    p.add_argument("guides", type=int)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--pack", type=int, default=None,
                   help="VMs per host core (default: the whole swarm in one, as in-process runs do; "
                        "1: one per robot, the per-robot codec calls of one process per robot)")
    p.add_argument("--rate", type=int, default=250, help="samples per second")
    p.add_argument("--top", type=int, default=15, help="functions to list")
    c = sub.add_parser("collapsed", help="categorize py-spy --format raw files")
    c.add_argument("files", nargs="+")
    c.add_argument("--top", type=int, default=15, help="functions to list")
    args = ap.parse_args(argv)
    if args.kind == "collapsed":
        counts, funcs = collapsed(args.files)
        print_tables(counts, funcs, ", ".join(os.path.basename(f) for f in args.files), args.top)
        return 0
    counts, funcs = profile_inprocess(args.workers, args.guides, args.steps, args.warmup,
                                      args.pack, args.rate)
    print_tables(counts, funcs, f"in-process clover {args.workers}+{args.guides}, pack {args.pack or 'all'}, "
                 f"{args.warmup}+{args.steps} steps", args.top)
    return 0


if __name__ == "__main__":
    from deploy.pipes import run_tool

    raise SystemExit(run_tool(main))
