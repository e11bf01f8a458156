"""Whether the process that started this one is gone: every process of a run that must not
outlive its starter asks here (the world, for its ``supervisor gone`` ending; the robot hosts;
the forking launcher; the bench's child).

Two signs, either enough: this process was reparented (``os.getppid()`` changed), or the read
end of a pipe whose write end only the supervisor holds (``--parent-fd``) reached end of file.
Neither comes at a fixed moment after the supervisor dies: the kernel releases a dead
process's descriptors (its router's sockets, the pipe) in no order a child can rely on, and
reparents its children after that. So a world whose every robot vanished at once, which is
what the death of the supervisor and its embedded router looks like from the world, waits a
moment for a sign (:meth:`Supervisor.gone` with ``wait``) before it calls the ending "lost
robots".
"""
from __future__ import annotations

import os
import select
import stat
import time


class Supervisor:
    """The process that started this one (its id read now); ``fd``: the read end of its
    pipe, or None (then reparenting is the only sign)."""

    POLL = 0.02  # s: reparenting is polled this often while waiting

    def __init__(self, fd: int | None = None) -> None:
        self.pid = os.getppid()
        self.fd = fd

    def gone(self, wait: float = 0.0) -> bool:
        """True once the supervisor has exited; waits up to ``wait`` seconds for a sign.
        Never written to, the pipe is readable only at end of file."""
        end = time.monotonic() + wait
        while True:
            if os.getppid() != self.pid:
                return True
            left = max(0.0, end - time.monotonic())
            if self.fd is not None:
                try:
                    if select.select([self.fd], [], [], min(left, self.POLL))[0]:
                        return True
                except (OSError, ValueError):
                    return True   # the descriptor is no longer ours: treat as gone
            elif left:
                time.sleep(min(left, self.POLL))
            if not left:
                return False


def check_fd(fd: int) -> str | None:
    """None if ``fd`` is an open pipe's descriptor, else what is wrong with it."""
    try:
        mode = os.fstat(fd).st_mode
    except OSError:
        return f"{fd} is not an open descriptor (expected the read end of the supervisor's pipe)"
    if not stat.S_ISFIFO(mode):
        return f"{fd} is not a pipe (expected the read end of the supervisor's pipe)"
    return None
