"""The tracker's kernels keep their compiled code on disk, and still work where it cannot be kept."""

import numpy as np
from numba.core import caching

from swarm_planner.tracking.jit import kernel


def _double(a):
    return 2 * a


def test_a_kernel_is_cached_on_disk_where_a_cache_can_be_written():
    compiled = kernel(_double)
    assert compiled(np.arange(3)).tolist() == [0, 2, 4]
    assert isinstance(compiled._cache, caching.FunctionCache)


def test_a_kernel_compiles_in_each_process_where_no_cache_can_be_written(monkeypatch):
    """A read-only install without a home directory: numba's cache=True would refuse to
    decorate (RuntimeError at import); the kernel compiles uncached instead."""
    monkeypatch.setattr(caching.CacheImpl, "_locator_classes", [])
    compiled = kernel(inline="always")(_double)
    assert compiled(np.arange(3)).tolist() == [0, 2, 4]
    assert isinstance(compiled._cache, caching.NullCache)
