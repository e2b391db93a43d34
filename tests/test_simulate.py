"""The event-driven simulator (vdbvp.core.simulate) against the closed-form oracle.

The oracle (vdbvp/audit/vds_oracle.py) solves every phase of the VDS in closed form and
shares no code with the package, so it is the reference here:

* random parameter points, a quota per orbit type E1..E6: modes, switching
  times, mean velocity and displacement over several periods;
* the signatures of the paper's points (Fig. 2 and Fig. 4), including the
  misprint of Fig. 4(e) (see docs/paper-discrepancies.md);
* the mirror symmetry (eps, alpha, phi) -> (eps, alpha, phi + pi),
  v(t) -> -v(t - pi), which swaps forward and backward slip;
* the tangential start of a slip leaving stick (v = 0 and dv/dt = 0);
* two points found by wider sweeps where the simulator is wrong (a stick exit
  shorter than max_step is missed; Newton runs away at small eps);
* hypothesis: random points against the oracle (30 here, 500 in the slow set);
* angles: a periodic parameter is reduced exactly modulo the true 2 pi (checked
  against decimal arithmetic with an independently computed pi), and refused
  where the float carries no angle;
* failures are prompt SimulationErrors naming the point (no fixed point, chattering).

Points on and next to the sliding bifurcation curves are in test_boundaries.py.

Simulated orbits are cached per parameter point, so each orbit is computed
once however many tests look at it.
"""
import decimal
import functools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vdbvp.audit import vds_oracle as oracle
from conftest import ALPHA, PAPER_POINTS, draw_by_type
from vdbvp.errors import ParameterError, SignatureError, SimulationError
from vdbvp.core.signature import check_signature
from vdbvp.core.simulate import periodic_orbit
from vdbvp.systems import VDS

TWO_PI = 2 * math.pi
VDS_PHI = next(v.domain for v in VDS.parameters if v.name == "phi")
TYPES = ("E1", "E2", "E3", "E4", "E5", "E6")
PER_TYPE = 12
SEED = 20180827            # the paper's publication date
# eps ranges that make each type likely (E1-E3 need strong friction, E6 weak)
EPS_RANGE = {"E1": (0.6, 0.98), "E2": (0.6, 0.98), "E3": (0.6, 0.98),
             "E4": (0.3, 0.9), "E5": (0.3, 0.9), "E6": (0.02, 0.45)}
TOL_TIME, TOL_MEAN, TOL_X, TOL_V0 = 1e-10, 1e-10, 1e-9, 1e-10

MIRROR_MODE = {"stick": "stick", "forward": "backward", "backward": "forward"}
MIRROR_TRIPLET = {"I1": "I2", "I2": "I1", "I3": "I4", "I4": "I3",
                  "I5": "I5", "I6": "I7", "I7": "I6"}
MIRROR_TYPE = {"E1": "E2", "E2": "E1", "E3": "E3", "E4": "E5", "E5": "E4", "E6": "E6"}
WRAP_TRIPLET = {"stick": "I5", "forward": "I6", "backward": "I7"}


# --------------------------------------------------------------------------
# the sample: drawn with a fixed seed, classified by the oracle
# --------------------------------------------------------------------------
SAMPLE = draw_by_type(SEED, PER_TYPE, EPS_RANGE, 5000)


@functools.lru_cache(maxsize=None)
def sim(eps, alpha, phi):
    return periodic_orbit(VDS, {"eps": eps, "alpha": alpha, "phi": phi})


@functools.lru_cache(maxsize=None)
def ref(eps, alpha, phi):
    return oracle.periodic_orbit(eps, alpha, phi)


def oracle_x(r, t, eps, alpha, phi):
    """Displacement x(t), x(0) = 0, for t >= 0, from the oracle's closed forms."""
    segs = r["segments"]
    v_start = [r["v0"]] + [0.0] * (len(segs) - 1)   # interior boundaries are at v = 0
    pieces = [(m, v, a, b) for (m, a, b), v in zip(segs, v_start)]
    per_period = sum(float(oracle.displacement(m, v, a, b, eps, alpha, phi))
                     for m, v, a, b in pieces)
    n, rem = divmod(float(t), TWO_PI)
    x = n * per_period
    for m, v, a, b in pieces:
        x += float(oracle.displacement(m, v, a, min(rem, b), eps, alpha, phi))
        if rem <= b:
            return x
    return x


def compare(eps, alpha, phi, r):
    """Differences simulator - oracle at one point; a list of problems if any."""
    orb = sim(eps, alpha, phi)
    where = f"(eps, alpha, phi) = ({eps!r}, {alpha!r}, {phi!r})"
    modes, ref_modes = [s.mode for s in orb.segments], [m for m, _, _ in r["segments"]]
    if modes != ref_modes:
        return None, [f"{where}: modes {modes} (signature {orb.signature}), oracle {ref_modes} "
                      f"at {[(m, round(a, 6), round(b, 6)) for m, a, b in r['segments']]}"]
    problems = []
    err = {"time": max([abs(a - b) for a, b in zip(orb.switch_times, r["switch_times"])],
                       default=0.0),
           "mean": abs(orb.output("mean_velocity") - r["mean_velocity"])}
    ts = np.array([0.37, 1.9, 4.4, TWO_PI + 1.1, TWO_PI + 5.0, 2 * TWO_PI + 0.2,
                   2 * TWO_PI + 3.3, 3 * TWO_PI - 0.01]
                  + [TWO_PI + s for s in r["switch_times"]])
    got = orb.displacement(ts)
    want = [oracle_x(r, t, eps, alpha, phi) for t in ts]
    err["x"] = float(np.max(np.abs(got - want)))
    if orb.orbit_type != r["orbit_type"]:
        problems.append(f"{where}: type {orb.orbit_type}, oracle {r['orbit_type']}")
    if err["time"] > TOL_TIME:
        problems.append(f"{where}: switch times {orb.switch_times}, oracle {r['switch_times']}")
    if err["mean"] > TOL_MEAN:
        problems.append(f"{where}: mean velocity {orb.output('mean_velocity')!r}, "
                        f"oracle {r['mean_velocity']!r}")
    if err["x"] > TOL_X:
        problems.append(f"{where}: displacement at {ts.tolist()}: {got.tolist()}, oracle {want}")
    return err, problems


# --------------------------------------------------------------------------
# random points against the oracle
# --------------------------------------------------------------------------
@pytest.mark.parametrize("orbit_type", TYPES)
def test_matches_oracle(orbit_type):
    """Modes, switch times (1e-10), mean velocity (1e-10), x(t) over 3 periods (1e-9)."""
    assert len(SAMPLE[orbit_type]) == PER_TYPE
    problems, worst = [], {"time": 0.0, "mean": 0.0, "x": 0.0}
    for eps, alpha, phi, r in SAMPLE[orbit_type]:
        err, probs = compare(eps, alpha, phi, r)
        problems += probs
        if err:
            worst = {k: max(worst[k], err[k]) for k in worst}
    assert not problems, (f"{len(problems)} problem(s) in {orbit_type} (max errors of the "
                          f"others {worst}):\n" + "\n".join(problems))


def test_no_zero_length_segments():
    """No orbit of the sample (nor of the paper's points) has an empty segment.

    A slip leaving stick starts on its own end event (v = 0); if the simulator
    accepted that as the end it would emit a zero-length slip.
    """
    points = [p[:3] for pts in SAMPLE.values() for p in pts]
    points += [(eps, ALPHA, phi) for eps, phi in PAPER_POINTS.values()]
    bad = [(p, s.mode, s.t_start, s.t_end) for p in points for s in sim(*p).segments
           if not s.duration > 1e-9]
    assert not bad, f"zero-length segments: {bad}"


def test_stick_free_velocity_at_zero():
    """E6 (no stick, found by Newton on the period map): v(0) = oracle v0 and v(2pi) = v(0)."""
    points = [p[:3] for p in SAMPLE["E6"]] + [(PAPER_POINTS["fig4f"][0], ALPHA,
                                               PAPER_POINTS["fig4f"][1])]
    for p in points:
        orb, r = sim(*p), ref(*p)
        assert orb.orbit_type == "E6"
        v_start = orb.segments[0].dense(0.0)[0]
        v_end = orb.segments[-1].dense(TWO_PI)[0]
        assert v_start == pytest.approx(r["v0"], abs=TOL_V0), p
        assert v_end == pytest.approx(r["v0"], abs=TOL_V0), p


def test_missed_short_stick_exit():
    """A stick phase whose h_b dips below 0 for less than the simulator's max_step.

    Found by a wider random sweep (seed 7). At this E3 point h_b < 0 only on
    about [4.7404, 4.8208] (width 0.08, depth -7.4e-4), which is shorter than
    SimOptions.max_step = 0.1: the oracle (and the eq. 12 dynamics) have a
    short backward slip 4.7404..4.8611, the simulator stays in stick because it
    only compares the sign of h_b at its step ends.
    """
    eps, alpha, phi = 0.9192641505201881, 0.11240574149257898, 3.7936555006541397
    r = ref(eps, alpha, phi)
    assert r["orbit_type"] == "E3"
    t = np.linspace(4.6, 4.9, 3001)        # independent of both: h_b really goes negative
    assert oracle.h_b(t, eps, alpha, phi).min() < -7e-4
    err, problems = compare(eps, alpha, phi, r)
    assert not problems, "\n".join(problems)


def test_stick_free_newton_small_eps():
    """An E6 point at small eps where Newton on the period map runs away.

    Found by a wider random sweep (seed 11). P(v) - v is monotone here with a
    single root v0 = -1.60033807720 (oracle), but after the 3 transient periods
    (v = -0.519) the undamped Newton step lands at v = -2.22, where the whole
    period is one backward slip, P' = 1 and the next step goes to ~1e8.
    """
    eps, alpha, phi = 0.023583479094089393, 0.8536464191577503, 4.505402538258825
    r = ref(eps, alpha, phi)
    assert r["orbit_type"] == "E6"
    try:
        orb = sim(eps, alpha, phi)
    except Exception as exc:       # noqa: BLE001 - report what the simulator says
        pytest.fail(f"expected the E6 orbit with v(0) = {r['v0']!r} (oracle), "
                    f"got {type(exc).__name__}: {exc}")
    assert orb.segments[0].dense(0.0)[0] == pytest.approx(r["v0"], abs=TOL_V0)
    err, problems = compare(eps, alpha, phi, r)
    assert not problems, "\n".join(problems)


# --------------------------------------------------------------------------
# the paper's points
# --------------------------------------------------------------------------
PAPER_SIGNATURES = {
    "fig2": ["I1", "I3", "I4", "I5"],
    "fig4a": ["I1", "I3", "I5"],
    "fig4b": ["I4", "I2", "I7"],
    "fig4c": ["I1", "I3", "I2", "I4", "I5"],
    "fig4d": ["I1", "I3", "I4", "I5"],
    "fig4e": ["I4", "I3", "I2", "I7"],      # printed {I4, I3, I1, I7}: see below
    "fig4f": ["I4", "I3", "I7"],
}
PAPER_TYPES = {"fig2": "E4", "fig4a": "E1", "fig4b": "E2", "fig4c": "E3", "fig4d": "E4",
               "fig4e": "E5", "fig4f": "E6"}


@pytest.mark.parametrize("name", list(PAPER_SIGNATURES))
def test_paper_signature(name):
    eps, phi = PAPER_POINTS[name]
    orb = sim(eps, ALPHA, phi)
    assert orb.signature == PAPER_SIGNATURES[name]
    assert orb.orbit_type == PAPER_TYPES[name]
    check_signature(VDS, orb.signature)
    err, problems = compare(eps, ALPHA, phi, ref(eps, ALPHA, phi))
    assert not problems, "\n".join(problems)


def test_fig4e_printed_signature_is_impossible():
    """Fig. 4(e) (eps = 0.6, alpha = 0.456, phi = 5pi/3, E5) is printed {I4, I3, I1, I7}.

    By eq. 18, I1 = (f_s, h_f, g_id) is a stick ended by h_f = 0, "transition
    to forward slip", so the next segment is a forward slip; I7 = (f_b, h_2pi,
    g_2pi) is a backward slip. I1 -> I7 cannot happen. The stick of this orbit
    ends where h_b = sin t + eps f_n = 0, i.e. with I2, and the system does
    {I4, I3, I2, I7}: backward slip, direct reversal into forward slip, stick,
    backward slip to the end of the period. That is checked here on the oracle
    alone (no package code), then on the simulator, and the printed signature
    is rejected by check_signature with the broken link named.
    """
    eps, phi = PAPER_POINTS["fig4e"]
    r = ref(eps, ALPHA, phi)
    assert r["orbit_type"] == "E5"
    assert [m for m, _, _ in r["segments"]] == ["backward", "forward", "stick", "backward"]
    (_, _, t_rev), _, (_, t_stick, t_exit), _ = r["segments"]
    # backward -> forward at v = 0 is a direct reversal: h_f > 0 there (eq. 12, third case)
    assert oracle.h_f(t_rev, eps, ALPHA, phi) > 0.1
    # the stick ends on h_b = 0 (down-crossing, towards backward slip), far from h_f = 0
    assert abs(oracle.h_b(t_exit, eps, ALPHA, phi)) < 1e-12
    assert oracle.h_b(t_exit + 1e-3, eps, ALPHA, phi) < 0
    assert oracle.h_f(t_exit, eps, ALPHA, phi) < -1.0
    assert oracle.h_f(np.linspace(t_stick, t_exit, 2001), eps, ALPHA, phi).max() < -0.5

    orb = sim(eps, ALPHA, phi)
    assert orb.signature == ["I4", "I3", "I2", "I7"]
    with pytest.raises(SignatureError, match=r"after segment 3: I1 .*h_f.*forward.*I7.*backward"):
        check_signature(VDS, ["I4", "I3", "I1", "I7"])


def test_tangential_start_fig2():
    """Fig. 2: the forward slip leaves stick at h_f = 0, i.e. v = 0 with dv/dt = 0.

    The slip starts on its own end event (v = 0), tangentially; it must run
    (about 3.2 time units), not end at once.
    """
    eps, phi = PAPER_POINTS["fig2"]
    orb = sim(eps, ALPHA, phi)
    fwd = next(s for s in orb.segments if s.mode == "forward")
    t0 = fwd.t_start
    assert fwd.dense(t0)[0] == pytest.approx(0.0, abs=1e-14)
    assert oracle.h_f(t0, eps, ALPHA, phi) == pytest.approx(0.0, abs=1e-12)   # dv/dt = 0
    assert fwd.duration > 1
    assert fwd.dense(t0 + 1e-2)[0] > 0
    r_fwd = next(q for q in ref(eps, ALPHA, phi)["segments"] if q[0] == "forward")
    assert fwd.t_end == pytest.approx(r_fwd[2], abs=TOL_TIME)


# --------------------------------------------------------------------------
# mirror symmetry phi -> phi + pi
# --------------------------------------------------------------------------
def mirrored_signature(orb):
    """Signature of the mirror orbit w(t) = -v(t - pi), read off on [0, 2pi].

    Physical events keep their order in time, shifted by pi (mod 2pi), with
    forward and backward swapped; the period now ends at old time pi (mod 2pi),
    in the mirror of the mode running there.
    """
    body = orb.segments[:-1]
    assert all(s.t_end < TWO_PI and s.triplet not in ("I5", "I6", "I7") for s in body)
    events = sorted(((s.t_end + math.pi) % TWO_PI, MIRROR_TRIPLET[s.triplet]) for s in body)
    at_pi = next(s for s in orb.segments if s.t_start <= math.pi < s.t_end)
    return ([name for _, name in events] + [WRAP_TRIPLET[MIRROR_MODE[at_pi.mode]]],
            [t for t, _ in events])


def _mirror_points():
    pts = [p[:3] for t in ("E1", "E2", "E3", "E4", "E5") for p in SAMPLE[t][:2]]
    return pts + [SAMPLE["E6"][0][:3]]


@pytest.mark.parametrize("point", _mirror_points(), ids=lambda p: "eps=%.3f,alpha=%.3f,phi=%.3f" % p)
def test_mirror_symmetry(point):
    eps, alpha, phi = point
    orb, mir = sim(eps, alpha, phi), sim(eps, alpha, (phi + math.pi) % TWO_PI)
    assert mir.output("mean_velocity") == pytest.approx(-orb.output("mean_velocity"), abs=1e-12)
    assert mir.orbit_type == MIRROR_TYPE[orb.orbit_type]
    signature, times = mirrored_signature(orb)
    assert mir.signature == signature
    np.testing.assert_allclose(mir.switch_times, times, rtol=0, atol=TOL_TIME)


def test_mirror_of_fig4d_is_fig4e():
    """E5 at phi = 5pi/3 is E4 at 2pi/3 = 5pi/3 - pi seen in the mirror."""
    eps, phi = PAPER_POINTS["fig4d"]
    assert PAPER_POINTS["fig4e"] == pytest.approx((eps, phi + math.pi))
    signature, times = mirrored_signature(sim(eps, ALPHA, phi))
    assert signature == ["I4", "I3", "I2", "I7"]
    eps_e, phi_e = PAPER_POINTS["fig4e"]
    mir = sim(eps_e, ALPHA, phi_e)
    assert mir.signature == signature
    np.testing.assert_allclose(mir.switch_times, times, rtol=0, atol=TOL_TIME)


# --------------------------------------------------------------------------
# hypothesis: random points against the oracle
# --------------------------------------------------------------------------
# eps from 0.01: below, the oracle's cost grows like 1/eps (its a-priori bound on a
# slip) and the fixed point of the period map gets ill-conditioned; see test_small_eps.
RANDOM_POINT = dict(eps=st.floats(0.01, 0.999), alpha=st.floats(0.0, 1.0),
                    phi=st.floats(0.0, TWO_PI, exclude_max=True))


def check_random_point(eps, alpha, phi):
    try:
        r = ref(eps, alpha, phi)
    except (RuntimeError, NotImplementedError) as exc:
        pytest.fail(f"the oracle fails at {(eps, alpha, phi)}: {exc}")
    _, problems = compare(eps, alpha, phi, r)
    assert not problems, "\n".join(problems)


@settings(max_examples=30, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(**RANDOM_POINT)
def test_random_points(eps, alpha, phi):
    """Orbit type, modes, switching times, mean velocity and x(t) at 30 points."""
    check_random_point(eps, alpha, phi)


@pytest.mark.slow
@settings(max_examples=500, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(**RANDOM_POINT)
def test_random_points_wide(eps, alpha, phi):
    """The same at 500 points."""
    check_random_point(eps, alpha, phi)


@pytest.mark.slow
@pytest.mark.parametrize("eps", [1e-3, 1e-4])
def test_small_eps(eps):
    """Weak friction: the period map contracts by ~1 - eps per period, so |P(x) - x|
    must be driven far below newton_tol for v(0) (and the mean) to be right."""
    for alpha, phi in [(0.5, 1.0), (0.9, 4.0)]:
        r, orb = ref(eps, alpha, phi), sim(eps, alpha, phi)
        assert orb.orbit_type == r["orbit_type"] == "E6"
        assert orb.output("mean_velocity") == pytest.approx(r["mean_velocity"], abs=1e-10)
        assert orb.segments[0].dense(0.0)[0] == pytest.approx(r["v0"], abs=TOL_V0)


# --------------------------------------------------------------------------
# angles: periodic parameters are reduced exactly modulo the true 2 pi
# --------------------------------------------------------------------------
def decimal_two_pi(digits=900):
    """2 pi by the Gauss-Legendre iteration in decimal arithmetic (independent of
    the package's Machin formula in integers)."""
    with decimal.localcontext() as ctx:
        ctx.prec = digits + 10
        D = decimal.Decimal
        a, b, t, p = D(1), D(1) / D(2).sqrt(), D(1) / 4, D(1)
        for _ in range(12):                    # digits double per iteration
            a, b, t, p = (a + b) / 2, (a * b).sqrt(), t - p * ((a - b) / 2) ** 2, 2 * p
        return (a + b) ** 2 / (2 * t)


def reduced(x: float) -> float:
    """float(x mod 2 pi), exact decimal arithmetic rounded once."""
    with decimal.localcontext() as ctx:
        ctx.prec = 1000
        tp = decimal_two_pi()
        r = decimal.Decimal(x) % tp
        return float(r + tp if r < 0 else r)


ANGLES = [0.0, 1e-300, -1e-300, 1.0, -7.5, 2 * math.pi / 3, TWO_PI, math.nextafter(TWO_PI, 0),
          2 * math.pi / 3 + 2 * math.pi * 10 ** 9, 123456.789, -1e12, 4e12, -4.4e12]


def test_decimal_two_pi_is_two_pi():
    assert float(decimal_two_pi()) == TWO_PI
    assert str(decimal_two_pi())[:32] == "6.283185307179586476925286766559"


@pytest.mark.parametrize("x", ANGLES)
def test_wrap_is_exact(x):
    got = VDS_PHI.wrap(x)
    assert 0.0 <= got < TWO_PI
    want = reduced(x)
    assert got == (0.0 if want >= TWO_PI else want), (x, got, want)


@pytest.mark.parametrize("x", [1e13, -1e13, 1e308, -1e308, math.inf, -math.inf, math.nan])
def test_wrap_refuses_meaningless_angles(x):
    with pytest.raises(ParameterError) as exc:
        VDS.parameter_vector({"eps": 0.6, "alpha": 0.456, "phi": x})
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("parameter phi")
    if math.isfinite(x):
        assert "too large to be meaningful" in msg


def test_parameter_vector_wraps():
    p = VDS.parameter_vector({"eps": 0.6, "alpha": 0.456, "phi": -1.0})
    assert p[0] == 0.6 and p[1] == 0.456 and p[2] == reduced(-1.0)


@pytest.mark.parametrize("turns", [1, -3, 10 ** 6, 10 ** 9])
def test_simulator_at_wrapped_angle(turns):
    """The orbit at phi + 2 pi k (as a float) is the oracle's at that float reduced exactly."""
    eps, phi = PAPER_POINTS["fig2"]
    x = phi + TWO_PI * turns
    orb = sim(eps, ALPHA, x)
    r = ref(eps, ALPHA, reduced(x))
    assert orb.params["phi"] == reduced(x)
    assert orb.orbit_type == r["orbit_type"] == "E4"
    assert orb.output("mean_velocity") == pytest.approx(r["mean_velocity"], abs=TOL_MEAN)


def test_cli_refuses_huge_angle(capsys):
    """`vdbvp orbit --phi 1e308` used to print E3 with mean velocity 1e-16."""
    from vdbvp.app.cli import main
    assert main(["orbit", "--eps", "0.6", "--alpha", "0.456", "--phi", "1e308"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "phi" in err and "too large to be meaningful" in err


# --------------------------------------------------------------------------
# every loop is bounded: failures are prompt SimulationErrors naming the point
# --------------------------------------------------------------------------
def _toy(name, rhs_of):
    """A one-state system with a forcing phase; rhs_of(x, t, a) gives the modes."""
    from vdbvp.core.model import HybridSystem, Interval, Periodic
    s = HybridSystem(name)
    x = s.state("x")
    t = s.state("t", Periodic(TWO_PI))
    a = s.parameter("a", Interval(0, 10))
    for mode, rhs in rhs_of(x, t, a).items():
        s.mode(mode, [rhs, 1])
    return s, x


def test_no_fixed_point_fails_promptly():
    """dx/dt = a: P(x) = x + 2 pi a has no fixed point."""
    import time
    s, _ = _toy("drift", lambda x, t, a: {"run": a})
    s.initial("run")
    t0 = time.perf_counter()
    with pytest.raises(SimulationError, match=r"no period-one orbit found at a = 0\.5: .*; try"):
        periodic_orbit(s, {"a": 0.5})
    assert time.perf_counter() - t0 < 10


def test_chattering_fails_promptly():
    """Two modes pushing across x = 0 towards each other: Zeno chattering at once."""
    import time
    s, x = _toy("chatter", lambda x, t, a: {"up": a, "down": -a})
    s.event("x", x)
    s.reset("id")
    s.transition("up", "x", +1, "id", "down")
    s.transition("down", "x", -1, "id", "up")
    s.initial("up")
    t0 = time.perf_counter()
    with pytest.raises(SimulationError, match=r"more than 1000 events in one period .*a = 1\.0"):
        periodic_orbit(s, {"a": 1.0})
    assert time.perf_counter() - t0 < 10


# --------------------------------------------------------------------------
# a run joining another: the rest of the period taken from it
# --------------------------------------------------------------------------
@pytest.mark.parametrize("orbit_type", ("E1", "E2", "E3", "E4", "E5"))
def test_a_run_that_joins_an_orbit_ends_where_the_full_run_ends(orbit_type):
    """run_period(join=...) stops integrating where the run enters a mode at the
    time and state of the reference run (after a stick both forget their past);
    its end state and quadratures are those of integrating the whole period, in
    fewer steps. The perturbations are isolation's, v0 +- 1e-6."""
    from vdbvp.core import rk
    from vdbvp.core.simulate import Simulator, _Reference
    steps = []
    step = rk.Integration.step

    def counted(self):
        steps[-1] += 1
        return step(self)
    for eps, alpha, phi, _ in SAMPLE[orbit_type][:4]:
        orb = sim(eps, alpha, phi)
        s = Simulator(VDS, {"eps": eps, "alpha": alpha, "phi": phi})
        last = orb.segments[-1]
        ref = _Reference(orb.segments, np.asarray(last.states(last.t_end))[:s.n], last.mode)
        y0 = np.array(orb.segments[0].states(0.0)[:s.n], float)
        for dv in (1e-6, -1e-6):
            y = y0 + [dv, 0.0]
            rk.Integration.step = counted
            try:
                steps.append(0)
                full = s.run_period(y)
                steps.append(0)
                joined = s.run_period(y, join=ref)
            finally:
                rk.Integration.step = step
            assert np.abs(joined[1] - full[1]).max() < 1e-12
            q_full, q_joined = (np.asarray(r[0][-1].dense(r[0][-1].t_end)) for r in (full, joined))
            assert np.abs(q_joined - q_full).max() < 1e-10          # states and quadratures
            assert [g.mode for g in joined[0]] == [g.mode for g in full[0]]
            assert steps[-1] < steps[-2]


@pytest.mark.parametrize("f, a, b", [(lambda x: math.sin(x) - 0.3, 0.0, 1.0),
                                     (lambda x: x ** 3 - 0.2, -0.5, 1.2),
                                     (lambda x: math.tanh(50 * (x - 0.61)), 0.1, 1.3),
                                     (lambda x: (x - 0.37) ** 5, -0.2, 0.9)])
def test_brent_finds_the_root_scipy_finds(f, a, b):
    """The simulator's own Brent (given the bracket's values) and scipy's brentq
    agree to their tolerance."""
    from scipy.optimize import brentq

    from vdbvp.core.simulate import _brent
    ref = brentq(f, a, b, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
    assert abs(_brent(f, a, b, f(a), f(b)) - ref) <= 2e-15 + 8 * np.finfo(float).eps * abs(ref)


def test_brent_reports_a_nan_event_and_a_stall_as_simulation_errors():
    """A NaN value inside the bracket, or no convergence, is a SimulationError (a
    labelled cell in discovery), not a bare RuntimeError."""
    from vdbvp.core.simulate import _brent
    from vdbvp.errors import SimulationError
    nan_inside = lambda x: float("nan") if 0.2 < x < 0.8 else x - 0.5    # noqa: E731
    with pytest.raises(SimulationError, match="NaN"):
        _brent(nan_inside, 0.0, 1.0, -0.5, 0.5)
    with pytest.raises(SimulationError, match="did not converge in 3 iterations"):
        _brent(lambda x: x ** 3 - 0.2, -0.5, 1.2, -0.325, 1.528, maxiter=3)
