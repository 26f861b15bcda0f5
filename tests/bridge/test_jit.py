"""Compiled kernels keep their code on disk (and work where it cannot be kept), and their numpy helpers give numpy's bits."""

import importlib.util
import math
import sys
from fractions import Fraction

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numba.core import caching

from bridge import jit
from bridge.jit import clamp, fma, kernel, maximum, minimum, sign, wrap_pi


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


def _fresh_kernel(directory, name="kernels_here"):
    """The kernel `plus_one` of a module in `directory`, imported anew (a new process's view)."""
    sys.modules.pop(name, None)
    spec = importlib.util.spec_from_file_location(name, directory / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.plus_one


def test_a_cached_kernel_is_compiled_again_when_any_kernel_source_changes(tmp_path, monkeypatch):
    """numba alone would load a kernel cached before an inlined helper in another file was
    edited; the digest of the kernels' sources in the cache's stamp makes it compile again."""
    (tmp_path / "kernels_here.py").write_text("from bridge.jit import kernel\n\n\n@kernel\ndef plus_one(x):\n"
                                              "    return x + 1\n")
    first = _fresh_kernel(tmp_path)
    assert first(1) == 2 and sum(first._cache_misses.values()) == 1  # compiled, saved
    again = _fresh_kernel(tmp_path)
    assert again(1) == 2 and sum(again._cache_hits.values()) == 1  # loaded: nothing changed
    monkeypatch.setattr(jit, "kernel_sources_digest", lambda: "a helper was edited")
    stale = _fresh_kernel(tmp_path)
    assert stale(1) == 2 and sum(stale._cache_hits.values()) == 0 and sum(stale._cache_misses.values()) == 1


@kernel
def _elementwise(a, b):
    out = np.empty((4, len(a)))
    for k in range(len(a)):
        out[0, k], out[1, k] = maximum(a[k], b[k]), minimum(a[k], b[k])
        out[2, k], out[3, k] = sign(a[k]), clamp(a[k], -abs(b[k]), abs(b[k]))
    return out


_SPECIAL = st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf, 5e-324, -5e-324, 1.0, -1.0])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.one_of(_SPECIAL, st.floats()), st.one_of(_SPECIAL, st.floats())), min_size=1,
                max_size=40))
def test_compiled_minimum_maximum_sign_and_clamp_are_numpys_bit_for_bit(pairs):
    """Signed zeros and NaN included, against numpy's array loops (its SIMD paths): numba's own
    np.maximum, np.minimum and np.sign give -0.0 where numpy gives 0.0."""
    a, b = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    got = _elementwise(a, b)
    expected = (np.maximum(a, b), np.minimum(a, b), np.sign(a), np.minimum(np.maximum(a, -np.abs(b)), np.abs(b)))
    for row, want in zip(got, expected):
        assert row.tobytes() == want.tobytes()


@kernel
def _fused(a, b, c):
    return fma(a, b, c)


_FINITE = st.floats(min_value=-1e150, max_value=1e150, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(_FINITE, _FINITE, _FINITE)
def test_fma_rounds_the_exact_a_b_plus_c_once(a, b, c):
    exact = Fraction(a) * Fraction(b) + Fraction(c)
    assert _fused(a, b, c) == float(exact)  # float(Fraction) rounds to nearest, ties to even


@kernel
def _ratio(a, b):
    return a / b


def test_a_kernel_divides_by_zero_as_numpy_does():
    """numpy's error model: inf and NaN, as the arrays a kernel replaces gave, where numba's
    default would raise ZeroDivisionError (a hull whose top speed squares to 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        expected = np.array([1.0, -1.0, 0.0]) / np.zeros(3)
    got = [_ratio(a, 0.0) for a in (1.0, -1.0, 0.0)]
    assert got[:2] == expected[:2].tolist() and math.isnan(got[2]) and math.isnan(expected[2])


@kernel
def _wrapped(a):
    out = np.empty(len(a))
    for k in range(len(a)):
        out[k] = wrap_pi(a[k])
    return out


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(_SPECIAL, st.floats(-1e6, 1e6)), min_size=1, max_size=40))
def test_compiled_wrap_pi_is_the_hulls_bit_for_bit(angles):
    """The kernels' angle wrap against `autopilot_sim.hull.wrap_pi` over numpy's remainder."""
    from autopilot_sim.hull import wrap_pi as wrap_arrays
    a = np.array(angles)
    with np.errstate(invalid="ignore"):
        assert _wrapped(a).tobytes() == wrap_arrays(a).tobytes()
