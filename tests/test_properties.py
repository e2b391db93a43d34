"""Property-based checks (hypothesis): the phase symmetry and number parsing."""

import math

from hypothesis import given, settings, strategies as st

from vdbvp.audit import vds_oracle as oracle
from vdbvp.expressions import evaluate
from vdbvp.core.simulate import periodic_orbit
from vdbvp.systems import VDS

points = st.tuples(st.floats(0.05, 0.95), st.floats(0.0, 1.0), st.floats(0.0, 2 * math.pi))


@settings(max_examples=10, deadline=None)
@given(points)
def test_phase_shift_reverses_the_drift(p):
    """v̄(eps, alpha, phi + pi) = -v̄(eps, alpha, phi), and both agree with the closed form."""
    eps, alpha, phi = p
    a = periodic_orbit(VDS, dict(eps=eps, alpha=alpha, phi=phi)).output("mean_velocity")
    b = periodic_orbit(VDS, dict(eps=eps, alpha=alpha, phi=phi + math.pi)).output("mean_velocity")
    assert abs(a + b) < 1e-10
    assert abs(a - oracle.periodic_orbit(eps, alpha, phi)["mean_velocity"]) < 1e-10


@given(st.floats(allow_nan=False, allow_infinity=False, width=64))
def test_numbers_round_trip(x):
    assert evaluate(repr(x)) == x


@given(st.integers(1, 12), st.integers(1, 12))
def test_angle_expressions(k, m):
    assert evaluate(f"{k}*pi/{m}") == k * math.pi / m
