"""One-parameter families of orbits, against closed forms computed here or by the oracle.

* VDS (vdbvp/audit/vds_oracle.py, which shares nothing with vdbvp): the type
  changes along the line are found by bisection on the oracle's orbit type;
  ad1 also in closed form (below); mean velocity and the L2 norm of v from
  the oracle's closed-form phases; the multiplier of a stick-free orbit (E6)
  is prod a_after / a_before over its v = 0 crossings (in slip dv/dt does not
  depend on v, so a perturbation of v only shifts each crossing), checked
  against a finite difference of the oracle's period map; an orbit with a
  stick phase forgets a perturbation of v: multiplier 0.
* ad1 at phi = 2pi/3: h_b(t) = sin t + eps (1 + alpha sin(t + phi)) = eps +
  A sin(t + theta) with A = |1 + eps alpha e^{i phi}|; it touches zero when
  eps = A, i.e. (1 - alpha^2) eps^2 - 2 alpha cos(phi) eps - 1 = 0.
* Fold: x' = lam - x^2 (t' = 1): periodic orbits x = +-sqrt(lam), one
  multiplier exp(-2 x 2 pi), a fold at lam = 0 where stability changes.
* Period doubling: z' = A(t) z + (cos t, 0), A(t) = R(t/2) diag(lam, -2) R(t/2)^T.
  With z = R(t/2) w, w' = (D - J/2) w, so M = R(pi) exp(2 pi (D - J/2)) =
  -exp(2 pi B), B = [[lam, 1/2], [-1/2, -2]]: multipliers -exp(2 pi sigma),
  sigma the eigenvalues of B; det B = 1/4 - 2 lam vanishes at lam = 1/8,
  where a multiplier passes -1.
* Neimark-Sacker: x'' + c x' + 2 x = cos t: multipliers exp(2 pi lambda),
  lambda = -c/2 +- i sqrt(2 - c^2/4); the pair crosses |mu| = 1 at c = 0.
"""
import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import quad

from vdbvp.app.config import load_run
from vdbvp.app.outputs import append_family_h5, family_rows
from vdbvp.audit import vds_oracle as oracle
from vdbvp.core.atlas import AtlasOptions
from vdbvp.core.collocation import Collocation
from vdbvp.core.curves import Failure, Numerics
from vdbvp.core.families import FamilyError, continue_family
from vdbvp.core.floquet import Floquet
from vdbvp.core.model import HybridSystem, Periodic
from vdbvp.core.results import LocateStatus, PointKind
from vdbvp.core.stability import stability_fields
from vdbvp.errors import VdbvpError
from vdbvp.io import read_branch
from vdbvp.systems import VDS

ROOT = Path(__file__).resolve().parents[1]
TWO_PI = 2 * math.pi
ALPHA, PHI = 0.456, 2 * math.pi / 3
FAST = Numerics(Collocation(ntst=4, ncol=5, adapt=False),
                AtlasOptions(h0=0.01, h_max=0.04, max_steps=200))
SMOOTH = Numerics(Collocation(ntst=10, ncol=5, adapt=False),
                  AtlasOptions(h0=0.02, h_max=0.1, max_steps=200))


# ------------------------------------------------------------------ closed forms
def oracle_type(eps):
    return oracle.periodic_orbit(eps, ALPHA, PHI)["orbit_type"]


def type_change(a, b, iterations=36):
    """Bisection on the oracle's orbit type between eps = a and b."""
    ta = oracle_type(a)
    assert oracle_type(b) != ta
    for _ in range(iterations):
        m = 0.5 * (a + b)
        a, b = (m, b) if oracle_type(m) == ta else (a, m)
    return 0.5 * (a + b)


def ad1_closed_form(alpha=ALPHA, phi=PHI):
    a, b, c = 1 - alpha ** 2, -2 * alpha * math.cos(phi), -1.0
    return (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)


def e6_multiplier(eps):
    return oracle.e6_multiplier(eps, ALPHA, PHI)


def oracle_period_map_slope(eps, h=1e-6):
    """Central difference of v(2 pi) in v(0) on the oracle's trajectories."""
    p = (eps, ALPHA, PHI)
    v0 = oracle.periodic_orbit(*p)["v0"]

    def P(v):
        segs, _ = oracle._trajectory(oracle._start_mode(v), v, 0.0, TWO_PI, p)
        m, vs, a, _ = segs[-1]
        return float(oracle.velocity(m, vs, a, TWO_PI, *p))
    return (P(v0 + h) - P(v0 - h)) / (2 * h)


def oracle_rms_velocity(eps):
    ref = oracle.periodic_orbit(eps, ALPHA, PHI)
    p = (eps, ALPHA, PHI)
    total = 0.0
    for mode, a, b in ref["segments"]:
        if mode == "stick":
            continue
        # the phase's own start (v = 0 at a slip start, v0 at t = 0)
        v_a = 0.0 if a > 0 else ref["v0"]
        total += quad(lambda t: float(oracle.velocity(mode, v_a, a, t, *p)) ** 2, a, b,
                      epsabs=1e-14, epsrel=1e-13, limit=200)[0]
    return math.sqrt(total / TWO_PI)


def points_of(piece):
    c = piece.continuation
    return [(c.param_dict(p.u), p) for p in piece.branch.points]


# ------------------------------------------------------------- the VDS across cs3
@pytest.fixture(scope="module")
def cs3_family():
    return continue_family(VDS, dict(eps=0.3, alpha=ALPHA, phi=PHI), "eps", (0.3, 0.42), +1,
                           FAST)


@pytest.fixture(scope="module")
def cs3():
    return type_change(0.3, 0.42)


def test_the_family_switches_at_the_oracles_type_change(cs3_family, cs3):
    fam = cs3_family
    assert fam.failures == []
    assert len(fam.pieces) == 2 and len(fam.switches) == 1
    sw = fam.switches[0]
    assert sw.kind is PointKind.CS and sw.pieces == (0, 1)
    assert abs(sw.at["eps"] - cs3) < 1e-8, (sw.at["eps"], cs3)
    old, new = fam.pieces
    # a special point of both pieces: the located end of one, the start of the other
    end, begin = old.branch.special_points[-1], new.branch.special_points[0]
    assert end.kind is begin.kind is PointKind.CS
    assert end.index == len(old.branch.points) - 1 and begin.index == 0
    assert end.status is LocateStatus.LOCATED and end.residual < 1e-9
    assert fam.value_at(0, end) == sw.at["eps"]
    assert 0 <= fam.value_at(1, begin) - sw.at["eps"] <= 1e-6 + 1e-15
    # it goes on to the box
    assert new.branch.stops[0].reason.name == "BOX"
    assert fam.value_at(1, new.branch.special_points[-1]) == pytest.approx(0.42, abs=1e-9)


def test_each_piece_is_the_oracles_orbit(cs3_family):
    """Types, mean velocity and the L2 norm of v at every point against the oracle."""
    for piece, want in zip(cs3_family.pieces, ("E6", "E4")):
        norms = piece.norm()
        for k, (params, pt) in enumerate(points_of(piece)):
            eps = params["eps"]
            ref = oracle.periodic_orbit(eps, ALPHA, PHI)
            if 0 < k < len(norms) - 1:              # the ends are on the boundary
                assert ref["orbit_type"] == want, (eps, ref["orbit_type"])
            mv = piece.continuation.output("mean_velocity", pt.u)
            assert abs(mv - ref["mean_velocity"]) < 1e-9, (eps, mv, ref["mean_velocity"])
            if k % 3 == 0:
                assert abs(norms[k] - oracle_rms_velocity(eps)) < 1e-8, eps


def test_stability_along_the_family(cs3_family):
    """E6: the closed-form multiplier (and the oracle's period map); E4: exactly 0.
    Both stable: the crossing does not change stability, and the E6 multiplier
    goes continuously to the E4 value 0 at the crossing."""
    e6, e4 = cs3_family.pieces
    for k, ((params, _), fl) in enumerate(zip(points_of(e6), e6.floquet())):
        assert fl.ok and fl.stable is True and fl.multipliers.shape == (1,)
        eps = params["eps"]
        if k < len(e6.branch.points) - 1:
            assert abs(fl.multipliers[0] - e6_multiplier(eps)) < 1e-8, eps
        if k % 4 == 0:
            assert abs(fl.multipliers[0] - oracle_period_map_slope(eps)) < 1e-6, eps
    assert abs(e6.floquet()[-1].multipliers[0]) < 1e-9       # at cs3 itself
    for fl in e4.floquet():
        assert fl.ok and fl.stable is True and abs(fl.multipliers[0]) < 1e-12
    for piece in cs3_family.pieces:
        assert not [sp for sp in piece.branch.special_points
                    if sp.kind in (PointKind.ST, PointKind.PD, PointKind.NS)]


def test_diagram_rows_and_hdf5(cs3_family, tmp_path):
    fam = cs3_family
    fam.name = "f"
    rows = family_rows(fam)
    assert list(rows[0]) == ["eps", "alpha", "phi", "mean_velocity", "l2_norm", "stable",
                             "max_multiplier", "label", "signature", "piece", "step"]
    assert [r["step"] for r in rows] == list(range(len(rows)))
    assert {r["stable"] for r in rows} == {"true"}
    assert [r["label"] for r in rows if r["label"]] == ["EP", "CS", "CS", "EP"]
    assert {r["signature"] for r in rows if r["piece"] == 0} == {"I4 I3"}
    path = tmp_path / "f.h5"
    append_family_h5(path, fam, VDS, "vds", rows)
    for k, piece in enumerate(fam.pieces):
        data = read_branch(path, f"f/piece{k}")
        mine = [r for r in rows if r["piece"] == k]
        assert data.signature == piece.signature
        np.testing.assert_array_equal(data.column("eps"), [r["eps"] for r in mine])
        t, y = data.orbit(0)
        assert t.shape[0] == y.shape[0] and y.shape[1] == 2


def test_a_switch_that_cannot_be_checked_is_a_failure():
    """The simulated orbit past cs3 is ~3e-6 from the orbit at the point; asked for
    1e-12 the family refuses the switch and says so."""
    fam = continue_family(VDS, dict(eps=0.35, alpha=ALPHA, phi=PHI), "eps", (0.35, 0.4), +1,
                          FAST, switch_tol=1e-12)
    assert len(fam.pieces) == 1 and fam.switches == []
    assert len(fam.failures) == 1 and isinstance(fam.failures[0], Failure)
    f = fam.failures[0]
    assert "does not continue it" in f.error and f.where["eps"] == pytest.approx(0.3677, abs=1e-4)
    assert fam.pieces[0].branch.special_points[-1].kind is PointKind.CS


# ------------------------------------------------- smooth systems: FP, PD, NS
def _wrapped(s, states):
    t = states[-1]
    s.event("h_2pi", TWO_PI - t)
    s.reset("g_2pi", [*states[:-1], t - TWO_PI])
    s.set_wrap("h_2pi", "g_2pi")
    s.initial("free")
    s.triplet("wrap", "free", "h_2pi", "g_2pi")
    s.quadrature("qx", states[0])
    s.output("mean_x", states[0], "mean")
    return s


def fold_system():
    s = HybridSystem("fold")
    x, t = s.state("x"), s.state("t", Periodic(TWO_PI))
    lam = s.parameter("lam")
    s.mode("free", [lam - x * x, 1])
    return _wrapped(s, [x, t])


def pd_system():
    s = HybridSystem("pd")
    x, y, t = s.state("x"), s.state("y"), s.state("t", Periodic(TWO_PI))
    lam = s.parameter("lam")
    a, b = (lam - 2) / 2, (lam + 2) / 2      # R D R^T = a I + b [[cos, sin], [sin, -cos]]
    s.mode("free", [a * x + b * (ca.cos(t) * x + ca.sin(t) * y) + ca.cos(t),
                    a * y + b * (ca.sin(t) * x - ca.cos(t) * y), 1])
    return _wrapped(s, [x, y, t])


def ns_system():
    s = HybridSystem("ns")
    x, v, t = s.state("x"), s.state("v"), s.state("t", Periodic(TWO_PI))
    c = s.parameter("c")
    s.mode("free", [v, -2 * x - c * v + ca.cos(t), 1])
    return _wrapped(s, [x, v, t])


def _sorted(mus):
    mus = np.asarray(mus, complex)
    return mus[np.lexsort((-mus.imag, -np.abs(mus)))]


def _located(fam, kind):
    found = fam.specials(kind)
    assert len(found) == 1, (kind, found)
    i, sp = found[0]
    assert sp.status is LocateStatus.LOCATED
    return fam.pieces[i], sp


def test_fold_of_a_smooth_family():
    fam = continue_family(fold_system(), {"lam": 1.0}, "lam", (-1.0, 1.5), "both", SMOOTH)
    assert fam.failures == [] and len(fam.pieces) == 1
    piece = fam.pieces[0]
    c = piece.continuation
    for pt, fl in zip(piece.branch.points, piece.floquet()):
        lam, x = c.param_dict(pt.u)["lam"], c.output("mean_x", pt.u)
        assert abs(x * x - lam) < 1e-9 and fl.ok
        # relative: the unstable half's multiplier reaches exp(4 pi sqrt(1.5)) ~ 5e6
        assert abs(math.log(fl.multipliers[0].real) + 2 * x * TWO_PI) < 1e-6
        assert abs(fl.multipliers[0].imag) == 0
        if abs(x) > 1e-6:
            assert fl.stable is (x > 0)
    for kind in (PointKind.FP, PointKind.ST):
        pc, sp = _located(fam, kind)
        u = pc.branch.points[sp.index].u
        assert abs(c.param_dict(u)["lam"]) < 1e-8 and abs(c.output("mean_x", u)) < 1e-6
    assert [s.reason.name for s in piece.branch.stops] == ["BOX", "BOX"]


@pytest.mark.parametrize("system, start, box, direction, kind, at", [
    (pd_system, -0.5, (-0.6, 0.5), "both", PointKind.PD, 0.125),
    (ns_system, 0.1, (-0.1, 0.1), -1, PointKind.NS, 0.0)], ids=["PD", "NS"])
def test_period_doubling_and_neimark_sacker(system, start, box, direction, kind, at):
    sysm = system()
    par = sysm.parameter_names[0]
    fam = continue_family(sysm, {par: start}, par, box, direction, SMOOTH)
    assert fam.failures == [] and len(fam.pieces) == 1
    piece = fam.pieces[0]
    c = piece.continuation
    for pt, fl in zip(piece.branch.points, piece.floquet()):
        q = c.param_dict(pt.u)[par]
        if kind is PointKind.PD:
            want = -np.exp(TWO_PI * np.linalg.eigvals(np.array([[q, 0.5], [-0.5, -2.0]])))
        else:
            want = np.exp(TWO_PI * np.linalg.eigvals(np.array([[0.0, 1.0], [-2.0, -q]])))
        np.testing.assert_allclose(fl.multipliers, _sorted(want), rtol=0, atol=1e-8)
        if abs(q - at) > 1e-6:
            assert fl.stable is (q < at if kind is PointKind.PD else q > at)
    for k in (kind, PointKind.ST):
        pc, sp = _located(fam, k)
        assert abs(c.param_dict(pc.branch.points[sp.index].u)[par] - at) < 1e-8
    assert not fam.specials(PointKind.PD if kind is PointKind.NS else PointKind.NS)
    assert not fam.specials(PointKind.FP)


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("kwargs, match", [
    (dict(parameter="mu"), "'mu' is not a parameter of vds"),
    (dict(start={"eps": 0.3, "alpha": ALPHA}), "'phi' is missing"),
    (dict(start={"eps": 0.3, "alpha": ALPHA, "phi": PHI, "k": 1}), "'k' is unknown"),
    (dict(box=(0.4, 0.5)), "outside the box"),
    (dict(box=(0.5, 0.2)), "lo < hi"),
    (dict(box=(0.2, float("nan"))), "finite"),
    (dict(box="ab"), "two numbers"),
    (dict(direction=0), "direction"),
    (dict(offset=0.5), "offset"),
])
def test_bad_family_input(kwargs, match):
    args = dict(system=VDS, start={"eps": 0.3, "alpha": ALPHA, "phi": PHI}, parameter="eps",
                box=(0.2, 0.9), direction=1)
    args.update(kwargs)
    with pytest.raises(FamilyError, match=match) as info:
        continue_family(**args)
    assert "\n" not in str(info.value)


def test_a_failed_multiplier_is_never_stable():
    assert stability_fields(Floquet.failed("grazing")) == {"stable": "", "max_multiplier": ""}
    assert stability_fields(None) == {"stable": "", "max_multiplier": ""}


GOOD = """problem: fam
fixed: {alpha: 0.456}
families:
  - name: f
    parameter: eps
    start: {eps: 0.3, phi: 2*pi/3}
    box: [0.2, 0.9]
"""


@pytest.mark.parametrize("edit, line, key, match", [
    (("fixed: {alpha: 0.456}", "fixed: {alpha: 0.456, eps: 0.3}"), 5, "families[0].parameter",
     "eps is fixed (fixed.eps, line 2)"),
    (("parameter: eps", "parameter: mu"), 5, "families[0].parameter", "unknown parameter 'mu'"),
    (("box: [0.2, 0.9]", "box: [0.2, 1.5]"), 7, "families[0].box[1]", "outside its domain"),
    (("box: [0.2, 0.9]", "box: [0.4, 0.9]"), 6, "families[0].start.eps", "outside the box"),
    (("start: {eps: 0.3, phi: 2*pi/3}", "start: {eps: 0.3}"), 6, "families[0].start",
     "needs a value for phi"),
    (("start: {eps: 0.3, phi: 2*pi/3}", "start: {eps: 0.3, alpha: 0.4, phi: 1}"), 6,
     "families[0].start.alpha", "given in fixed (line 2) and in the start"),
    (("problem: fam", "problem: fam\nplane: {x: {name: phi, min: 0, max: 1}, "
      "y: {name: eps, min: 0.1, max: 0.9}}"), 2, "plane", "has no 'plane'"),
    (("    box: [0.2, 0.9]", "    box: [0.2, 0.9]\n    direction: sideways"), 8,
     "families[0].direction", "is not one of"),
])
def test_bad_family_run_files(tmp_path, edit, line, key, match):
    path = tmp_path / "f.yaml"
    path.write_text(GOOD.replace(*edit))
    with pytest.raises(VdbvpError) as info:
        load_run(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: line {line}: {key}: "), msg
    assert match in msg, msg


def test_the_good_run_file_loads(tmp_path):
    path = tmp_path / "f.yaml"
    path.write_text(GOOD)
    cfg = load_run(path)
    (spec,) = cfg.families
    assert spec.start == {"alpha": 0.456, "eps": 0.3, "phi": pytest.approx(PHI, abs=1e-15)}
    assert spec.box == (0.2, 0.9) and spec.direction == "both" and spec.parameter == "eps"


# ------------------------------------------------- the problem file, end to end
@pytest.fixture(scope="module")
def family_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("family") / "out"
    p = subprocess.run([sys.executable, "-m", "vdbvp.app.cli", "run", "problems/family-eps.yaml",
                        "--out", str(out), "--quiet"], cwd=ROOT, capture_output=True, text=True,
                       timeout=900)
    assert p.returncode == 0, p.stderr
    rec = json.loads((out / "run.json").read_text())
    with open(out / "eps.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return out, rec, rows, p.stdout


@pytest.mark.slow
def test_family_eps_crosses_cs3_cs1_and_ad1(family_run):
    out, rec, rows, stdout = family_run
    (fam,) = rec["families"]
    assert rec["status"] == "complete" and fam["failures"] == []
    want = [("CS", type_change(0.3, 0.42)), ("CS", type_change(0.7, 0.75)),
            ("AS", ad1_closed_form())]
    got = [(w["type"], w["eps"]) for w in fam["switches"]]
    assert [k for k, _ in got] == [k for k, _ in want]
    for (_, e), (_, ref) in zip(got, want):
        assert abs(e - ref) < 1e-8, (e, ref)
    assert abs(want[2][1] - type_change(0.85, 0.9, 30)) < 1e-7       # the oracle agrees
    assert [p["signature"] for p in fam["pieces"]][0] == ["I4", "I3"]
    assert "switches: CS at eps = 0.3677041716" in stdout
    for k, ty in enumerate(("E6", "E4", "E3", "E1")):
        mine = [r for r in rows if int(r["piece"]) == k]
        for r in mine[1:-1:7]:
            assert oracle_type(float(r["eps"])) == ty, (k, r["eps"])


@pytest.mark.slow
def test_family_eps_outputs_and_stability(family_run):
    out, rec, rows, _ = family_run
    worst = 0.0
    for r in rows[::5]:
        ref = oracle.periodic_orbit(float(r["eps"]), ALPHA, PHI)
        worst = max(worst, abs(float(r["mean_velocity"]) - ref["mean_velocity"]))
    assert worst < 1e-9, worst
    # stable everywhere; unknown only at the tangency seen from E3, where a segment
    # vanishes at a fold in eps (one CSV row per label: FP and AS, at one point)
    assert {r["stable"] for r in rows if not r["label"]} == {"true"}
    unknown = [r for r in rows if r["stable"] == ""]
    assert {r["label"] for r in unknown} == {"AS", "FP"}
    assert all(r["max_multiplier"] == "" for r in unknown)
    assert all(abs(float(r["eps"]) - ad1_closed_form()) < 1e-8 for r in unknown)
    for r in rows:
        mu = r["max_multiplier"]
        if int(r["piece"]) == 0 and r["label"] != "CS":
            assert abs(float(mu) - e6_multiplier(float(r["eps"]))) < 1e-8
        elif int(r["piece"]) > 0 and mu != "":
            assert float(mu) < 1e-12
    # the files
    (fam,) = rec["families"]
    for k, p in enumerate(fam["pieces"]):
        data = read_branch(out / "family-eps.h5", f"eps/piece{k}")
        lo, hi = p["rows"]
        np.testing.assert_array_equal(data.column("eps"), [float(r["eps"])
                                                           for r in rows[lo: hi + 1]])
    png = (out / "family-eps.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
