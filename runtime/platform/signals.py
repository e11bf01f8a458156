"""SIGINT/SIGTERM for processes whose main thread blocks inside zenoh (hosts, the world).

Python runs signal handlers only in the main thread between bytecodes, never while it blocks in
a zenoh channel's ``recv``. :func:`block` masks the signals in the calling thread (call it
before opening zenoh, so zenoh's threads inherit the mask); :class:`SignalWatch` then takes them
in a thread of its own and calls ``on_signal``.

Threads started before :func:`block` (OpenBLAS starts its pool when numpy is imported) keep the
signals unmasked, and the kernel hands a process signal to such a thread: there the default
action would kill the process. So :func:`block` also installs a handler whose only effect is
the signal number written to a wakeup pipe (``signal.set_wakeup_fd``, safe in any thread), and
the watch reads that pipe as well as ``sigtimedwait``.

Only a signal number of the waited set counts: after a SIGSTOP/SIGCONT pause ``sigtimedwait``
can return a siginfo naming no signal (the wait was interrupted), and taking that for a
SIGTERM ended every paused process.
"""
from __future__ import annotations

import os
import select
import signal
import threading
from typing import Callable

SIGNALS = {signal.SIGINT, signal.SIGTERM}
_wakeup: list[int] = []  # the read end of the wakeup pipe, once block() made it


def block() -> None:
    """Mask SIGINT and SIGTERM in this thread and in the threads it starts from now on; in the
    main thread, also route them to the wakeup pipe for threads that do not mask them."""
    signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    if _wakeup or threading.current_thread() is not threading.main_thread():
        return
    r, w = os.pipe()
    os.set_blocking(r, False)
    os.set_blocking(w, False)
    for sig in SIGNALS:
        signal.signal(sig, _noted)
    signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    _wakeup.append(r)


def _noted(signum: int, frame: object) -> None:
    """The Python-level handler: nothing to do, the wakeup pipe already has the number."""


class SignalWatch(threading.Thread):
    """Waits for SIGINT/SIGTERM; calls ``on_signal()`` for each, and ``tick()`` every ``poll`` s."""

    def __init__(self, on_signal: Callable[[], None], tick: Callable[[], None] | None = None,
                 poll: float = 0.5) -> None:
        super().__init__(name="signal-watch", daemon=True)
        self.on_signal = on_signal
        self.on_tick = tick
        self.poll = poll
        self.done = threading.Event()

    def _wait(self) -> bool:
        """True if SIGINT or SIGTERM came within ``poll`` s."""
        got = False
        if _wakeup:
            if select.select(_wakeup, [], [], self.poll)[0]:
                try:
                    got = any(b in SIGNALS for b in os.read(_wakeup[0], 256))
                except BlockingIOError:
                    pass
            info = signal.sigtimedwait(SIGNALS, 0)
        else:
            info = signal.sigtimedwait(SIGNALS, self.poll)
        return got or (info is not None and info.si_signo in SIGNALS)

    def run(self) -> None:
        while not self.done.is_set():
            if self._wait():
                self.on_signal()
            if self.on_tick is not None:
                self.on_tick()

    def stop(self) -> None:
        self.done.set()
        self.join(timeout=2 * self.poll)
