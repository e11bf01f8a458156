"""`smartswarm cp-propagation`: steps for a CP change to reach every worker (docs/algorithm.md,
"Placement and experiments").

    smartswarm cp-propagation --workers 5000 --guides 4 --seed 1 [--loss 0.1]
    smartswarm cp-propagation --sweep --seeds 5 --jobs 2 --out DIR     # 10..5000 x 1..4

``--workers``, ``--guides`` and ``--seed`` take comma lists; the runs are their cross
product. With ``--out DIR`` the rows go to ``DIR/cpprop.csv`` (resumable: rows already there
are not rerun), which ``smartswarm report DIR`` plots. The experiment is in
``deploy.experiments.cpprop``.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import itertools
import multiprocessing
import sys
from pathlib import Path

from deploy.cli import UsageError
from deploy.experiments import cpprop

FIELDS = ("workers", "guides", "seed", "loss", "side_m", "steps", "seconds", "reached",
          "setup_steps", "wall_seconds")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "cp-propagation", help="time for a control-parameter change to reach every worker",
        description="Stigmergy only, no motion: workers at 0.5 robots/m² in a square, 1-4 "
        "guides on the edge midpoints put a new CP value; prints the steps (0.1 s) until "
        "every worker holds it.")
    p.add_argument("--workers", default=None, help="worker count(s), comma list (e.g. 5000)")
    p.add_argument("--guides", default=None, help="guide count(s) 1..4, comma list")
    p.add_argument("--seed", default="1", help="seed(s), comma list (default 1)")
    p.add_argument("--seeds", type=int, default=None, help="use seeds 1..K instead of --seed")
    p.add_argument("--loss", type=float, default=0.0, help="packet drop probability in [0, 1)")
    p.add_argument("--sweep", action="store_true",
                   help=f"workers {','.join(map(str, cpprop.WORKERS_GRID))} x guides 1..4 "
                   "(unless --workers/--guides are given)")
    p.add_argument("--max-steps", type=int, default=600, help="give up after this many steps")
    p.add_argument("--jobs", "-j", type=int, default=1, help="parallel runs (default 1)")
    p.add_argument("--out", help="directory for cpprop.csv")
    p.set_defaults(func=main)


def _ints(flag: str, text: str | None, default: tuple[int, ...] | None, lo: int, hi: int) -> list[int]:
    if text is None:
        if default is None:
            raise UsageError(f"{flag}: required (or use --sweep)")
        return list(default)
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"{flag}: expected a comma list of integers in {lo}..{hi}, got {text!r}") from None
    if not values or any(not lo <= v <= hi for v in values):
        raise UsageError(f"{flag}: expected a comma list of integers in {lo}..{hi}, got {text!r}")
    return values


def _done_keys(path: Path) -> set[tuple]:
    if not path.exists():
        return set()
    with open(path, newline="") as fh:
        return {(int(r["workers"]), int(r["guides"]), int(r["seed"]), float(r["loss"]))
                for r in csv.DictReader(fh)}


def _one(job: tuple[int, int, int, float, int]) -> dict:
    w, g, s, loss, max_steps = job
    return cpprop.run_cp(w, g, s, loss, max_steps).row()


def main(args: argparse.Namespace) -> int:
    workers = _ints("--workers", args.workers, cpprop.WORKERS_GRID if args.sweep else None, 1, 10**6)
    guides = _ints("--guides", args.guides, cpprop.GUIDES_GRID if args.sweep else None, 1, 4)
    if args.seeds is not None:
        if args.seeds < 1:
            raise UsageError(f"--seeds: expected an integer >= 1, got {args.seeds}")
        seeds = list(range(1, args.seeds + 1))
    else:
        seeds = _ints("--seed", args.seed, None, 0, 2**31 - 1)
    if not 0.0 <= args.loss < 1.0:
        raise UsageError(f"--loss: expected a probability in [0, 1), got {args.loss}")
    if args.max_steps < 1:
        raise UsageError(f"--max-steps: expected an integer >= 1, got {args.max_steps}")
    if args.jobs < 1:
        raise UsageError(f"--jobs: expected an integer >= 1, got {args.jobs}")
    csv_path = Path(args.out) / "cpprop.csv" if args.out else None
    done = _done_keys(csv_path) if csv_path else set()
    # Largest first, so the longest runs do not end up alone at the end of a parallel sweep.
    jobs = [(w, g, s, float(args.loss), args.max_steps)
            for w, g, s in itertools.product(sorted(workers, reverse=True), guides, seeds)
            if (w, g, s, float(args.loss)) not in done]
    if csv_path:
        csv_path.parent.mkdir(parents=True, exist_ok=True)
        if not csv_path.exists():
            csv_path.write_text(",".join(FIELDS) + "\n")
    print(f"{'workers':>8} {'guides':>6} {'seed':>5} {'steps':>6} {'seconds':>8} {'wall s':>7}")
    failed = 0
    if args.jobs == 1:
        results = map(_one, jobs)
        pool = None
    else:
        pool = cf.ProcessPoolExecutor(args.jobs, mp_context=multiprocessing.get_context("spawn"))
        results = pool.map(_one, jobs)
    try:
        for row in results:
            failed += not row["reached"]
            print(f"{row['workers']:>8} {row['guides']:>6} {row['seed']:>5} {row['steps']:>6} "
                  f"{row['seconds']:>8.1f} {row['wall_seconds']:>7.1f}"
                  + ("" if row["reached"] else "  (not reached)"), flush=True)
            if csv_path:
                with open(csv_path, "a", newline="") as fh:
                    csv.DictWriter(fh, FIELDS).writerow({k: row[k] for k in FIELDS})
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    if done:
        print(f"({len(done)} rows already in {csv_path} kept)", file=sys.stderr)
    return 1 if failed else 0
