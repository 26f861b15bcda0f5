"""The tracker's compiled kernels: numba's `njit`, its machine code cached on disk where a
cache can be written.

numba keeps a kernel's code beside its source (`__pycache__`), or else in the user's cache
(`NUMBA_CACHE_DIR` overrides both), and every later process loads it at once. Where neither
can be written (a read-only install, no home directory), numba's `cache=True` refuses to
decorate at all; a kernel then compiles in each process instead: slower to start, the same
results.
"""

from __future__ import annotations

from collections.abc import Callable

from numba import njit


def kernel(fn: Callable | None = None, **options) -> Callable:
    """`@kernel` or `@kernel(inline="always", ...)`: `njit(cache=True, ...)`, or without the
    cache where there is nowhere to keep one."""
    def compiled(f: Callable) -> Callable:
        try:
            return njit(cache=True, **options)(f)
        except RuntimeError as e:
            if "cannot cache" not in str(e):
                raise
            return njit(**options)(f)
    return compiled if fn is None else compiled(fn)
