"""The collocation BVP (vdbvp.core.bvp, vdbvp.core.collocation) against the closed-form oracle.

The oracle (tests/oracle.py) solves every phase of the VDS in closed form and
shares no code with the package, so it is the reference here:

* accuracy: 50 random (eps, alpha, phi) per orbit type E1..E6, each solved as
  the BVP of the oracle's signature from a guess built at a *nearby* point
  (so IPOPT has real work to do): switch times and mean velocity to 1e-10;
  a smaller set through ``solve_accurate`` checks its error estimate;
* convergence order 2*NCOL of the mesh-point values as NTST doubles;
* anchored and cyclic formulations of one orbit agree;
* stick segments are exactly v = 0;
* admissibility: continuing the Fig. 2 signature into the E3 region makes the
  forward -> backward guard negative where the oracle says it should;
* describe(), every bad input, solver failures and the CLI.

Defects found while writing this file, now fixed and kept as regressions:
the collocation coefficients C, D, B were taken from ``casadi.collocation_coeff``,
which loses 2-5 digits for NCOL >= 4, so the error floor was ~1e-11 and grew with
NTST (test_collocation_coefficients, test_rounding_floor_does_not_grow_with_ntst,
the E6 case of test_solve_accurate_error_estimate); and ``solve`` returned
solutions with negative durations (test_no_negative_durations_returned).
"""
import functools
import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import brentq

from vdbvp.audit import vds_oracle as oracle
from conftest import ALPHA, PAPER_POINTS, draw_by_type
from vdbvp.core.admissibility import admissibility
from vdbvp.core.bvp import SignatureProblem, discretize, solve_accurate
from vdbvp.core.collocation import Bisection, Collocation, Equidistribution, MeshAdapter, SegmentMesh
from vdbvp.errors import ParameterError, SignatureError, SolverError, VdbvpError
from vdbvp.core.simulate import periodic_orbit
from vdbvp.core.solvers import Result
from vdbvp.systems import VDS

TWO_PI = 2 * math.pi
TYPES = ("E1", "E2", "E3", "E4", "E5", "E6")
PER_TYPE = 50              # random points per orbit type (accuracy test)
PER_TYPE_ACCURATE = 5      # of which this many also go through solve_accurate
SEED = 20180812            # the paper's acceptance date
EPS_RANGE = {"E1": (0.6, 0.98), "E2": (0.6, 0.98), "E3": (0.6, 0.98),
             "E4": (0.3, 0.9), "E5": (0.3, 0.9), "E6": (0.02, 0.45)}
NEARBY = 1e-3              # eps and phi offset of the point the guess is built at
TOL = 1e-10                # switch times and mean velocity vs the oracle
PAPER_TYPE = {"fig4a": "E1", "fig4b": "E2", "fig4c": "E3", "fig2": "E4", "fig4e": "E5",
              "fig4f": "E6"}
WRAP = {"stick": "I5", "forward": "I6", "backward": "I7"}


# --------------------------------------------------------------------------
# oracle orbits as signatures, pieces and BVP guesses
# --------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def ref(eps, alpha, phi):
    return oracle.periodic_orbit(eps, alpha, phi)


def oracle_pieces(r):
    """The oracle's segments as (triplet, mode, t0, t1, v at t0), anchored at t = 0."""
    segs = r["segments"]
    out = []
    for k, (mode, a, b) in enumerate(segs):
        if k == len(segs) - 1:
            trip = WRAP[mode]
        elif mode == "stick":
            trip = "I1" if segs[k + 1][0] == "forward" else "I2"
        else:
            trip = "I3" if mode == "forward" else "I4"
        out.append((trip, mode, a, b, r["v0"] if k == 0 else 0.0))
    return out


def oracle_signature(r):
    return [q[0] for q in oracle_pieces(r)]


def cyclic_pieces(r):
    """Physical pieces over one period: the wrap piece merged into the first one."""
    pcs = oracle_pieces(r)
    *rest, last = pcs
    first = rest[0]
    assert first[1] == last[1], "the wrap piece continues the first piece's mode"
    rest[0] = (first[0], first[1], last[2] - TWO_PI, first[3], last[4])
    return rest


def rotated(pcs, signature):
    names = [q[0] for q in pcs]
    for k in range(len(names)):
        if names[k:] + names[:k] == list(signature):
            return pcs[k:] + [(a, m, t0 + TWO_PI, t1 + TWO_PI, v)
                              for a, m, t0, t1, v in pcs[:k]]
    raise AssertionError(f"{signature} is not a rotation of the oracle's {names}")


def oracle_guess(bvp, r, params):
    """Unknown vector of ``bvp`` from the oracle orbit ``r`` computed at ``params``.

    State (v, t): v from the closed-form velocity, t linear; durations from the
    oracle. Anchored problems take the oracle's pieces, cyclic ones the rotation
    of the merged pieces that matches their signature.
    """
    sig = bvp.problem.signature
    if bvp.problem.formulation == "anchored":
        pcs = oracle_pieces(r)
        assert [q[0] for q in pcs] == sig
    else:
        pcs = rotated(cyclic_pieces(r), sig)
    w = np.zeros(bvp.nw)
    for i, ((_, mode, a, b, v0), mesh) in enumerate(zip(pcs, bvp.meshes)):
        o = bvp.offsets[i]
        w[o: o + mesh.nvar] = mesh.pack(
            lambda tau: [oracle.velocity(mode, v0, a, a + tau * (b - a), *params),
                         a + tau * (b - a)])
        w[o + mesh.nvar] = b - a
    return w


def nearby(eps, alpha, phi, signature):
    """(params, oracle orbit) at a point ~1e-3 away with the same signature, or None."""
    for de, dp in [(1, 1), (-1, -1), (1, -1), (-1, 1)]:
        q = (eps + de * NEARBY, alpha, phi + dp * NEARBY)
        rq = ref(*q)
        if oracle_signature(rq) == list(signature):
            return q, rq
    return None


def honest_guess(bvp, eps, alpha, phi, seed=0):
    """A guess that is not the answer: the oracle orbit at a nearby point with the
    same signature, or (if there is none) the exact one with relative noise 1e-4."""
    near = nearby(eps, alpha, phi, oracle_signature(ref(eps, alpha, phi)))
    if near is not None:
        return oracle_guess(bvp, near[1], near[0])
    w = oracle_guess(bvp, ref(eps, alpha, phi), (eps, alpha, phi))
    return w * (1 + 1e-4 * np.random.default_rng(seed).standard_normal(w.size))


def residual(bvp, w, params):
    return float(np.abs(np.asarray(bvp.F(w, bvp.parameter_values(params)))).max())


def orbit_errors(orbit, r):
    """(max switch-time error, mean-velocity error, v(0) error) of an Orbit vs the oracle."""
    assert len(orbit.switch_times) == len(r["switch_times"])
    et = max((abs(a - b) for a, b in zip(orbit.switch_times, r["switch_times"])), default=0.0)
    return (et, abs(orbit.output("mean_velocity") - r["mean_velocity"]),
            abs(orbit.segments[0].dense(0.0)[0] - r["v0"]))


def segment_errors(sol, r, params):
    """Per segment: max error of duration, end state (v, t) and integral of v vs the oracle
    (the quantities ``compare``/``error_estimate`` measure). Anchored solutions only."""
    bvp, out = sol.bvp, []
    quad = bvp._quad["x"]
    for i, ((_, mode, a, b, v0), mesh) in enumerate(zip(oracle_pieces(r), bvp.meshes)):
        ws, T = bvp.segment_unknowns(sol.w, i)
        ws = np.asarray(ws, float)
        v_end, t_end = mesh.end(ws)
        x = float(mesh.integral(ws, T, sol.p, quad))
        out.append(max(abs(float(T) - (b - a)),
                       abs(v_end - float(oracle.velocity(mode, v0, a, b, *params))),
                       abs(t_end - b),
                       abs(x - float(oracle.displacement(mode, v0, a, b, *params)))))
    return np.array(out)


# --------------------------------------------------------------------------
# the sample: drawn with a fixed seed, classified by the oracle
# --------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def sample():
    """PER_TYPE points (eps, alpha, phi) of each orbit type, classified by the oracle."""
    drawn = draw_by_type(SEED, PER_TYPE, {t: EPS_RANGE[t] for t in TYPES}, 20000)
    return {t: [pt[:3] for pt in pts] for t, pts in drawn.items()}


@functools.lru_cache(maxsize=None)
def default_bvp(signature: tuple, settings: Collocation = Collocation()):
    """One DiscreteBVP per signature (and settings), reused for every point."""
    return discretize(SignatureProblem(VDS, list(signature)), settings)


def paper_point(name):
    eps, phi = PAPER_POINTS[name]
    return (eps, ALPHA, phi)


# --------------------------------------------------------------------------
# accuracy against the closed form
# --------------------------------------------------------------------------
@pytest.mark.parametrize("otype", TYPES)
def test_accuracy_vs_oracle(otype):
    """50 random points: warm bvp.solve on the default mesh from a nearby guess."""
    problems = []
    for eps, alpha, phi in sample()[otype]:
        r = ref(eps, alpha, phi)
        sig = oracle_signature(r)
        bvp = default_bvp(tuple(sig))
        w0 = honest_guess(bvp, eps, alpha, phi)
        r0 = residual(bvp, w0, (eps, alpha, phi))
        assert r0 > 1e-6, f"guess at {(eps, alpha, phi)} is already the answer ({r0:.1e})"
        sol = bvp.solve((eps, alpha, phi), w0)
        assert sol.stats["iterations"] > 0 and sol.stats["result"] == "SUCCESS"
        orbit = sol.to_orbit()
        assert orbit.signature == sig and orbit.orbit_type == otype
        et, em, ev = orbit_errors(orbit, r)
        em_quad = abs(sol.integral() / TWO_PI - r["mean_velocity"])
        if max(et, em, em_quad, ev) > TOL:
            problems.append(f"(eps, alpha, phi) = {(eps, alpha, phi)} {sig}: switch times "
                            f"{et:.2e}, mean velocity {em:.2e} (Gauss {em_quad:.2e}), "
                            f"v(0) {ev:.2e}")
    assert not problems, "\n".join(problems)


def _accurate_case(otype):
    return pytest.param(otype)


@pytest.mark.parametrize("otype", [_accurate_case(t) for t in TYPES])
def test_solve_accurate_error_estimate(otype):
    """solve_accurate: error vs the oracle <= 1e-10, and its own estimate honest."""
    settings = Collocation()
    for eps, alpha, phi in sample()[otype][:PER_TYPE_ACCURATE]:
        p = (eps, alpha, phi)
        r = ref(*p)
        problem = SignatureProblem(VDS, oracle_signature(r))
        w0 = honest_guess(default_bvp(tuple(problem.signature)), *p)
        assert residual(default_bvp(tuple(problem.signature)), w0, p) > 1e-6
        sol = solve_accurate(problem, p, w0, settings)
        est = np.array(sol.stats["error_estimate"])
        true = segment_errors(sol, r, p)
        assert len(est) == len(problem.signature) and sol.stats["ncol"] == settings.ncol
        assert est.max() <= settings.tol
        assert est.max() >= true.max() / 10, (p, est, true)
        et, em, _ = orbit_errors(sol.to_orbit(), r)
        assert et <= TOL and em <= TOL, (p, et, em)


# --------------------------------------------------------------------------
# convergence order 2*NCOL
# --------------------------------------------------------------------------
CONV_POINTS = ("fig4a", "fig4c", "fig2", "fig4f")          # E1, E3, E4, E6
CONV_NTST = {2: [2, 4, 8, 16, 32, 64], 3: [2, 4, 8, 16, 32], 4: [2, 4, 8, 16]}
# Fit only errors above this: the rounding floor is ~1e-12 with CasADi's coefficients
# and grows with NTST (see test_rounding_floor_does_not_grow_with_ntst), not 1e-13.
FIT_FLOOR = 1e-11


def discretization_error(params, ntst, ncol):
    """Max over segments of the duration / end-state / integral errors vs the oracle
    (uniform mesh, no adaptation), from a guess at a nearby point."""
    r = ref(*params)
    settings = Collocation(ntst=ntst, ncol=ncol, adapt=False, max_ntst=max(ntst, 96))
    bvp = discretize(SignatureProblem(VDS, oracle_signature(r)), settings)
    sol = bvp.solve(params, honest_guess(bvp, *params))
    return float(segment_errors(sol, r, params).max())


def fitted_order(ntst, errs, floor=FIT_FLOOR):
    """Least-squares slope of -log(err) vs log(NTST) over the errors before the first
    one below ``floor`` (beyond it the error stops falling, and later even grows)."""
    ntst, errs = np.asarray(ntst, float), np.asarray(errs, float)
    keep = np.cumprod(errs >= floor).astype(bool)
    assert keep.sum() >= 2, f"fewer than two errors above {floor:g}: {errs}"
    return -np.polyfit(np.log(ntst[keep]), np.log(errs[keep]), 1)[0]


@pytest.mark.parametrize("ncol", sorted(CONV_NTST))
@pytest.mark.parametrize("point", CONV_POINTS)
def test_convergence_order(point, ncol):
    p = paper_point(point)
    errs = [discretization_error(p, n, ncol) for n in CONV_NTST[ncol]]
    order = fitted_order(CONV_NTST[ncol], errs)
    assert abs(order - 2 * ncol) <= 0.7, (order, errs)


def test_rounding_floor_does_not_grow_with_ntst():
    p = paper_point("fig4c")
    errs = [discretization_error(p, n, 5) for n in (6, 48)]
    assert max(errs) <= 1e-12, errs


def _exact_coefficients(d):
    """Gauss-Legendre collocation coefficients in long double, independent of CasADi:
    nodes c = (0, tau_1..tau_d); C[r, j] = l_r'(tau_j), D[r] = l_r(1), B[j] = int_0^1 l_j
    (= half the Gauss weight)."""
    ld = np.longdouble
    x = np.polynomial.legendre.leggauss(d)[0].astype(ld)

    def legendre(x):
        p0, p1 = np.ones_like(x), x.copy()
        for k in range(2, d + 1):
            p0, p1 = p1, ((2 * k - 1) * x * p1 - (k - 1) * p0) / k
        return p1, d * (x * p1 - p0) / (x * x - 1)
    for _ in range(4):
        p, dp = legendre(x)
        x = x - p / dp
    p, dp = legendre(x)
    tau = (x + 1) / 2
    c = np.concatenate([[ld(0)], tau])
    n = d + 1

    def basis(r, s, skip=()):
        return np.prod([(s - c[k]) / (c[r] - c[k]) for k in range(n) if k != r and k not in skip])

    def dbasis(r, s):
        return sum(basis(r, s, (m,)) / (c[r] - c[m]) for m in range(n) if m != r)
    C = np.array([[dbasis(r, t) for t in tau] for r in range(n)])
    D = np.array([basis(r, ld(1)) for r in range(n)])
    B = 1 / ((1 - x * x) * dp * dp)
    return tau, C, D, B


def _coeff_case(d):
    return pytest.param(d)


@pytest.mark.parametrize("ncol", [_coeff_case(d) for d in range(2, 8)])
def test_collocation_coefficients(ncol):
    """SegmentMesh's coefficients vs a long-double computation, to a few ulp."""
    m = SegmentMesh.uniform(2, 4, ncol)
    tau, C, D, B = _exact_coefficients(ncol)
    assert np.abs(m.tau - tau).max() <= 1e-15          # the points are fine (<= 6e-16)
    for name, got, want in [("C", m.C, C), ("D", m.D, D), ("B", m.B, B)]:
        scale = float(np.abs(want).max())
        err = float(np.abs(got - want).max())
        assert err <= 8 * np.finfo(float).eps * scale, f"{name}: error {err:.2e}"


# --------------------------------------------------------------------------
# anchored vs cyclic formulations
# --------------------------------------------------------------------------
CYCLIC = {
    "fig4a": [["I1", "I3"], ["I3", "I1"]],                                        # E1
    "fig4b": [["I4", "I2"], ["I2", "I4"]],                                        # E2
    "fig4c": [["I1", "I3", "I2", "I4"], ["I3", "I2", "I4", "I1"], ["I2", "I4", "I1", "I3"],
              ["I4", "I1", "I3", "I2"]],                                          # E3
    "fig2": [["I1", "I3", "I4"], ["I3", "I4", "I1"], ["I4", "I1", "I3"]],         # E4
    "fig4e": [["I4", "I3", "I2"], ["I3", "I2", "I4"], ["I2", "I4", "I3"]],        # E5
    "fig4f": [["I3", "I4"], ["I4", "I3"]],                                        # E6
}
# The default mesh agrees to 2.1e-11 only (e.g. fig4c {I2,I4,I1,I3}), through the same
# coefficient floor; NCOL = 3 (accurate coefficients) on 32 intervals agrees to 1e-11.
FORMULATION_SETTINGS = {"default": (Collocation(), 5e-11),
                        "ncol3-ntst32": (Collocation(ntst=32, ncol=3), 1e-11)}


@functools.lru_cache(maxsize=None)
def sim(eps, alpha, phi):
    return periodic_orbit(VDS, {"eps": eps, "alpha": alpha, "phi": phi})


@pytest.mark.parametrize("settings_name", sorted(FORMULATION_SETTINGS))
@pytest.mark.parametrize("point", sorted(CYCLIC))
def test_anchored_vs_cyclic(point, settings_name):
    settings, tol = FORMULATION_SETTINGS[settings_name]
    p = paper_point(point)
    r = ref(*p)
    sig = oracle_signature(r)
    q, rq = nearby(*p, sig)
    anchored_bvp = discretize(SignatureProblem(VDS, sig), settings)
    ref_orbit = anchored_bvp.solve(p, oracle_guess(anchored_bvp, rq, q)).to_orbit()
    assert ref_orbit.info["formulation"] == "anchored"
    for cyc in CYCLIC[point]:
        problem = SignatureProblem(VDS, cyc)
        assert problem.formulation == "cyclic" and problem.n_wraps == 0
        bvp = discretize(problem, settings)
        # two independent guesses: the oracle at the nearby point, and the simulator there
        sols = [bvp.solve(p, oracle_guess(bvp, rq, q)),
                bvp.solve(p, bvp.guess_from_orbit(sim(*q)))]
        for sol in sols:
            assert sol.stats["iterations"] > 0
            assert abs(sol.durations.sum() - TWO_PI) <= tol      # 7.8e-12 on the default mesh
            orbit = sol.to_orbit()
            assert orbit.signature == sig, (cyc, orbit.signature)
            assert orbit.orbit_type == PAPER_TYPE[point]
            assert orbit.info["formulation"] == "cyclic"
            d_t = max(abs(a - b) for a, b in zip(orbit.switch_times, ref_orbit.switch_times))
            d_m = abs(orbit.output("mean_velocity") - ref_orbit.output("mean_velocity"))
            assert d_t <= tol and d_m <= tol, (cyc, d_t, d_m)
            et, em, ev = orbit_errors(orbit, r)
            assert max(et, em) <= TOL, (cyc, et, em)
            # where t = 0 falls inside a slip, v(0) of the anchored orbit is the collocation
            # polynomial between mesh points, accurate to stage order NCOL + 1 only (up to
            # 4e-8 here), not a superconvergent mesh value
            assert ev <= 1e-7, (cyc, ev)
        assert np.abs(sols[0].w - sols[1].w).max() <= 1e-9       # the same solution


# --------------------------------------------------------------------------
# trivial stick segments
# --------------------------------------------------------------------------
@pytest.mark.parametrize("point", ["fig4a", "fig4c"])
def test_stick_segments_are_exactly_at_rest(point):
    """E1 {I1, I3, I5} and E3 {I1, I3, I2, I4, I5}: v = 0 at every node of a stick, and
    the phase t runs linearly from the segment start."""
    p = paper_point(point)
    r = ref(*p)
    bvp = default_bvp(tuple(oracle_signature(r)))
    sol = bvp.solve(p, honest_guess(bvp, *p))
    sticks = [i for i, t in enumerate(bvp.problem.triplets) if t.mode == "stick"]
    assert len(sticks) == {"fig4a": 2, "fig4c": 3}[point]
    for i in sticks:
        tau, y = sol.segment_states(i)
        assert len(tau) == bvp.settings.ntst * (bvp.settings.ncol + 1) + 1
        assert np.abs(y[:, 0]).max() <= 1e-14, (i, np.abs(y[:, 0]).max())
        # t' = T exactly, but t deviates from linear by 4e-12: CasADi's inexact C (see
        # test_collocation_coefficients) does not differentiate a line exactly
        assert np.abs(y[:, 1] - (y[0, 1] + tau * sol.durations[i])).max() <= 1e-10
    for i, t in enumerate(bvp.problem.triplets):     # slips are not at rest
        if t.mode != "stick":
            assert np.abs(sol.segment_states(i)[1][:, 0]).max() > 0.01


# --------------------------------------------------------------------------
# admissibility
# --------------------------------------------------------------------------
FIG2 = ["I1", "I3", "I4", "I5"]
CONT_EPS = np.round(np.arange(0.60, 0.8001, 0.01), 10)


def forward_guard_oracle(eps, alpha=ALPHA, phi=2 * math.pi / 3):
    """-h_b(t*) at the end t* of the oracle orbit's (only) forward slip, and its type.

    The forward slip starts at the stick exit h_f = 0 in both E4 and E3, so t* is
    the same function of eps on either side of the crossing-sliding point.
    """
    r = ref(eps, alpha, phi)
    fwd = [s for s in r["segments"] if s[0] == "forward"]
    assert len(fwd) == 1, r["segments"]
    return -float(oracle.h_b(fwd[0][2], eps, alpha, phi)), r["orbit_type"]


@functools.lru_cache(maxsize=None)
def fig2_continuation():
    """Continue {I1, I3, I4, I5} from Fig. 2 (eps 0.6) to the E3 point (eps 0.8)."""
    bvp = default_bvp(tuple(FIG2))
    p0 = (0.6, ALPHA, 2 * math.pi / 3)
    sol = bvp.solve(p0, honest_guess(bvp, *p0))
    out = []
    for eps in CONT_EPS:
        sol = bvp.solve((float(eps), ALPHA, 2 * math.pi / 3), sol)
        out.append((float(eps), sol, admissibility(sol.to_orbit())))
    return out


def _guard2(adm):
    (m,) = [m for m in adm.margins if m.segment == 2 and m.condition.startswith("guard")]
    return m


def test_continuation_into_e3_is_flagged():
    steps = fig2_continuation()
    _, _, first = steps[0]
    _, last_sol, last = steps[-1]
    assert first.ok and first.worst.value > 0
    assert last_sol.to_orbit().signature == FIG2       # still the E4 signature ...
    assert not last.ok                                 # ... but no longer a true orbit
    w = last.worst
    assert (w.segment, w.triplet, w.condition) == (2, "I3", "guard: forward -> backward")
    assert w.value < 0
    assert ref(0.8, ALPHA, 2 * math.pi / 3)["orbit_type"] == "E3"


def test_guard_margin_vs_oracle():
    """The guard margin is -h_b(t*): per step vs the oracle, and its zero."""
    steps = fig2_continuation()
    eps = np.array([e for e, _, _ in steps])
    margin = np.array([_guard2(a).value for _, _, a in steps])
    n_e4 = 0
    for e, _, adm in steps:
        g = _guard2(adm)
        assert g.condition == "guard: forward -> backward" and g.triplet == "I3"
        want, otype = forward_guard_oracle(e)
        if otype == "E4":                                  # the oracle's orbit is this one
            n_e4 += 1
            assert abs(g.value - want) <= 1e-9, (e, g.value, want)
            assert adm.ok
    assert n_e4 >= 10
    # exactly one sign change, between eps 0.7 and 0.75
    k = np.flatnonzero(np.diff(np.sign(margin)))
    assert len(k) == 1 and margin[k[0]] > 0 > margin[k[0] + 1]
    e0, e1 = eps[k[0]], eps[k[0] + 1]
    assert 0.7 <= e0 and e1 <= 0.75
    zero_pkg = e0 - margin[k[0]] * (e1 - e0) / (margin[k[0] + 1] - margin[k[0]])
    zero_oracle = brentq(lambda e: forward_guard_oracle(e)[0], 0.7, 0.75, xtol=1e-14)
    assert forward_guard_oracle(zero_oracle - 1e-6)[1] == "E4"
    assert forward_guard_oracle(zero_oracle + 1e-6)[1] == "E3"
    assert abs(zero_pkg - zero_oracle) <= 1e-2, (zero_pkg, zero_oracle)


@pytest.mark.parametrize("point", sorted(PAPER_POINTS))
def test_paper_orbits_admissible(point):
    """Simulated orbits at the paper's points, and the collocation solutions of their
    signatures, are true orbits: every margin > 0."""
    p = paper_point(point)
    orbit = sim(*p)
    adm = admissibility(orbit)
    assert adm.ok and min(m.value for m in adm.margins) > 0, str(adm)
    bvp = default_bvp(tuple(orbit.signature))
    adm_c = admissibility(bvp.solve(p, bvp.guess_from_orbit(orbit)).to_orbit())
    assert min(m.value for m in adm_c.margins) > 0, str(adm_c)


# --------------------------------------------------------------------------
# describe()
# --------------------------------------------------------------------------
SIGNATURES = [["I1", "I3", "I5"], ["I4", "I2", "I7"], ["I2", "I4", "I5"],
              ["I1", "I3", "I2", "I4", "I5"], ["I4", "I1", "I3", "I2", "I7"],
              ["I1", "I3", "I4", "I5"], ["I4", "I1", "I3", "I7"], ["I4", "I3", "I2", "I7"],
              ["I4", "I3", "I7"], ["I3", "I4", "I1"], ["I3", "I4"]]


def _blocks(text, section):
    body = text.split(f"{section}:\n", 1)[1].split("\n")
    rows = []
    for line in body:
        m = re.match(r"\s+\[\s*(\d+):\s*(\d+)\] (.+)$", line)
        if not m:
            break
        rows.append((int(m[1]), int(m[2]), m[3]))
    return rows


@pytest.mark.parametrize("sig", SIGNATURES, ids=lambda s: "-".join(s))
@pytest.mark.parametrize("settings", [Collocation(), Collocation(ntst=3, ncol=2)],
                         ids=["default", "ntst3-ncol2"])
def test_describe(sig, settings):
    bvp = discretize(SignatureProblem(VDS, sig), settings)
    text = bvp.describe()
    unknowns, equations = _blocks(text, "unknowns"), _blocks(text, "equations")
    neq = bvp.F_expr.numel()
    assert neq == bvp.nw                                   # square
    for rows, total in [(unknowns, bvp.nw), (equations, neq)]:
        assert rows[0][0] == 0 and rows[-1][1] == total
        assert all(a < b for a, b, _ in rows)
        assert all(b == a2 for (_, b, _), (a2, _, _) in zip(rows, rows[1:]))   # no gaps
    assert len(unknowns) == 2 * len(sig) and len(equations) == 3 * len(sig)
    n, s = 2, settings
    for i, name in enumerate(sig):
        a, b, label = unknowns[2 * i]
        assert b - a == n * s.ntst * (s.ncol + 1) and f"seg{i + 1} {name}" in label
        a, b, label = unknowns[2 * i + 1]
        assert b - a == 1 and "duration" in label
        a, b, label = equations[i]
        assert b - a == n * (s.ntst * s.ncol + s.ntst - 1) and "collocation" in label
    for a, b, label in equations:
        assert bvp.equation_name(a) == label and bvp.equation_name(b - 1) == label
    assert f"{bvp.nw} unknowns, {neq} equations" in text
    assert f"jacobian nonzeros {bvp.jacobian_nnz()}" in text
    assert "eps, alpha, phi" in text


# --------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------
@pytest.mark.parametrize("sig, needles", [
    (["I1", "I4", "I5"], ["broken link after segment 1", "I1", "h_f", "'forward'", "I4",
                          "'backward'"]),
    (["I3", "I1", "I2"], ["broken link after segment 2", "I1", "I2"]),
    (["I3", "I2"], ["broken link after segment 2", "I2", "I3"]),          # the closing link
    (["I1", "I3", "I6"], ["broken link after segment 2", "I3", "I6"]),
    (["I6", "I7"], ["segment 1 (I6) wraps the period", "I7"]),
    (["I1", "I9"], ["segment 2", "unknown triplet 'I9'", "I1, I2, I3, I4, I5, I6, I7"]),
    (["i1"], ["segment 1", "unknown triplet 'i1'"]),
    ([], ["empty"]),
    (["I1", "I3", "I5", "I1", "I3", "I5"], ["wraps the period 2 times", "period-one"]),
])
def test_bad_signature(sig, needles):
    with pytest.raises(SignatureError) as exc:
        SignatureProblem(VDS, sig)
    for needle in needles:
        assert needle in str(exc.value), (needle, str(exc.value))


@pytest.fixture(scope="module")
def fig2():
    """(bvp, params, a valid guess) for Fig. 2."""
    p = paper_point("fig2")
    bvp = default_bvp(tuple(FIG2))
    return bvp, p, honest_guess(bvp, *p)


@pytest.mark.parametrize("params, needle", [
    (np.array([0.6, 0.456]), "expected 3 parameters (eps, alpha, phi), got 2"),
    ([0.6, 0.456, 1.0, 2.0], "got 4"),
    ({"eps": 0.6, "alpha": 0.456, "phi": 1.0, "beta": 2.0}, "unknown parameter 'beta'"),
    ({"eps": 0.6, "alpha": 0.456}, "missing parameter 'phi'"),
    ({"eps": 1.6, "alpha": 0.456, "phi": 1.0}, "eps = 1.6 is outside its domain"),
])
def test_bad_parameters(fig2, params, needle):
    bvp, _, w0 = fig2
    with pytest.raises(ParameterError, match=re.escape(needle)):
        bvp.solve(params, w0)
    with pytest.raises(ParameterError, match=re.escape(needle)):
        solve_accurate(bvp.problem, params, w0)


@pytest.mark.parametrize("value", [0.0, -1.0, np.nan])
@pytest.mark.parametrize("segment", range(4))
def test_bad_duration_guess(fig2, segment, value):
    bvp, p, w0 = fig2
    w = w0.copy()
    w[bvp.offsets[segment] + bvp.meshes[segment].nvar] = value
    with pytest.raises(SignatureError, match=re.escape(
            f"segment {segment + 1} ({FIG2[segment]}): duration guess")) as exc:
        bvp.solve(p, w)
    assert "must be > 0" in str(exc.value)


def test_bad_guess_length(fig2):
    bvp, p, w0 = fig2
    for w in (w0[:-1], np.concatenate([w0, [1.0]]), np.zeros(3)):
        with pytest.raises(SignatureError,
                           match=f"initial guess has {w.size} values, the BVP has {bvp.nw}"):
            bvp.solve(p, w)


def _zeros_guess(bvp, T=1.0):
    w = np.zeros(bvp.nw)
    for o, m in zip(bvp.offsets, bvp.meshes):
        w[o + m.nvar] = T
    return w


def _assert_solver_error(exc, status):
    msg = str(exc.value)
    assert f"IPOPT status {status}" in msg and "largest residual" in msg, msg
    assert exc.value.result is Result.IPOPT_FAILED
    assert exc.value.stats["ipopt_status"] == status


def test_solver_failure_signature_does_not_exist():
    """E1 {I1, I3, I5} at eps 0.6, alpha 1, phi 0: h_f = (1 - eps) sin t - eps < 0 for all
    t, so the stick can never end on h_f = 0."""
    p = (0.6, 1.0, 0.0)
    assert np.all(oracle.h_f(np.linspace(0, TWO_PI, 10001), *p) < 0)
    bvp = default_bvp(("I1", "I3", "I5"))
    guess = oracle_guess(bvp, ref(*paper_point("fig4a")), paper_point("fig4a"))
    with pytest.raises(SolverError) as exc:
        bvp.solve(p, guess)
    _assert_solver_error(exc, "Infeasible_Problem_Detected")
    assert "seg1 I1 ends on h_f = 0" in str(exc.value)
    with pytest.raises(SolverError):
        solve_accurate(bvp.problem, p, guess)


def test_solver_failure_hopeless_guess():
    """All states 0 with durations 1 for the E5 signature at Fig. 4(e)."""
    bvp = default_bvp(("I4", "I3", "I2", "I7"))
    with pytest.raises(SolverError) as exc:
        bvp.solve(paper_point("fig4e"), _zeros_guess(bvp))
    _assert_solver_error(exc, "Infeasible_Problem_Detected")


def test_residual_check_is_independent_of_ipopt(fig2):
    """IPOPT succeeds, but the re-evaluated residual is above residual_tol: refused."""
    bvp, p, w0 = fig2
    with pytest.raises(SolverError) as exc:
        bvp.solve(p, w0, residual_tol=1e-30)
    assert exc.value.result is Result.RESIDUAL_TOO_LARGE
    assert "IPOPT status Solve_Succeeded" in str(exc.value)
    assert "largest residual" in str(exc.value)


@pytest.mark.parametrize("point", sorted(PAPER_TYPE))
@pytest.mark.parametrize("T", [1.0, 2.0])
def test_nothing_unconverged_is_returned(point, T):
    """From all-zero states, whatever solve returns satisfies F = 0 (checked here)."""
    p = paper_point(point)
    bvp = default_bvp(tuple(oracle_signature(ref(*p))))
    try:
        sol = bvp.solve(p, _zeros_guess(bvp, T))
    except SolverError as exc:
        assert "largest residual" in str(exc)
        return
    assert residual(bvp, sol.w, p) <= 1e-10
    assert sol.stats["result"] == "SUCCESS" and sol.stats["ipopt_status"] == "Solve_Succeeded"


def test_no_negative_durations_returned():
    for point in ("fig4b", "fig2", "fig4c"):
        p = paper_point(point)
        bvp = default_bvp(tuple(oracle_signature(ref(*p))))
        try:
            sol = bvp.solve(p, _zeros_guess(bvp, 1.0))
        except SolverError:
            continue
        assert np.all(sol.durations > 0), (point, sol.durations)


@pytest.mark.parametrize("kwargs, needle", [
    (dict(ncol=8), "ncol = 8 must be an integer in 2..7"),
    (dict(ncol=1), "ncol = 1"),
    (dict(ncol=2.5), "ncol = 2.5"),
    (dict(ntst=0), "ntst = 0 must be a positive integer"),
    (dict(ntst=-3), "ntst = -3"),
    (dict(tol=0.0), "tol = 0.0 must be positive"),
    (dict(ntst=10, max_ntst=5), "max_ntst must be >= ntst"),
])
def test_bad_collocation_settings(kwargs, needle):
    with pytest.raises(VdbvpError, match=re.escape(needle)):
        Collocation(**kwargs)


# --------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------
def _cli(*args):
    r = subprocess.run([sys.executable, "-m", "vdbvp.app.cli", "orbit", *args], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_cli_collocation_json():
    args = ["--eps", "0.6", "--alpha", "0.456", "--phi", "2*pi/3", "--json"]
    col = _cli(*args, "--method", "collocation")
    sim_out = _cli(*args)
    assert set(col) == set(sim_out) == {"system", "parameters", "signature", "orbit_type",
                                        "segments", "mean_velocity", "outputs", "method",
                                        "floquet", "stable", "max_multiplier",
                                        "floquet_status", "floquet_message",
                                        "floquet_method", "trivial_multiplier"}
    assert col["floquet_method"] == "collocation" and sim_out["floquet_method"] == "variational"
    assert col["floquet"] == sim_out["floquet"] == [[0.0, 0.0]]   # E4 has a stick phase
    assert col["method"] == "collocation" and sim_out["method"] == "simulation"
    assert col["signature"] == FIG2 and col["orbit_type"] == "E4"
    assert col["parameters"] == sim_out["parameters"]
    assert [set(s) for s in col["segments"]] == [set(s) for s in sim_out["segments"]]
    r = ref(*paper_point("fig2"))
    segs = col["segments"]
    assert segs[0]["t_start"] == 0 and segs[-1]["t_end"] == pytest.approx(TWO_PI, abs=1e-15)
    for a, b in zip(segs, segs[1:]):
        assert a["t_end"] == b["t_start"]
    assert max(abs(s["t_end"] - t) for s, t in zip(segs, r["switch_times"])) <= TOL
    assert abs(col["mean_velocity"] - r["mean_velocity"]) <= TOL


# --------------------------------------------------------------------------
# mesh adaptation strategies (MeshAdapter's contract, as scipy's methods are tested)
# --------------------------------------------------------------------------
@pytest.mark.parametrize("adapter", [Equidistribution(), Bisection()],
                         ids=lambda a: type(a).__name__)
@pytest.mark.parametrize("point", ["fig2", "fig4c"])                   # E4, E3
def test_adapters_refine_a_coarse_mesh_to_the_closed_form(point, adapter):
    """From 2 intervals of 3 points per segment, each adapter doubles NTST until the
    estimate meets tol; the orbit then matches the oracle, and the estimate is honest."""
    p = paper_point(point)
    r = ref(*p)
    settings = Collocation(ntst=2, ncol=3, tol=1e-9, max_ntst=96)
    problem = SignatureProblem(VDS, oracle_signature(r))
    sol = solve_accurate(problem, p, honest_guess(discretize(problem, settings), *p),
                         settings, adapter)
    assert max(sol.stats["ntst"]) > 2                         # it had to refine
    est, true = np.array(sol.stats["error_estimate"]), segment_errors(sol, r, p)
    assert est.max() <= settings.tol and est.max() >= true.max() / 10, (est, true)
    et, em, _ = orbit_errors(sol.to_orbit(), r)
    assert et <= 1e-8 and em <= 1e-8, (et, em)


def test_an_adapter_that_breaks_its_contract_is_an_error(fig2):
    class Backwards(MeshAdapter):
        def mesh(self, segment, w, ntst):
            return np.linspace(1, 0, ntst + 1)
    bvp, p, w0 = fig2
    settings = Collocation(ntst=2, ncol=3, tol=1e-14, max_ntst=96)
    problem = bvp.problem
    with pytest.raises(SolverError, match="Backwards broke its contract on segment 1"):
        solve_accurate(problem, p, honest_guess(discretize(problem, settings), *p), settings,
                       Backwards())


def test_bisection_keeps_the_old_mesh_points():
    m = SegmentMesh(2, np.array([0.0, 0.1, 0.5, 1.0]), 3)
    new = Bisection().mesh(m, None, 6)
    assert np.array_equal(new[::2], m.mesh) and np.allclose(new[1::2], [0.05, 0.3, 0.75])
    with pytest.raises(VdbvpError, match="not a multiple of 3"):
        Bisection().mesh(m, None, 7)
