"""The compiled DOP853 stepper (vdbvp.core.rk) against closed forms and scipy's DOP853.

* the linear oscillator y'' = -y (with the quadrature of y^2) over 40 periods,
  and the exponential, growing and decaying: errors against the exact solutions
  at rtol 1e-10 and 1e-13, on the steps and on the dense output;
* the step-size control: the accepted steps, their count and their times, as
  scipy's DOP853 takes them on the same problems (Van der Pol, mu = 5, rejects
  steps), and a failure reported where the solution blows up;
* the dense output's interface (scalar and vector times, sub-step samples);
* discovery's classification of the VDS (discover.FAST options) against the
  closed-form oracle at one point of each orbit type E1..E6.
"""
import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import DOP853

from vdbvp.core.rk import TOO_SMALL, Dop853


def _field(name, n, rhs):
    z, p = ca.SX.sym("z", n), ca.SX.sym("p", 1)
    return ca.Function(name, [z, p], [ca.vertcat(*rhs(z, p))])


def _method(name, n, rhs):
    return Dop853(_field(name, n, rhs))


OSC_FIELD = _field("osc", 3, lambda z, p: [z[1], -z[0], z[0] ** 2])  # z = (sin, cos, int sin^2)
OSC = Dop853(OSC_FIELD)
EXP = _method("exp", 1, lambda z, p: [p[0] * z[0]])
VDP = _method("vdp", 2, lambda z, p: [z[1], p[0] * (1 - z[0] ** 2) * z[1] - z[0]])


def _osc_exact(t):
    return np.array([np.sin(t), np.cos(t), t / 2 - np.sin(2 * t) / 4])


def _run(method, z0, p, T, rtol, atol, max_step=np.inf):
    """Accepted steps up to T: (times, states, dense outputs)."""
    run = method.start(0.0, z0, p, rtol, atol, max_step)
    ts, zs, dense = [0.0], [np.array(z0, float)], []
    while run.t < T:
        assert run.step() is None
        ts.append(run.t)
        zs.append(run.z)
        dense.append(run.dense())
    return np.array(ts), np.array(zs), dense


def _scipy_times(fun, z0, T, rtol, atol, max_step=np.inf):
    s = DOP853(fun, 0.0, np.array(z0, float), np.inf, rtol=rtol, atol=atol, max_step=max_step)
    ts = [0.0]
    while s.t < T:
        s.step()
        ts.append(s.t)
    return np.array(ts)


@pytest.mark.parametrize("rtol, atol, tol", [(1e-10, 1e-12, 1e-9), (1e-13, 1e-14, 2e-11)])
def test_the_oscillator_over_forty_periods(rtol, atol, tol):
    T = 80 * math.pi
    ts, zs, dense = _run(OSC, [0.0, 1.0, 0.0], [0.0], T, rtol, atol, max_step=0.2)
    err = np.abs(zs - _osc_exact(ts).T)
    assert err[:, :2].max() < tol                       # y and y'
    assert err[:, 2].max() < tol * T                    # the quadrature, |q| ~ t / 2
    mid = np.array([d.t_old + 0.37 * d.h for d in dense])
    got = np.array([d(float(t)) for d, t in zip(dense, mid)])
    assert np.abs(got - _osc_exact(mid).T)[:, :2].max() < 10 * tol
    assert np.diff(ts).max() <= 0.2 * (1 + 1e-12)      # max_step holds (t + h rounds)


@pytest.mark.parametrize("lam", [1.0, -1.0])
@pytest.mark.parametrize("rtol, atol", [(1e-10, 1e-12), (1e-13, 1e-14)])
def test_the_exponential(lam, rtol, atol):
    ts, zs, dense = _run(EXP, [1.0], [lam], 10.0, rtol, atol)
    rel = np.abs(zs[:, 0] / np.exp(lam * ts) - 1)
    assert rel.max() < 200 * rtol * max(1.0, ts[-1])
    d = dense[len(dense) // 2]
    t = np.linspace(d.t_old, d.t, 7)
    assert np.abs(d(t)[0] / np.exp(lam * t) - 1).max() < 200 * rtol * ts[-1]


CASES = {
    "oscillator": (OSC, lambda t, y: np.array([y[1], -y[0], y[0] ** 2]), [0.0, 1.0, 0.0], [0.0],
                   20 * math.pi, 0.2),
    "exponential": (EXP, lambda t, y: 1.0 * y, [1.0], [1.0], 10.0, np.inf),
    "van der pol": (VDP, lambda t, y: np.array([y[1], 5 * (1 - y[0] ** 2) * y[1] - y[0]]),
                    [2.0, 0.0], [5.0], 20.0, np.inf),
}


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("rtol, atol", [(1e-10, 1e-12), (1e-13, 1e-14)])
def test_the_steps_are_scipys(case, rtol, atol):
    """Same initial step and control as scipy: the accepted-step count within 20 % (equal
    here), the first step the same, the step times close (the error estimates differ by
    rounding, which near rtol 1e-13 moves the steps by ~1e-7)."""
    method, fun, z0, p, T, max_step = CASES[case]
    ours = _run(method, z0, p, T, rtol, atol, max_step)[0]
    ref = _scipy_times(fun, z0, T, rtol, atol, max_step)
    assert abs(len(ours) - len(ref)) <= 0.2 * len(ref)
    assert ours[1] == pytest.approx(ref[1], rel=1e-12)
    n = min(len(ours), len(ref))
    assert np.abs(ours[:n] - ref[:n]).max() < 1e-5 * T


def test_van_der_pol_rejects_steps_and_is_still_accurate():
    """mu = 5 makes the controller reject steps; the state at the end agrees with
    scipy's DOP853 run at a much tighter tolerance."""
    method = _method("vdp_counted", 2, lambda z, p: [z[1], p[0] * (1 - z[0] ** 2) * z[1] - z[0]])
    calls, fast, evaluate = [], method.step, method.step.evaluate
    fast.evaluate = lambda: calls.append(float(fast.ins[2][0])) or evaluate()   # h of each try
    ts, zs, _ = _run(method, [2.0, 0.0], [5.0], 20.0, 1e-10, 1e-12)
    assert len(calls) > len(ts) - 1                      # some steps were rejected
    ref = DOP853(CASES["van der pol"][1], 0.0, np.array([2.0, 0.0]), np.inf, rtol=1e-13,
                 atol=1e-14)
    while ref.t < ts[-1]:
        ref.step()
    assert np.abs(zs[-1] - ref.dense_output()(ts[-1])).max() < 1e-6


def test_a_blow_up_fails_with_the_message_and_moves_nothing():
    """y' = y^2, y(0) = 1: y = 1 / (1 - t) has no solution past t = 1."""
    sq = _method("sq", 1, lambda z, p: [z[0] ** 2])
    run = sq.start(0.0, [1.0], [0.0], 1e-10, 1e-12, np.inf)
    for _ in range(10_000):
        t, z = run.t, run.z.copy()
        msg = run.step()
        if msg is not None:
            break
    assert msg == TOO_SMALL
    assert run.t == t and np.array_equal(run.z, z) and abs(t - 1.0) < 1e-6


def test_the_dense_output_interface():
    run = OSC.start(0.0, [0.0, 1.0, 0.0], [0.0], 1e-10, 1e-12, 0.2)
    run.step()
    run.step()
    d = run.dense()
    assert d(d.t_old).shape == (3,) and d(np.float64(d.t)).shape == (3,)
    assert d(np.array(d.t_old)).shape == (3,)
    assert d([d.t_old, d.t, d.t]).shape == (3, 3)
    assert np.allclose(d(d.t_old), d.z_old, rtol=0, atol=1e-15)
    assert np.allclose(d(d.t), run.z, rtol=0, atol=1e-15)
    ts, zs = d.samples(6)
    assert len(ts) == 6 and zs.shape == (6, 3)
    assert ts[-1] == run.t and np.array_equal(zs[-1], run.z)     # the step's end exactly
    assert np.allclose(ts, np.linspace(d.t_old, d.t, 7)[1:], rtol=0, atol=1e-15)
    assert np.allclose(zs, d(np.array(ts)).T, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="1-D"):
        d(np.zeros((2, 2)))


# one point of each orbit type (alpha = 0.456), from the grid of the speed measurement
TYPE_POINTS = [(0.1, 0.1), (0.1, 0.7), (6.1 / 7 + 0.1, 0.7), (2 * 6.1 / 7 + 0.1, 0.4),
               (3 * 6.1 / 7 + 0.1, 0.95), (6 * 6.1 / 7 + 0.1, 0.4)]


def test_discovery_classifies_as_the_oracle(vds):
    from vdbvp.app.discover import FAST, classify
    from vdbvp.audit import vds_oracle as oracle
    from vdbvp.core.simulate import periodic_orbit
    types = set()
    for phi, eps in TYPE_POINTS:
        ref = oracle.periodic_orbit(eps, 0.456, phi)
        assert classify(vds, {"alpha": 0.456, "phi": phi, "eps": eps}) == (ref["orbit_type"], "")
        o = periodic_orbit(vds, {"alpha": 0.456, "phi": phi, "eps": eps}, FAST)
        times = [s.t_start for s in o.segments[1:]]
        assert np.abs(np.array(times) - ref["switch_times"]).max() < 1e-8
        types.add(ref["orbit_type"])
    assert types == {"E1", "E2", "E3", "E4", "E5", "E6"}


def test_the_probe_gives_the_dense_output_and_the_events():
    """The probe's state at a fraction of the step is the interpolant's (up to the
    order of the sums), its events those of that state."""
    z, p = ca.SX.sym("z", 3), ca.SX.sym("p", 1)
    events = ca.Function("ev", [z, p], [ca.vertcat(z[0] - 0.5, z[1] * z[2])])
    method = Dop853(OSC_FIELD, events, 4)
    run = method.start(0.0, [0.0, 1.0, 0.0], [0.0], 1e-10, 1e-12, 0.3)
    run.step()
    run.step()
    d = run.dense()
    probe = method.probe(d, [0.0])
    for x in (0.0, 0.3, 0.77, 1.0):
        probe.ins[2][0] = x
        g, zx = (a.copy() for a in probe.evaluate())
        ref = d(d.t_old + x * d.h)
        assert np.allclose(zx, ref, rtol=0, atol=1e-15)
        assert np.allclose(g, [zx[0] - 0.5, zx[1] * zx[2]], rtol=0, atol=1e-15)
    probe.ins[2][0] = 0.0
    assert np.array_equal(probe.evaluate()[1], d.z_old)     # the step's start exactly


def _calm(v):
    inner = any(v[j] >= v[j - 1] and v[j] >= v[j + 1] for j in range(1, len(v) - 1))
    return float(max(v) < 0 and not inner)


def test_the_calm_flags_are_the_sub_step_test():
    """C: all m samples < 0 and no inner one at least both its neighbours, per event."""
    z, p = ca.SX.sym("z", 3), ca.SX.sym("p", 1)
    events = ca.Function("ev", [z, p], [ca.vertcat(z[0] - 0.9, -z[1] - 0.1, z[1] - 2)])
    method = Dop853(OSC_FIELD, events, 6)
    run = method.start(0.0, [0.0, 1.0, 0.0], [0.0], 1e-10, 1e-12, 0.5)
    seen = set()
    while run.t < 7:
        run.step()
        for e in range(3):
            v = run.g[6 * e:6 * (e + 1)]
            assert run.calm[e] == _calm(v)
            seen.add(run.calm[e])
    assert seen == {0.0, 1.0}
