"""`smartswarm sweep SWEEP.toml --jobs J --out DIR`: run a grid of missions and tabulate it.

The sweep file format is in ``deploy.experiments.sweepspec``; the out dir layout in
``deploy.experiments.runner``. Rerunning the same command resumes: finished runs are kept.
"""
from __future__ import annotations

import argparse
import os
import sys
import tomllib
from collections import Counter
from pathlib import Path

from deploy.cli import UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sweep", help="run a sweep file's grid of runs in parallel and write the results table",
        description="Run the cross product of a sweep file (missions, worker and guide counts, "
        "shapes, seeds, any mission field) over J processes. Resumable: finished runs are "
        "not rerun. Writes runs.csv, results.csv and results.parquet in DIR.")
    p.add_argument("sweep", help="sweep file (TOML), or the name of one shipped in agents/sweeps")
    p.add_argument("--jobs", "-j", type=int, default=1, help="parallel runs (default 1)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="set a mission field for every run, e.g. robot=holonomic (repeatable; "
                   "VALUE is a TOML value: 600.0, true, \"text\" or a bare word)")
    p.add_argument("--only", action="append", default=[], metavar="FIELD=V1,V2",
                   help="run only the runs whose FIELD is one of the values (repeatable)")
    p.add_argument("--dry-run", action="store_true",
                   help="list the runs, each with where it stands in --out (finished, at a "
                   "checkpoint, to run), and exit")
    p.set_defaults(func=main)


def shipped_sweep(name: str) -> Path:
    """Path of a sweep file given as a path or as a name shipped in agents/sweeps."""
    path = Path(name)
    if path.exists():
        return path
    import agents

    shipped = Path(agents.__file__).parent / "sweeps" / f"{name.removesuffix('.toml')}.toml"
    if shipped.exists():
        return shipped
    names = sorted(p.stem for p in shipped.parent.glob("*.toml"))
    raise UsageError(f"sweep: {name!r} is neither a file nor a shipped sweep; shipped: {', '.join(names)}")


def _assignment(text: str) -> tuple[str, object]:
    """Parse ``FIELD=VALUE``; VALUE as TOML, or as a string when it is a bare word."""
    field, sep, value = text.partition("=")
    if not sep or not field.strip() or not value.strip():
        raise UsageError(f"--set: expected FIELD=VALUE, got {text!r}")
    try:
        return field.strip(), tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        return field.strip(), value.strip()


def matching(params: list[dict], only: list[str]) -> list[int]:
    """Indices of the runs (their ``params``) matching every ``--only FIELD=V1,V2`` filter
    (values compared as text). Raises UsageError for a malformed filter, an unknown field or
    no match."""
    keep = list(range(len(params)))
    fields = sorted({k for p in params for k in p})
    for spec in only:
        field, sep, values = spec.partition("=")
        if not sep or not field or not values:
            raise UsageError(f"--only: expected FIELD=V1,V2,..., got {spec!r}")
        if field not in fields:
            raise UsageError(f"--only: unknown field {field!r}; fields of these runs: {', '.join(fields)}")
        wanted = set(values.split(","))
        keep = [i for i in keep if str(params[i].get(field)) in wanted]
    if not keep:
        raise UsageError(f"--only: no run matches {' '.join(only)}")
    return keep


def select(sweep: sweepspec.Sweep, only: list[str]) -> sweepspec.Sweep:
    """The runs of ``sweep`` matching every ``FIELD=V1,V2`` filter (:func:`matching`)."""
    from deploy.experiments import sweepspec
    return sweepspec.Sweep(sweep.name, sweep.runner,
                           [sweep.runs[i] for i in matching([r.params for r in sweep.runs], only)])


def main(args: argparse.Namespace) -> int:
    # Imported here, not at module level: every `smartswarm` command imports this module to
    # register its parser, and the sweep tables pull in pandas.
    from deploy.experiments import runner, sweepspec, table

    if args.jobs < 1 or args.jobs > 4 * (os.cpu_count() or 1):
        raise UsageError(f"--jobs: expected 1..{4 * (os.cpu_count() or 1)}, got {args.jobs}")
    path = shipped_sweep(args.sweep)
    try:
        sweep = sweepspec.load_sweep(path, overrides=dict(_assignment(a) for a in args.set))
    except sweepspec.SweepError as exc:
        raise UsageError(str(exc)) from None
    sweep = select(sweep, args.only)
    out = Path(args.out)
    if args.dry_run:
        kinds: Counter[str] = Counter()
        for spec in sweep.runs:
            kind, text = runner.run_state(out / "runs" / spec.name, spec)
            kinds[kind] += 1
            print(f"{spec.name}\t{text}")
        sys.stdout.flush()  # the list before the count when both go to one terminal
        print(f"{len(sweep.runs)} runs: {kinds['finished']} finished, {kinds['checkpoint']} with a "
              f"checkpoint, {kinds['rerun']} to run again, {kinds['todo']} to run (in {out})",
              file=sys.stderr)
        return 0
    try:
        counts = runner.run_sweep(sweep, out, args.jobs, sweep_text=path.read_text(encoding="utf-8"))
    except KeyboardInterrupt:  # the runner has stopped its children; keep what finished
        results = table.write_tables(out)
        finished = int(results["runs"].sum()) if len(results) else 0
        print(f"sweep {sweep.name}: interrupted; {finished} finished run(s) in {out / 'runs.csv'}; "
              "the same command resumes the rest", file=sys.stderr)
        return 130
    results = table.write_tables(out)
    print(f"sweep {sweep.name}: {counts['ran']} run, {counts['skipped']} kept, "
          f"{counts['failed']} failed; {len(results)} configurations in {out / 'results.csv'}",
          file=sys.stderr)
    return 1 if counts["failed"] else 0
