"""Drift optimisation (vdbvp.core.optimize) against the closed-form oracle.

Every expected value is computed here from vdbvp/audit/vds_oracle.py (a grid search,
scipy refinements, finite differences and bisections of the oracle's orbit type), or
from the symmetry v(phi + pi) = -v(phi); none comes from the code under test.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq, minimize

from vdbvp.audit import vds_oracle as oracle
from vdbvp.core.admissibility import MarginKey, MarginKind, NodeMargins
from vdbvp.core.bvp import SignatureProblem, discretize
from vdbvp.core.optimize import (BoundKey, OptimizeError, Role, check_box, margin_rows,
                                 optimize)
from vdbvp.core.simulate import periodic_orbit

ROOT = Path(__file__).resolve().parents[1]
TWO_PI = 2 * math.pi
EPS = 0.6
WHOLE = {"phi": (0.0, TWO_PI), "alpha": (0.0, 1.0)}


def vbar(phi, alpha):
    return oracle.periodic_orbit(EPS, alpha, phi)["mean_velocity"]


def d_oracle(f, x, h=1e-5):
    """Central difference of f at x."""
    return (f(x + h) - f(x - h)) / (2 * h)


# ------------------------------------------------------------------ the oracle's optimum
@pytest.fixture(scope="module")
def oracle_max():
    """The fastest forward drift by the oracle: a grid (phi offset by half a step, so no
    node sits where f_n(0) = 0 at alpha = 1), then L-BFGS-B from the best node."""
    phis = (np.arange(48) + 0.5) * TWO_PI / 48
    alphas = np.linspace(0, 1, 11)
    V = np.array([[vbar(p, a) for a in alphas] for p in phis])
    i, j = np.unravel_index(np.argmax(V), V.shape)
    res = minimize(lambda x: -vbar(*x), [phis[i], alphas[j]], method="L-BFGS-B",
                   bounds=[(phis[i] - 0.3, phis[i] + 0.3), (0, 1)],
                   options={"ftol": 1e-15, "gtol": 1e-10})
    assert res.success, res.message
    return {"phi": float(res.x[0]), "alpha": float(res.x[1]), "value": -float(res.fun),
            "grid_best": float(V[i, j])}


@pytest.fixture(scope="module")
def forward(vds):
    return optimize(vds, "mean_velocity", "maximize", WHOLE, {"eps": EPS},
                    start={"phi": 2.9, "alpha": 0.8})


@pytest.fixture(scope="module")
def backward(vds):
    return optimize(vds, "mean_velocity", "minimize", WHOLE, {"eps": EPS},
                    start={"phi": 0.3, "alpha": 0.8})


def test_forward_optimum_matches_the_oracle_search(forward, oracle_max):
    opt = forward
    assert opt.converged and opt.ipopt_status == "Solve_Succeeded" and opt.iterations > 0
    assert opt.value >= oracle_max["grid_best"] - 1e-12          # at least the grid's best
    assert opt.value == pytest.approx(oracle_max["value"], abs=1e-9)
    assert opt.parameters["alpha"] == pytest.approx(oracle_max["alpha"], abs=1e-7)
    assert opt.parameters["phi"] == pytest.approx(oracle_max["phi"], abs=1e-4)
    # the BVP's value is the oracle's at the optimum's own parameters
    assert opt.value == pytest.approx(vbar(opt.parameters["phi"], opt.parameters["alpha"]),
                                      abs=1e-10)
    ref = oracle.periodic_orbit(EPS, opt.parameters["alpha"], opt.parameters["phi"])
    assert opt.orbit_type == ref["orbit_type"]
    assert opt.true_optimum and opt.simulated.orbit_type == ref["orbit_type"]
    assert opt.simulated.agrees and abs(opt.simulated.value - opt.value) < 1e-9


def test_forward_kkt_against_oracle_derivatives(forward):
    """No margin is active: the objective's derivative along the free direction phi is 0,
    and the multiplier of the active face alpha <= 1 is dv/dalpha (one-sided, 2nd order)."""
    opt = forward
    phi, alpha = opt.parameters["phi"], opt.parameters["alpha"]
    assert not opt.on_boundary
    assert abs(d_oracle(lambda p: vbar(p, alpha), phi)) < 1e-7
    [face] = opt.active
    assert face.key == BoundKey("alpha", "hi") and face.multiplier > 0
    h = 1e-4
    slope = (3 * vbar(phi, 1.0) - 4 * vbar(phi, 1 - h) + vbar(phi, 1 - 2 * h)) / (2 * h)
    assert face.multiplier == pytest.approx(slope, rel=1e-5)


def test_backward_is_forward_shifted_by_pi(forward, backward):
    f, b = forward, backward
    assert b.converged and b.true_optimum
    assert b.value == pytest.approx(-f.value, abs=1e-10)
    shift = (b.parameters["phi"] - f.parameters["phi"] - math.pi + math.pi) % TWO_PI - math.pi
    assert abs(shift) < 1e-6
    assert 0 <= b.parameters["phi"] < TWO_PI                       # wrapped into the box
    assert b.parameters["alpha"] == pytest.approx(f.parameters["alpha"], abs=1e-8)
    assert b.value == pytest.approx(vbar(b.parameters["phi"], b.parameters["alpha"]), abs=1e-10)


def test_as_json_is_the_run_record(forward):
    rec = json.loads(json.dumps(forward.as_json(), allow_nan=False))
    assert rec["parameters"] == forward.parameters and rec["signature"] == forward.signature
    assert rec["ipopt"] == {"status": "Solve_Succeeded", "iterations": forward.iterations}
    assert rec["active"][0]["constraint"] == "alpha <= bound"
    assert rec["active"][0]["multiplier"] == forward.active[0].multiplier
    assert rec["candidates"][0]["role"] == "start" and rec["true_optimum"] is True


# ------------------------------------------------------------------ sliding boundaries
def e1_guard(phi, alpha):
    """The guard of E1's forward slip, h_b where it ends at v = 0, from closed forms: the
    stick exit t1 is the up-crossing of h_f, the slip from (0, t1) ends at the zero t2 of
    its velocity. Defined on both sides of the E1 | E4 boundary (negative in E4, where
    the rules pick the backward slip), unlike the orbit, so the boundary is its root."""
    p = (EPS, alpha, phi)
    seed = oracle.periodic_orbit(EPS, alpha, 2.7)["segments"]          # E1 near the boundary
    _, s1, s2 = next(s for s in seed if s[0] == "forward")
    t1 = brentq(lambda t: oracle.h_f(t, *p), s1 - 0.3, s1 + 0.3)
    t2 = brentq(lambda t: oracle.velocity("forward", 0.0, t1, t, *p), s2 - 0.3, s2 + 0.3)
    return float(oracle.h_b(t2, *p))


def boundary_phi(alpha):
    return brentq(lambda p: e1_guard(p, alpha), 2.4, 2.7, xtol=1e-14)


@pytest.fixture(scope="module")
def from_e1(vds):
    """Minimise from E1 towards E4: the E1 optimum has the guard forward -> stick active."""
    return optimize(vds, "mean_velocity", "minimize", {"phi": (2.3, 2.8), "alpha": (0.95, 1.0)},
                    {"eps": EPS}, start={"phi": 2.7, "alpha": 0.98})


def test_boundary_guard_then_neighbour(from_e1):
    best = from_e1
    by_role = {c.role: c for c in best.candidates}
    start, bound, nb = by_role[Role.START], by_role[Role.BOUNDARY], by_role[Role.NEIGHBOUR]
    guard = MarginKey(2, MarginKind.GUARD, "forward -> stick")
    assert start.orbit_type == "E1" and start.on_boundary
    assert {a.key for a in start.active} == {guard, BoundKey("alpha", "lo")}
    assert all(a.multiplier > 0 for a in start.active)
    # the boundary is the oracle's E4 | E1 change at alpha = 0.95
    assert start.parameters["alpha"] == pytest.approx(0.95, abs=1e-9)
    assert start.parameters["phi"] == pytest.approx(boundary_phi(0.95), abs=1e-8)
    assert bound.parameters["phi"] == pytest.approx(start.parameters["phi"], abs=1e-8)
    assert any(a.key == guard and abs(a.value) < 1e-9 for a in bound.active)
    # across it E4 falls to the corner of the box: the best, and a true optimum
    assert nb is best and best.orbit_type == "E4" and best.true_optimum
    assert best.parameters == pytest.approx({"eps": EPS, "phi": 2.3, "alpha": 0.95}, abs=1e-9)
    assert best.value == pytest.approx(vbar(2.3, 0.95), abs=1e-9) and best.value < start.value
    assert {a.key for a in best.active} == {BoundKey("phi", "lo"), BoundKey("alpha", "lo")}


def test_boundary_kkt_against_oracle_derivatives(from_e1):
    """At the E1 optimum: grad v = mu_guard grad m + mu_alpha e_alpha (minimising, m >= 0
    and alpha >= 0.95), m the closed-form guard; v by central differences just inside E1
    (its own orbit type), m at the point itself."""
    start = next(c for c in from_e1.candidates if c.role is Role.START)
    mu = {a.key.kind if isinstance(a.key, MarginKey) else a.key.parameter: a.multiplier
          for a in start.active}
    phi, alpha = start.parameters["phi"], start.parameters["alpha"]
    assert abs(e1_guard(phi, alpha)) < 1e-9
    inside = (phi + 3e-5, alpha + 3e-5)
    assert oracle.periodic_orbit(EPS, inside[1], inside[0])["orbit_type"] == "E1"
    dv = [d_oracle(lambda p: vbar(p, inside[1]), inside[0]),
          d_oracle(lambda a: vbar(inside[0], a), inside[1])]
    dm = [d_oracle(lambda p: e1_guard(p, alpha), phi), d_oracle(lambda a: e1_guard(phi, a), alpha)]
    assert dv[0] == pytest.approx(mu[MarginKind.GUARD] * dm[0], rel=1e-3)
    assert dv[1] == pytest.approx(mu[MarginKind.GUARD] * dm[1] + mu["alpha"], rel=1e-3)


def test_vanishing_segment_stall_then_neighbour(vds):
    """Maximising from E4 towards E1 the backward slip shrinks to nothing: IPOPT cannot
    converge there (the NLP is degenerate). The stall is reported, not taken as the
    optimum, and the restart across it finds E1's optimum at the corner of the box."""
    best = optimize(vds, "mean_velocity", "maximize", {"phi": (1.5, 3.0), "alpha": (0.7, 1.0)},
                    {"eps": EPS}, start={"phi": 2.0, "alpha": 0.9})
    start = best.candidates[0]
    assert start.role is Role.START and start.orbit_type == "E4" and not start.converged
    assert [a.key for a in start.active] == [MarginKey(3, MarginKind.DURATION)]
    assert "vanishes" in start.note and start.ipopt_status != "Solve_Succeeded"
    # where IPOPT stalls depends on rounding (a duration of 4e-6 to 2e-3 here, at alpha
    # just below 1): the stall is as close to the boundary at its own alpha as its
    # vanishing duration says (dT3/dphi ~ 3 there)
    vanishing, alpha = start.active[0].value, start.parameters["alpha"]
    assert 0 <= vanishing < 1e-2 and 0.99 < alpha <= 1.0
    assert start.parameters["phi"] == pytest.approx(boundary_phi(alpha), abs=vanishing + 1e-5)
    assert best.role is Role.NEIGHBOUR and best.orbit_type == "E1" and best.true_optimum
    assert best.parameters == pytest.approx({"eps": EPS, "phi": 3.0, "alpha": 1.0}, abs=1e-9)
    assert best.value == pytest.approx(vbar(3.0, 1.0), abs=1e-9)
    mu = {a.key: a.multiplier for a in best.active}
    assert mu[BoundKey("phi", "hi")] == pytest.approx(d_oracle(lambda p: vbar(p, 1.0), 3.0),
                                                      rel=1e-5)


# ------------------------------------------------------------------ margin rows
def test_margin_rows_agree_with_node_margins(vds):
    """The NLP's rows at a solved orbit (the paper's Fig. 2 point, E4): guard,
    transversality and duration rows equal NodeMargins' values; inside rows are all
    clearly positive (no end node at a physical event, where they would vanish) and
    their minimum per condition is NodeMargins' refined minimum, up to the refinement."""
    params = {"eps": EPS, "alpha": 0.456, "phi": 2 * math.pi / 3}
    orb = periodic_orbit(vds, params)
    bvp = discretize(SignatureProblem(vds, orb.cyclic_signature))
    sol = bvp.solve(params, orb)
    rows, expr = margin_rows(bvp, sol.w, sol.p)
    import casadi as ca
    vals = np.asarray(ca.Function("m", [bvp.w_sym, bvp.p_sym], [expr])(sol.w, sol.p)).ravel()
    ref = NodeMargins(bvp)(sol.w, sol.p)
    by_key = {}
    for row, v in zip(rows, vals):
        by_key.setdefault(row.key, []).append(v)
    # NodeMargins reports an inside condition only at interior minima, and an unguarded
    # rule (stick -> forward) as +inf; the NLP has a row per node and none for the rule
    finite = {k for k, m in ref.items() if np.isfinite(m.value)}
    assert finite - set(by_key) == set()
    assert {k for k in set(by_key) - finite} == {k for k in by_key if k.kind is MarginKind.INSIDE
                                                  and k not in ref}
    for key, vs in by_key.items():
        if key.kind is MarginKind.INSIDE:
            assert min(vs) > 1e-4
            if key in ref:
                assert min(vs) == pytest.approx(ref[key].value, abs=2e-3)
        else:
            assert len(vs) == 1 and vs[0] == pytest.approx(ref[key].value, abs=1e-12)
    assert len(by_key) >= 9


# ------------------------------------------------------------------ bad requests
@pytest.mark.parametrize("over, fixed, objective, where, words", [
    ({"phi": (0, TWO_PI), "alpha": (0, 1.5)}, {"eps": EPS}, "mean_velocity", ("over", "alpha"),
     "outside its domain"),
    ({"phi": (0, 7.0), "alpha": (0, 1)}, {"eps": EPS}, "mean_velocity", ("over", "phi"),
     "more than its period"),
    ({"phi": (1, 1), "alpha": (0, 1)}, {"eps": EPS}, "mean_velocity", ("over", "phi"), "lo < hi"),
    (WHOLE, {"eps": 1.0}, "mean_velocity", ("fixed", "eps"), "outside its domain"),
    (WHOLE, {"eps": EPS, "phi": 1.0}, "mean_velocity", ("fixed", "phi"), "both"),
    (WHOLE, {}, "mean_velocity", ("fixed",), "neither"),
    (WHOLE, {"eps": EPS, "beta": 1}, "mean_velocity", ("fixed", "beta"), "unknown parameter"),
    (WHOLE, {"eps": EPS}, "speed", ("maximize",), "not a named output"),
])
def test_bad_requests(vds, over, fixed, objective, where, words):
    with pytest.raises(OptimizeError) as exc:
        check_box(vds, objective, "maximize", over, fixed)
    assert exc.value.where == where and words in str(exc.value)
    assert "\n" not in str(exc.value)


def test_start_outside_the_box(vds):
    with pytest.raises(OptimizeError, match="outside"):
        optimize(vds, "mean_velocity", "maximize", {"phi": (0, 1), "alpha": (0, 1)},
                 {"eps": EPS}, start={"phi": 2.0, "alpha": 0.5})


GOOD = """problem: opt
optimize:
  maximize: mean_velocity
  over: {phi: [0, 2*pi], alpha: [0, 1]}
  fixed: {eps: 0.6}
"""


@pytest.mark.parametrize("old, new, line, words", [
    ("alpha: [0, 1]", "alpha: [0, 1.5]", 4, "optimize.over.alpha: alpha: 1.5 is outside"),
    ("maximize: mean_velocity", "maximize: speed", 3, "optimize.maximize: objective 'speed'"),
    ("fixed: {eps: 0.6}", "fixed: {eps: 0.6, phi: 1}", 5, "optimize.fixed.phi: phi is both"),
    ("fixed: {eps: 0.6}", "fixed: {}", 5, "optimize.fixed: parameter 'eps' is neither"),
    ("phi: [0, 2*pi]", "phi: [0, 3*pi]", 4, "spans more than its period"),
    ("phi: [0, 2*pi]", "phi: [0, 2*pj]", 4, "is not a number"),
    ("  maximize: mean_velocity\n", "", 2, "give 'maximize: OUTPUT' or 'minimize: OUTPUT'"),
    ("alpha: [0, 1]}", "alpha: [0, 1], eps: [0.1, 0.2]}", 4, "give two parameters"),
    ("problem: opt", "problem: opt\nfixed: {eps: 0.6}", 2, "takes no 'fixed'"),
    ("fixed: {eps: 0.6}", "fixed: {eps: 0.6}\n  grid: [500, 3]", 6, "500 is greater than"),
])
def test_bad_run_files(tmp_path, old, new, line, words):
    from vdbvp.app.runs import run_file
    from vdbvp.errors import VdbvpError
    assert old in GOOD
    path = tmp_path / "opt.yaml"
    path.write_text(GOOD.replace(old, new))
    out = tmp_path / "out"
    with pytest.raises(VdbvpError) as exc:
        run_file(path, out, quiet=True)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(f"{path}: line {line}:") and words in msg, msg
    assert not out.exists()


def test_bad_run_file_exits_2_with_one_line(tmp_path):
    path = tmp_path / "opt.yaml"
    path.write_text(GOOD.replace("alpha: [0, 1]", "alpha: [-1, 1]"))
    r = subprocess.run([sys.executable, "-m", "vdbvp.app.cli", "run", str(path), "--out",
                        str(tmp_path / "out"), "--quiet"], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "line 4: optimize.over.alpha" in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ the run file
def test_small_run_file(tmp_path, oracle_max):
    """The runner on a 2 x 2 grid: run.json's optimum, the grid record and the figure."""
    from vdbvp.app.runs import run_file
    path = tmp_path / "opt.yaml"
    path.write_text(GOOD + "  grid: [2, 2]\n")
    rec = run_file(path, tmp_path / "out", quiet=True)
    disk = json.loads((tmp_path / "out" / "run.json").read_text())
    assert disk["status"] == "complete" and disk["optimum"] == json.loads(json.dumps(
        rec["optimum"]))
    assert disk["grid"]["mean_velocity"]["points"] == 4
    o = disk["optimum"]["maximize"]
    assert o["value"] == pytest.approx(oracle_max["value"], abs=1e-9) and o["true_optimum"]
    assert o["start"]["parameters"]["alpha"] == 1.0            # the best grid node
    png = tmp_path / "out" / disk["figure"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_problem_file(tmp_path, oracle_max):
    """problems/optimize-drift.yaml: both optima in run.json, checked against the oracle's
    search and the symmetry, and the figure."""
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "vdbvp.app.cli", "run",
                        "problems/optimize-drift.yaml", "--out", str(out), "--quiet"],
                       cwd=ROOT, capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, r.stderr
    rec = json.loads((out / "run.json").read_text())
    assert rec["status"] == "complete" and rec["grid"]["mean_velocity"]["failed"] == 0
    fw, bw = rec["optimum"]["maximize"], rec["optimum"]["minimize"]
    assert fw["value"] == pytest.approx(oracle_max["value"], abs=1e-9)
    assert fw["parameters"]["phi"] == pytest.approx(oracle_max["phi"], abs=1e-4)
    assert bw["value"] == pytest.approx(-oracle_max["value"], abs=1e-9)
    assert (bw["parameters"]["phi"] - fw["parameters"]["phi"]) % TWO_PI == pytest.approx(
        math.pi, abs=1e-6)
    for o in (fw, bw):
        assert o["true_optimum"] and o["ipopt"]["status"] == "Solve_Succeeded"
        assert [a["constraint"] for a in o["active"]] == ["alpha <= bound"]
    png = out / rec["figure"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20000
