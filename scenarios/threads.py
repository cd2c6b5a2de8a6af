"""The threads of one worker process of a sweep: its share of the machine's cores.

A worker that leaves its native libraries at their defaults starts as many BLAS and OpenMP
threads as the machine has cores; N workers then run N times that many threads on the same
cores, and OpenBLAS's and OpenMP's spin-waiting threads slow every worker down. Ray sets
OMP_NUM_THREADS for its actors; the process pool does the same here: each worker keeps
``cores // workers`` threads (at least 1) for OpenBLAS / MKL (``octreg._cpd_blas``, whose
setters it reuses) and for OpenMP (libgomp, open3d's), and exports the same counts for any
library loaded later.
"""

from __future__ import annotations

import ctypes
import os

from octreg._cpd_blas import blas_controls, mapped_libraries

from .backends import cores

_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def share(workers: int) -> int:
    """Threads per worker when ``workers`` share the usable cores: at least 1."""
    return max(1, cores() // max(1, workers))


def limit_threads(threads: int) -> None:
    """Hold this process's BLAS and OpenMP to ``threads`` threads (and export the counts)."""
    for name in _ENV:
        os.environ[name] = str(threads)
    for _, _, setter in blas_controls():
        setter(threads)
    for path in mapped_libraries(("libgomp",)):
        try:
            ctypes.CDLL(path).omp_set_num_threads(ctypes.c_int(threads))
        except (OSError, AttributeError):
            continue
