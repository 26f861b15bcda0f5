"""The tracker's compiled kernels: numba's `njit`, its machine code cached on disk where a
cache can be written.

numba keeps a kernel's code beside its source (`__pycache__`), or else in the user's cache
(`NUMBA_CACHE_DIR` overrides both), and every later process loads it at once. Where neither
can be written (a read-only install, no home directory), numba's `cache=True` refuses to
decorate at all; a kernel then compiles in each process instead: slower to start, the same
results.

`fma` is the fused multiply-add (a b + c rounded once) that BLAS's matrix products chain
over the inner index: a kernel that sums its products that way reproduces numpy's `@` bit
for bit.
"""

from __future__ import annotations

from collections.abc import Callable

from numba import njit, types
from numba.extending import intrinsic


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


@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c with one rounding (LLVM's llvm.fma: the CPU's instruction where it has one,
    exact in software where not), for float64 a, b, c inside a kernel."""
    return types.float64(types.float64, types.float64, types.float64), \
        lambda context, builder, signature, args: builder.fma(*args)
