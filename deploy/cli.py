"""The `smartswarm` command: one entry point, one module per subcommand.

Each subcommand lives in its own module under ``deploy/`` and exposes
``register(subparsers) -> None`` (adds its parser and sets ``func``) and the function it sets,
``func(args) -> int`` (the exit code). Bad input exits with code 2 and a one-line message
naming the field and the accepted values, before any process starts.
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys

from deploy.pipes import run_tool

# Subcommand modules, in the order `smartswarm --help` lists them.
COMMANDS: list[str] = [
    "deploy.cmd_run",
    "deploy.cmd_faults",
    "deploy.cmd_tap",
    "deploy.cmd_sweep",
    "deploy.cmd_cpprop",
    "deploy.cmd_report",
    "deploy.cmd_reproduce",
    "deploy.cmd_replay",
    "deploy.cmd_bench",
    "deploy.cmd_robot",
    "deploy.cmd_fakerobot",
    "deploy.cmd_world",
    "deploy.cmd_router",
    "deploy.cmd_view",
    "deploy.cmd_export",
]


class UsageError(Exception):
    """Bad user input: printed as one line, exit code 2."""


def int_arg(name: str, raw: str | None, lo: int, default: int | None = None) -> int | None:
    """Parse the integer flag ``--name`` (``raw`` as typed; ``None`` = not given -> ``default``).

    Raises UsageError naming the flag and the accepted values.
    """
    if raw is None:
        return default
    try:
        v = int(raw)
    except ValueError:
        raise UsageError(f"--{name}: {raw!r} is not an integer; accepted: integers >= {lo}") from None
    if v < lo:
        raise UsageError(f"--{name}: {v}; accepted: integers >= {lo}")
    return v


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="smartswarm",
        description="Run robot swarms: guides shape a worker swarm into a pattern and move it. "
        "All quantities are SI (metres, seconds, radians).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue  # subcommand not built yet
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    # Ctrl-C or `kill -INT` stops every command cleanly, also when whatever started us ignores
    # SIGINT (a shell's background job, some CI runners): Python leaves an inherited "ignore"
    # in place, and the run would then only stop by SIGTERM.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        # whoever reads the output may stop (`| head`): end quietly as other tools do
        return run_tool(lambda: args.func(args))
    except UsageError as exc:
        print(f"smartswarm {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    # `python -m deploy.cli`: run the imported module's main, so the subcommands' UsageError
    # (deploy.cli.UsageError) is the class main catches, not a second __main__ copy of it.
    from deploy.cli import main as _main

    sys.exit(_main())
