"""Threads of nonrigid CPD: BLAS held to one thread, the E-step on a small pool of its own.

The E-step's stacked float32 products are small (256 x 5 by 5 x m, ...): OpenBLAS splits each
over its thread pool, whose start-up and spin-waiting make them 2-10 times slower, the more so
when other jobs hold a core (docs/notes.md#cpd-speed). ``single_threaded_blas`` sets every
loaded OpenBLAS (and MKL) to one thread and restores the previous count after.

Each library is found in /proc/self/maps (Linux; elsewhere a no-op) and driven through ctypes
under whichever of its names it exports: OpenBLAS >= 0.3.27's per-thread
openblas_set_num_threads_local, in a pthreads build in fact process-wide, or the process-wide
openblas_set_num_threads with its getter; numpy's and scipy's wheels export them plain or with
the scipy_ prefix and 64_ suffix of scipy-openblas, depending on the release. Hand-written:
threadpoolctl does this, but octreg depends on numpy, scipy and open3d only.

The E-step runs its batches of tiles on ``worker_pool``'s threads instead (numpy releases the
GIL in the products and exp): up to _THREADS, no more than the cores this process may run on.
Its workers block rather than spin, so a core held by another job costs only that core's
share; the partial sums are added in a fixed order, so the result does not depend on it.
"""

from __future__ import annotations

import ctypes
import functools
import os
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

# (setter, getter): a setter returning the previous count has no getter
_NAMES = tuple((f"{p}openblas_set_num_threads_local{s}", None)
               for p, s in (("", ""), ("scipy_", "64_"), ("scipy_", ""), ("", "64_"))) + \
    tuple((f"{p}openblas_set_num_threads{s}", f"{p}openblas_get_num_threads{s}")
          for p, s in (("", ""), ("scipy_", "64_"), ("scipy_", ""), ("", "64_"))) + \
    (("MKL_Set_Num_Threads_Local", None),)
_LIBRARIES = ("openblas", "libmkl_rt")   # substrings of the mapped paths
_THREADS = 2               # E-step worker threads at most (seed 000's machines: 2 cores)


@contextmanager
def single_threaded_blas():
    """Hold every loaded OpenBLAS / MKL to one thread inside the block (restored after)."""
    setters = [control[2] for control in blas_controls()]
    previous = [setter(1) for setter in setters]
    try:
        yield
    finally:
        for setter, n in zip(setters, previous):
            setter(n)


@contextmanager
def worker_pool(threads: int | None = None):
    """A ThreadPoolExecutor of ``threads`` (default: min(_THREADS, usable cores)) workers,
    each holding BLAS to one thread, for ``_cpd_estep.expectation``; None for one thread."""
    if threads is None:
        threads = min(_THREADS, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                      else os.cpu_count() or 1)
    if threads <= 1:
        yield None
        return
    setters = [control[2] for control in blas_controls()]
    with ThreadPoolExecutor(threads, initializer=lambda: [s(1) for s in setters]) as pool:
        yield pool


def blas_controls() -> tuple:
    """(library path, symbol, setter) for each BLAS mapped into this process that exports a
    thread-count setter; setter(n) sets n threads and returns the previous count."""
    return tuple(c for c in map(_control, mapped_libraries()) if c is not None)


def mapped_libraries(names: tuple[str, ...] = _LIBRARIES) -> tuple[str, ...]:
    """Shared libraries in /proc/self/maps whose paths hold one of ``names`` (sorted)."""
    try:
        with open("/proc/self/maps") as maps:
            fields = [line.split(maxsplit=5) for line in maps]
    except OSError:                                  # not Linux: leave BLAS alone
        return ()
    paths = {f[5].strip() for f in fields if len(f) == 6 and ".so" in f[5]}
    return tuple(sorted(p for p in paths if any(k in p.lower() for k in names)))


@functools.lru_cache(maxsize=None)
def _control(path: str):
    """(path, symbol, setter) for the first of _NAMES that the library exports, or None."""
    try:
        lib = ctypes.CDLL(path)
    except OSError:
        return None
    for name, getter_name in _NAMES:
        setter = getattr(lib, name, None)
        getter = getattr(lib, getter_name, None) if getter_name else None
        if setter is None or (getter_name and getter is None):
            continue
        setter.argtypes = [ctypes.c_int]
        if getter is None:                           # returns the previous count
            setter.restype = ctypes.c_int
            return path, name, setter
        getter.restype, setter.restype = ctypes.c_int, None
        return path, name, functools.partial(_swap, setter, getter)
    return None


def _swap(setter, getter, n: int) -> int:
    previous = getter()
    setter(n)
    return previous
