"""SIGINT/SIGTERM for processes whose main thread blocks inside zenoh (hosts, the world).

Python runs signal handlers only in the main thread between bytecodes, never while it blocks in
a zenoh channel's ``recv``. :func:`block` masks the signals in the calling thread (call it
before opening zenoh, so zenoh's threads inherit the mask); :class:`SignalWatch` then takes them
in a thread of its own and calls ``on_signal``.
"""
from __future__ import annotations

import signal
import threading
from typing import Callable

SIGNALS = {signal.SIGINT, signal.SIGTERM}


def block() -> None:
    """Mask SIGINT and SIGTERM in this thread and in the threads it starts from now on."""
    signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)


class SignalWatch(threading.Thread):
    """Waits for SIGINT/SIGTERM; calls ``on_signal()`` for each, and ``tick()`` every ``poll`` s."""

    def __init__(self, on_signal: Callable[[], None], tick: Callable[[], None] | None = None,
                 poll: float = 0.5) -> None:
        super().__init__(name="signal-watch", daemon=True)
        self.on_signal = on_signal
        self.on_tick = tick
        self.poll = poll
        self.done = threading.Event()

    def run(self) -> None:
        while not self.done.is_set():
            if signal.sigtimedwait(SIGNALS, self.poll) is not None:
                self.on_signal()
            if self.on_tick is not None:
                self.on_tick()

    def stop(self) -> None:
        self.done.set()
        self.join(timeout=2 * self.poll)
