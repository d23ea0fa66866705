"""Ctrl-C / SIGTERM at the edges of a run: held back while results are finalised, and
kept away from worker processes while they start.
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator


class interrupt_once:
    """Ctrl-C and SIGTERM during a run: the first raises KeyboardInterrupt, later ones are held.

    The run's ``finally`` (closing the workers, writing run.json's final entry) must not be
    cut short. Deferring signals only once the ``finally`` is entered leaves a gap: an
    interrupt that lands after the last episode but before the deferral starts escaped it and
    left run.json "running". So the handler is installed for the whole run, and the body calls
    :meth:`hold` as its last step; from then on (and after the first interrupt) a signal is only
    recorded in ``interrupted``. Outside the main thread it does nothing.
    """

    def __init__(self) -> None:
        self.holding = False
        self.interrupted = False
        self._old: dict = {}

    def __enter__(self) -> "interrupt_once":
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        if self.holding:
            self.interrupted = True
            return
        self.holding = True  # what follows the first interrupt is the clean-up: not interrupted again
        raise KeyboardInterrupt

    def hold(self) -> None:
        self.holding = True

    def __exit__(self, exc_type, exc, tb) -> bool:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


class interrupts_deferred(interrupt_once):
    """Hold Ctrl-C and SIGTERM until the block ends, then raise one KeyboardInterrupt.

    Used around the few steps that must finish once started (the summary written after an
    interrupt): an interrupt then cannot leave half a report. If the block already raises,
    that exception wins; either way the interrupt is recorded (``interrupted``), and with
    ``reraise=False`` the caller decides what it means. Outside the main thread it does nothing.
    """

    def __init__(self, reraise: bool = True) -> None:
        super().__init__()
        self.holding = True
        self.reraise = reraise

    def __exit__(self, exc_type, exc, tb) -> bool:
        super().__exit__(exc_type, exc, tb)
        if self.interrupted and self.reraise and exc_type is None:
            raise KeyboardInterrupt
        return False


@contextmanager
def sigint_blocked() -> Iterator[None]:
    """Spawn worker processes inside this block: they start with Ctrl-C ignored.

    A Ctrl-C that reached a spawned worker while it was still importing (before its
    initializer ignores SIGINT) printed a KeyboardInterrupt traceback from every worker.
    An ignored signal stays ignored across ``fork``/``exec`` (a blocked one does not: the
    spawn code clears the mask), so SIGINT is ignored exactly while each worker is forked:
    ``multiprocessing``'s process launcher is wrapped for the duration of the block. The
    parent ignores Ctrl-C only for those few milliseconds, not while the workers import.
    """
    import multiprocessing.util as mp_util

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    launch = mp_util.spawnv_passfds

    def launch_ignoring_sigint(path, args, passfds):
        if threading.current_thread() is not threading.main_thread():
            return launch(path, args, passfds)
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            return launch(path, args, passfds)
        finally:
            signal.signal(signal.SIGINT, old)

    mp_util.spawnv_passfds = launch_ignoring_sigint
    try:
        yield
    finally:
        mp_util.spawnv_passfds = launch
