"""Ctrl-C / SIGTERM at the edges of a run: held back while results are finalised, and
kept away from worker processes while they start.
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator


class interrupts_deferred:
    """Hold Ctrl-C and SIGTERM until the block ends, then raise one KeyboardInterrupt.

    Used around the few steps that must finish once started (run.json finalised, the
    summary written): an interrupt then cannot leave a run "running" or half a report.
    If the block already raises, that exception wins; either way the interrupt is recorded
    (``interrupted``), and with ``reraise=False`` the caller decides what it means. Outside the main thread it does nothing (signals go to the main one).
    """

    def __init__(self, reraise: bool = True) -> None:
        self.reraise = reraise
        self.interrupted = False
        self._old: dict = {}

    def __enter__(self) -> "interrupts_deferred":
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._hold)
        return self

    def _hold(self, signum, frame) -> None:
        self.interrupted = True

    def __exit__(self, exc_type, exc, tb) -> bool:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        if self.interrupted and self.reraise and exc_type is None:
            raise KeyboardInterrupt
        return False


@contextmanager
def sigint_blocked() -> Iterator[None]:
    """Block SIGINT in this thread while worker processes are spawned.

    A blocked signal stays blocked across ``fork``/``exec``, so a Ctrl-C that arrives while
    a spawned worker is still importing (before its initializer ignores SIGINT) does not
    print a KeyboardInterrupt traceback from every worker. The parent gets the pending
    Ctrl-C as soon as the block ends.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
