"""Capping a process's thread pools (torch/BLAS OpenMP and numba's ``parallel=True`` kernels).

Several processes on few cores (eval workers, or two commands side by side) each starting
one thread per core is oversubscription, and OpenMP teams that spin while they wait make
it far worse: two tdid workers on 2 cores ran 4 busy threads, because each worker's numba
frame renderer (``avskit_scenes``) kept a second thread spinning between frames.
"""
from __future__ import annotations

import os
import sys

#: thread-pool variables set (unless the user did) before the libraries start their pools
THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")


def limit_threads(threads: int) -> None:
    """Cap this process's pools at ``threads``, unless the user set the variables: through
    the environment for libraries not started yet, through numba's own call if it is."""
    for var in THREAD_ENV:
        os.environ.setdefault(var, str(threads))
    nb = sys.modules.get("numba")
    if nb is not None:
        try:
            nb.set_num_threads(max(1, min(int(os.environ["NUMBA_NUM_THREADS"]), nb.config.NUMBA_NUM_THREADS)))
        except (ValueError, AttributeError):
            pass
