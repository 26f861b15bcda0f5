"""Angle wrapping: the Python-float path and the numpy path give the same bits."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from autopilot_sim.hull import wrap_pi

angles = st.one_of(st.floats(-1e9, 1e9, allow_nan=False), st.sampled_from(
    [0.0, -0.0, math.pi, -math.pi, 2 * math.pi, -2 * math.pi, 3 * math.pi, 1e-300, -1e-300]))


@given(angles)
def test_a_float_wraps_to_the_bits_of_the_array_path(angle_rad):
    got = wrap_pi(angle_rad)
    assert type(got) is float
    want = wrap_pi(np.array([angle_rad]))[0]
    assert np.float64(got).tobytes() == want.tobytes()
    assert -math.pi <= got <= math.pi
    assert abs(math.remainder(got - angle_rad, 2 * math.pi)) < 1e-6 * max(1.0, abs(angle_rad))
