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


#: what a spawned worker runs before ``multiprocessing``'s own bootstrap: Ctrl-C is the
#: parent's to handle, and a worker whose parent went away while it was still starting
#: (the parent interrupted, its pipes and semaphores gone) exits quietly instead of printing
#: the unpickling traceback of a half-read start-up message
QUIET_START = ("import signal, sys, pickle; signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
               "try:\n    {prog}\n"
               "except (EOFError, OSError, pickle.UnpicklingError):\n    sys.exit(1)\n")


@contextmanager
def sigint_blocked() -> Iterator[None]:
    """Spawn worker processes inside this block: they ignore Ctrl-C from their first line
    and a start-up cut short by the parent's exit is silent (:data:`QUIET_START`).

    ``multiprocessing``'s process launcher is wrapped for the duration of the block; the
    parent's own Ctrl-C handling is untouched (a signal arriving while a worker is
    launched is not lost).
    """
    import multiprocessing.util as mp_util

    launch = mp_util.spawnv_passfds

    def launch_quietly(path, args, passfds):
        args = list(args)
        if "-c" in args:
            i = args.index("-c") + 1
            args[i] = QUIET_START.format(prog=args[i])
        return launch(path, args, passfds)

    mp_util.spawnv_passfds = launch_quietly
    try:
        yield
    finally:
        mp_util.spawnv_passfds = launch
