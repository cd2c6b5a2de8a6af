"""Shared fixtures of the octreg tests."""

import contextlib
import resource

import pytest

HEADROOM = 2 * 1024 ** 3        # [bytes] address space a test may add to the process's own


def _address_space() -> int:
    """Current virtual size of this process [bytes] (VmSize)."""
    with open("/proc/self/status") as f:
        kb = next(int(line.split()[1]) for line in f if line.startswith("VmSize:"))
    return kb * 1024


@contextlib.contextmanager
def capped_memory():
    """Cap the address space at its current size + 2 GiB (RLIMIT_AS; works with open3d): an
    allocation beyond raises MemoryError instead of the kernel killing the worker."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    limit = _address_space() + HEADROOM
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    try:
        yield limit
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


@pytest.fixture
def memory_cap():
    """The address space capped for one test (``capped_memory``)."""
    with capped_memory() as limit:
        yield limit


@pytest.fixture(scope="module")
def module_memory_cap():
    """The address space capped for a whole module (for hypothesis tests, whose examples share
    one function-scoped fixture)."""
    with capped_memory() as limit:
        yield limit
