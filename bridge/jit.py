"""Compiled kernels (the tracker's, the fleet's, MAVLink's): numba's `njit`, its machine code
cached on disk where a cache can be written.

numba keeps a kernel's code beside its source (`__pycache__`), or else in the user's cache
(`NUMBA_CACHE_DIR` overrides both), and every later process loads it at once. Where neither
can be written (a read-only install, no home directory), numba has no cache locator for the
kernel (its own `cache=True` would refuse to decorate at all); the kernel then compiles in
each process instead: slower to start, the same results.

numba tells a stale cache by its kernel's own source file alone, so a kernel would keep the
code of an inlined helper (`clamp` below, `_d2` in gating) edited in another file, or a
constant it baked in (the dialect's largest message id). Here a cached kernel also carries a
digest of the packages' sources and of the numpy and pymavlink versions, and any change
compiles them all afresh (`python -m usv_swarm.warm` does it ahead).

`fma` is the fused multiply-add (a b + c rounded once) that BLAS's matrix products chain
over the inner index: a kernel that sums its products that way reproduces numpy's `@` bit
for bit.
"""

from __future__ import annotations

import functools
import hashlib
import math
from collections.abc import Callable
from importlib import metadata
from pathlib import Path

from numba import njit, types
from numba.core import caching
from numba.extending import intrinsic


def kernel(fn: Callable | None = None, **options) -> Callable:
    """`@kernel` or `@kernel(inline="always", ...)`: `njit(**options)` with numpy's error
    model (a float division by zero gives inf or NaN, as the arrays did, where numba's
    default raises), its machine code cached on disk (against the digest of the kernels'
    sources) or, where there is nowhere to keep it, compiled in each process."""
    options.setdefault("error_model", "numpy")

    def compiled(f: Callable) -> Callable:
        dispatcher = njit(**options)(f)
        try:
            dispatcher._cache = _KernelCache(dispatcher.py_func)  # what enable_caching sets, with our locator
        except RuntimeError as e:
            if "cannot cache" not in str(e):
                raise
        return dispatcher
    return compiled if fn is None else compiled(fn)


@functools.cache
def kernel_sources_digest() -> str:
    """SHA-256 over every source file of the packages below the application (a kernel may
    inline a helper, or bake in a constant, of any of them) and the versions of numpy and
    pymavlink (dialect tables kernels read): what a cached kernel must have been compiled
    from. numba's own version is in its cache index already."""
    packages = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for dist in ("numpy", "pymavlink"):
        digest.update(f"{dist}=={metadata.version(dist)}".encode())
    for package in ("bridge", "autopilot_sim", "swarm_planner"):
        for path in sorted((packages / package).rglob("*.py")):
            digest.update(path.relative_to(packages).as_posix().encode())
            digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


class _StampedLocator:
    """numba's cache locator for a kernel, its source stamp (what the cache index must match)
    extended by `kernel_sources_digest`."""

    def __init__(self, locator) -> None:
        self._locator = locator

    def get_source_stamp(self):
        return self._locator.get_source_stamp(), kernel_sources_digest()

    def __getattr__(self, name: str):
        return getattr(self._locator, name)


class _KernelCacheImpl(caching.CompileResultCacheImpl):
    def __init__(self, py_func) -> None:
        super().__init__(py_func)
        self._locator = _StampedLocator(self._locator)


class _KernelCache(caching.FunctionCache):
    _impl_class = _KernelCacheImpl


@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c with one rounding (LLVM's llvm.fma: the CPU's instruction where it has one,
    exact in software where not), for float64 a, b, c inside a kernel."""
    return types.float64(types.float64, types.float64, types.float64), \
        lambda context, builder, signature, args: builder.fma(*args)


# numpy's elementwise minimum, maximum and sign, bit for bit inside a kernel (numba's own
# np.maximum, np.minimum and np.sign differ on signed zeros: np.sign(-0.0) is 0.0 in numpy,
# -0.0 in numba), so that a compiled loop gives the arrays' numbers exactly.

@kernel(inline="always")
def maximum(a, b):
    """np.maximum of two floats: NaN if either is, else `a` only where it is greater (of two
    zeros, `b`, as numpy's loops and x86's maxpd give)."""
    return a if a > b or a != a else b


@kernel(inline="always")
def minimum(a, b):
    """np.minimum of two floats: NaN if either is, else `a` only where it is smaller."""
    return a if a < b or a != a else b


@kernel(inline="always")
def clamp(x, lo, hi):
    """np.minimum(np.maximum(x, lo), hi): np.clip's values, NaN kept."""
    return minimum(maximum(x, lo), hi)


@kernel(inline="always")
def sign(x):
    """np.sign of a float: -1, 0 (positive, for either zero) or 1, NaN kept."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0 if x == 0.0 else x


@kernel(inline="always")
def wrap_pi(angle_rad):
    """An angle wrapped to [-pi, pi), as `autopilot_sim.hull.wrap_pi` wraps one (numba's float
    % is Python's: fmod and the same sign fix-up as numpy's remainder)."""
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi
