"""A command-line tool whose reader went away (``tool | head``): end quietly, exit code 141.

``smartswarm`` and the ``python -m bench.<tool>`` commands end through :func:`run_tool`:
a write into a closed pipe then ends the tool with the code a shell reports for a tool its
pipe stopped (128 + SIGPIPE), with no traceback.
"""
from __future__ import annotations

import os
import sys
from typing import Callable

CLOSED_PIPE = 141  # 128 + SIGPIPE


def run_tool(main: Callable[[], int | None]) -> int:
    """``main()``'s exit code, its output flushed here (not at exit, so that a closed pipe
    is this function's to handle); :data:`CLOSED_PIPE` if the output's reader is gone."""
    try:
        try:
            code = main()
        finally:  # also on SystemExit (argparse's --help and usage errors)
            sys.stdout.flush()
        return int(code or 0)
    except BrokenPipeError:
        # stdout sent to /dev/null so the interpreter's last flush does not fail again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return CLOSED_PIPE
