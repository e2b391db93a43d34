"""The reproduction of the paper (vdbvp.audit): verdicts, claims and the whole run.

* The verdict logic: every combination of (ours vs paper, ours vs check).
* Each claim function on tiny synthetic run folders written here from the oracle:
  with the real oracle every check agrees; with a wrong oracle (monkeypatched)
  every verdict turns into CHECK DISAGREES; a corrupted value of ours is caught.
* Slow: `vdbvp reproduce` as a user runs it, then every claim re-checked here
  against the oracle itself (this file computes the oracle values; the table's
  verdicts are compared with what these values imply, never taken as truth).
"""

import csv
import json
import math
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage
from scipy.optimize import brentq

from vdbvp.audit import figures, reproduce, vds_oracle as oracle
from vdbvp.audit.claims import (Claim, Verdict, VsCheck, VsPaper, numeric_claim,
                                printed_precision, verdict)
from vdbvp.audit.run_output import RunOutputError, read_run

ROOT = Path(__file__).resolve().parents[1]
PI = math.pi
ALPHA = 0.456


# --------------------------------------------------------------------------
# the verdict logic
# --------------------------------------------------------------------------
@pytest.mark.parametrize("vs_paper,vs_check,expected", [
    (VsPaper.MATCHES, VsCheck.AGREES, Verdict.AGREES),
    (VsPaper.DIFFERS, VsCheck.AGREES, Verdict.DIFFERS_FROM_PAPER),
    (VsPaper.MISPRINT, VsCheck.AGREES, Verdict.PAPER_MISPRINT),
    (VsPaper.MATCHES, VsCheck.DISAGREES, Verdict.CHECK_DISAGREES),
    (VsPaper.DIFFERS, VsCheck.DISAGREES, Verdict.CHECK_DISAGREES),
    (VsPaper.MISPRINT, VsCheck.DISAGREES, Verdict.CHECK_DISAGREES),
    (VsPaper.MATCHES, VsCheck.NONE, Verdict.UNCHECKED),
    (VsPaper.DIFFERS, VsCheck.NONE, Verdict.UNCHECKED),
    (VsPaper.MISPRINT, VsCheck.NONE, Verdict.UNCHECKED),
])
def test_verdict_uses_both_comparisons(vs_paper, vs_check, expected):
    assert verdict(vs_paper, vs_check) is expected
    c = Claim("c", "1", "1", "check", vs_paper, vs_check, "tol")
    assert c.verdict is expected and c.as_dict()["verdict"] == expected.value


def test_verdict_refuses_anything_else():
    with pytest.raises(TypeError):
        verdict(True, VsCheck.AGREES)
    with pytest.raises(TypeError):
        verdict(VsPaper.MATCHES, None)


def test_numeric_claims_use_the_printed_precision():
    assert printed_precision("0.7239") == 5e-5 and printed_precision("4") == 0.5
    ok = numeric_claim("c", "0.7239", 0.72392, 0.7239201, 1e-6, "oracle")
    assert ok.verdict is Verdict.AGREES
    off = numeric_claim("c", "0.7239", 0.7229985, 0.7229985, 1e-6, "oracle")
    assert off.verdict is Verdict.DIFFERS_FROM_PAPER
    bad = numeric_claim("c", "0.7239", 0.7239, 0.7230, 1e-6, "oracle")
    assert bad.verdict is Verdict.CHECK_DISAGREES
    assert numeric_claim("c", "0.7239", 0.7239, math.nan, 1e-6, "oracle").verdict \
        is Verdict.UNCHECKED
    with pytest.raises(ValueError):     # a check coarser than the paper confirms nothing
        numeric_claim("c", "0.7239", 0.7239, 0.7239, 1e-4, "oracle")


def test_only_the_fig4e_print_breaks_eq18():
    broken = [label for _, _, label, sig, _ in figures.PRINTED_SIGNATURES
              if figures.broken_link(sig)]
    assert broken == ["Fig. 4(e)"]
    assert figures.broken_link(("I4", "I3", "I2", "I7")) == ""
    assert "I5" in figures.broken_link(("I5", "I1", "I3"))


# --------------------------------------------------------------------------
# tiny synthetic run folders, written from the oracle
# --------------------------------------------------------------------------
def _orbit(name, eps, alpha, phi):
    o = oracle.periodic_orbit(eps, alpha, phi)
    return {"name": name, "parameters": {"eps": eps, "alpha": alpha, "phi": phi},
            "signature": oracle.triplets(o), "orbit_type": o["orbit_type"],
            "switch_times": o["switch_times"], "mean_velocity": o["mean_velocity"]}


def _margin_zero(what, p_of, a, b):
    """x in [a, b] where the oracle's margin named ``what`` vanishes, p = p_of(x)."""
    def g(x):
        return next(m.value for m in oracle.margins(*p_of(x)) if m.what == what)
    return brentq(g, a, b, xtol=1e-14)


def _v_zero(p_of, a, b):
    return brentq(lambda x: oracle.periodic_orbit(*p_of(x))["mean_velocity"], a, b, xtol=1e-14)


def _ad_eps(alpha, phi):
    """eps on the adding-sliding curve min h_b = 0: eps = R_b(eps), closed form."""
    c = alpha * math.cos(phi)
    return (c + math.sqrt(c * c + 1 - alpha * alpha)) / (1 - alpha * alpha)


def _ad_alpha(eps, phi):
    """alpha on min h_b = 0 at fixed eps (the smaller root)."""
    c = math.cos(phi)
    return (-c - math.sqrt(c * c - 1 + eps * eps)) / eps


def _branch(name, kind, pts, special=()):
    rows = [{"eps": e, "alpha": a, "phi": f, "mean_velocity":
             oracle.periodic_orbit(e, a, f)["mean_velocity"], "label": "", "step": k}
            for k, (e, a, f) in enumerate(pts)]
    sps = [{"type": lab, "eps": e, "alpha": a, "phi": f, "mean_velocity": 0.0, "step": 0}
           for lab, (e, a, f) in special]
    return {"name": name, "kind": kind, "csv": f"{name}.csv", "special_points": sps}, rows


def _grid(fixed, x, y, nx=4, ny=3):
    """A discovery record: oracle types on nx x ny cell centres."""
    xs = x[1] + (np.arange(nx) + 0.5) * (x[2] - x[1]) / nx
    ys = y[1] + (np.arange(ny) + 0.5) * (y[2] - y[1]) / ny
    T = np.array([[oracle.periodic_orbit(**dict(fixed, **{x[0]: xi, y[0]: yj}))["orbit_type"]
                   for xi in xs] for yj in ys], dtype=object)
    regions = []
    for t in sorted(set(T.ravel())):
        lab, n = ndimage.label(T == t)
        for k in range(1, n + 1):
            j, i = np.argwhere(lab == k)[0]
            regions.append({"type": t, "cells": int(np.sum(lab == k)), "x": xs[i], "y": ys[j]})
    cell = (xs[1] - xs[0]) * (ys[1] - ys[0])
    areas = {t: float(np.sum(T == t) * cell) for t in set(T.ravel())}
    return {"xs": list(xs), "ys": list(ys), "types": T.tolist(), "regions": regions,
            "areas": areas, "unexplained": [], "grid": [nx, ny], "verify": [nx, ny]}


def _write(folder, record, branches=()):
    folder.mkdir(parents=True, exist_ok=True)
    record = dict(record, branches=[b for b, _ in branches])
    for b, rows in branches:
        with open(folder / b["csv"], "w", newline="") as f:
            w = csv.DictWriter(f, ["eps", "alpha", "phi", "mean_velocity", "label", "step"])
            w.writeheader()
            w.writerows(rows)
    (folder / "run.json").write_text(json.dumps(record))


def _plane(x, y):
    return {"x": {"name": x[0], "min": x[1], "max": x[2]},
            "y": {"name": y[0], "min": y[1], "max": y[2]}}


def _panels(out, fig, panels, x, y, branches=None):
    _write(out / fig, {"panels": [{"name": k, "dir": k, "fixed": f} for k, f in panels]})
    for k, fixed in panels:
        _write(out / fig / k, {"plane": _plane(x, y), "fixed": fixed,
                               "discovery": _grid(fixed, x, y)}, (branches or {}).get(k, ()))


def write_synthetic(out: Path) -> None:
    _write(out / "fig2", {"orbits": [_orbit("fig2", 0.6, ALPHA, 2 * PI / 3)]})
    _write(out / "fig4", {"orbits": [_orbit(k, e, ALPHA, f) for k, e, f in (
        ("a", 0.8, PI), ("b", 0.8, 0.0), ("c", 0.8, 2 * PI / 3), ("d", 0.6, 2 * PI / 3),
        ("e", 0.6, 5 * PI / 3), ("f", 0.2, 2 * PI / 3))]})
    x, y = ("phi", 0.0, 2 * PI), ("eps", 0.5, 0.99)
    cs1 = [(_margin_zero("h_b at the end of a forward slip",
                         lambda e, f=f: (e, ALPHA, f), 0.68, 0.76), ALPHA, f)
           for f in np.linspace(1.95, 2.2, 5)]
    ad1 = [(_ad_eps(ALPHA, f), ALPHA, f) for f in np.linspace(2.9, 3.4, 5)]
    _write(out / "fig3", {"plane": _plane(x, y), "fixed": {"alpha": ALPHA},
                          "discovery": _grid({"alpha": ALPHA}, x, y)},
           [_branch("cs1", "crossing_sliding", cs1), _branch("ad1", "adding_sliding", ad1)])
    fig5 = {k: [_branch("ad1", "adding_sliding", [(_ad_eps(a, f), a, f) for f in
                                                   np.linspace(2.9, 3.4, 5)])]
            for k, a in (("a", 0.2), ("b", 0.45), ("c", 0.7))}
    _panels(out, "fig5", [("a", {"alpha": 0.2}), ("b", {"alpha": 0.45}), ("c", {"alpha": 0.7})],
            x, y, fig5)
    ss1 = [(_margin_zero("h_b at the end of a forward slip",
                         lambda e, a=a: (e, a, 2 * PI / 3), 0.86, 0.92), a, 2 * PI / 3)
           for a in np.linspace(0.86, 0.98, 5)]
    _panels(out, "fig6", [("a", {"phi": PI / 3}), ("b", {"phi": 2 * PI / 3}),
                          ("c", {"phi": 4 * PI / 3})], ("eps", 0.3, 0.99), ("alpha", 0.0, 1.0),
            {"b": [_branch("ss1", "switching_sliding", ss1)]})
    ad7 = [(0.8, _ad_alpha(0.8, f), f) for f in np.linspace(2.9, 3.4, 5)]
    _panels(out, "fig7", [("a", {"eps": 0.4}), ("b", {"eps": 0.6}), ("c", {"eps": 0.8})],
            ("phi", 0.0, 2 * PI), ("alpha", 0.0, 1.0),
            {"c": [_branch("ad1", "adding_sliding", ad7)]})
    thr = _margin_zero("h_b at the end of a forward slip", lambda e: (e, ALPHA, PI / 2), 0.7, 0.75)
    zd = [(e, ALPHA, _v_zero(lambda f, e=e: (e, ALPHA, f), 1.0, 1.6))    # E4, past the kink
          for e in (0.4266, 0.4268, 0.4270, 0.4272, 0.4274, 0.45, 0.5, 0.6)]
    _write(out / "fig8", {"plane": _plane(x, ("eps", 0.001, 0.999)), "fixed": {"alpha": ALPHA}},
           [_branch("zd1", "zero_drift", zd, [("CS", (thr, ALPHA, PI / 2))])])
    _write(out / "fig9", {"orbits": [_orbit("a", 0.5, ALPHA, PI / 2),
                                     _orbit("b", 0.5, ALPHA, 3 * PI / 2),
                                     _orbit("c", 0.4271, ALPHA, 1.1121)]})
    athr = _margin_zero("h_b at the end of a forward slip", lambda a: (0.6, a, PI / 2), 0.1, 0.3)
    left = [(0.6, a, _v_zero(lambda f, a=a: (0.6, a, f), 1.1, 1.5)) for a in (0.7, 0.8, 0.9, 1.0)]
    right = [(0.6, a, _v_zero(lambda f, a=a: (0.6, a, f), 1.1 + PI, 1.5 + PI))
             for a in (0.7, 0.8, 0.9, 1.0)]
    _write(out / "fig10", {"plane": _plane(("phi", 0, 2 * PI), ("alpha", 0, 1)),
                           "fixed": {"eps": 0.6}},
           [_branch("zd1", "zero_drift", left), _branch("zd2", "zero_drift", right),
            _branch("zd3", "zero_drift", [(0.6, a, PI / 2) for a in (0.0, 0.1, 0.2)],
                    [("CS", (0.6, athr, PI / 2))])])


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    out = tmp_path_factory.mktemp("synthetic")
    write_synthetic(out)
    return out


def _claims(out):
    return {c.claim: c for f in figures.CLAIMS for c in f(out, 1)}


def test_each_figure_reads_only_the_runs_it_declares(synthetic, monkeypatch):
    """reproduce starts a figure's claims once the runs of figures.READS are written:
    a claim that read another run could find it missing or stale."""
    reads, real = [], figures.read_run
    monkeypatch.setattr(figures, "read_run", lambda path: reads.append(path.name) or real(path))
    for fig in figures.CLAIMS:
        reads.clear()
        fig(synthetic, 1)
        assert reads and set(reads) <= set(figures.READS[fig]), (fig.__name__, reads)


# what the synthetic outputs must give against the paper (the rest is tiny-grid noise)
SYNTHETIC_VS_PAPER = {
    "Fig. 2 signature (E4)": VsPaper.MATCHES,
    "Fig. 4(e) signature (E5)": VsPaper.MISPRINT,
    "Fig. 4(f) signature (E6)": VsPaper.MATCHES,
    "Fig. 3: curves (cs crossing, ad adding sliding)": VsPaper.DIFFERS,    # 2 of the 6
    "Fig. 6(b): a switching-sliding curve ss1 (E1 | E4)": VsPaper.MATCHES,
    "Sec. 4.2: eps above which drift is forward exactly for phi in (pi/2, 3pi/2)":
        VsPaper.DIFFERS,
    "Fig. 10 (eps = 0.6): backward for phi in (0, 1.2795), any alpha": VsPaper.MATCHES,
    "Fig. 10 (eps = 0.6): forward for phi in (pi/2, 4.4211), any alpha": VsPaper.MATCHES,
    "Fig. 10 (eps = 0.6): alpha below which drift is forward exactly for phi in "
    "(pi/2, 3pi/2)": VsPaper.DIFFERS,
    "Fig. 9(a) eps 0.5, phi pi/2: forward": VsPaper.MATCHES,
    "Fig. 9(c): (eps, phi) = (0.4271, 1.1121) has zero drift": VsPaper.MATCHES,
}


def test_synthetic_outputs_agree_with_the_oracle(synthetic):
    rows = _claims(synthetic)
    assert len(rows) == 33
    bad = {k: (c.check, c.ours) for k, c in rows.items() if c.vs_check is not VsCheck.AGREES}
    assert not bad
    for k, want in SYNTHETIC_VS_PAPER.items():
        assert rows[k].vs_paper is want, (k, rows[k])


def _fake_orbit(real):
    """Wrong values: the orbit of other parameters, types permuted, drift reversed."""
    perm = {"E1": "E2", "E2": "E3", "E3": "E4", "E4": "E5", "E5": "E6", "E6": "E1"}

    def fake(eps, alpha, phi):
        o = dict(real(1.05 * eps, alpha, phi + 0.05))
        o["orbit_type"] = perm.get(o["orbit_type"], o["orbit_type"])
        o["mean_velocity"] = -o["mean_velocity"]
        return o
    return fake


def test_a_wrong_oracle_turns_every_verdict(synthetic, monkeypatch):
    monkeypatch.setattr(oracle, "periodic_orbit", _fake_orbit(oracle.periodic_orbit))
    rows = _claims(synthetic)
    assert len(rows) == 33
    assert {k: c.verdict for k, c in rows.items() if c.verdict is not Verdict.CHECK_DISAGREES} \
        == {}


def _edit_json(path, change):
    d = json.loads(path.read_text())
    change(d)
    path.write_text(json.dumps(d))


@pytest.mark.parametrize("what,edit,claim", [
    ("a switch time", lambda d: d["orbits"][0]["switch_times"].__setitem__(
        0, d["orbits"][0]["switch_times"][0] + 1e-6),
     ("fig2", "Fig. 2 signature (E4)")),
    ("a grid cell", lambda d: d["discovery"]["types"][0].__setitem__(
        0, "E3" if d["discovery"]["types"][0][0] != "E3" else "E6"),
     ("fig6/a", "Fig. 6(a), phi = pi/3: E2 exists, E1 does not")),
    ("a threshold", lambda d: d["branches"][0]["special_points"][0].__setitem__(
        "eps", d["branches"][0]["special_points"][0]["eps"] + 1e-5),
     ("fig8", "Sec. 4.2: eps above which drift is forward exactly for phi in (pi/2, 3pi/2)")),
    ("a mean velocity", lambda d: d["orbits"][1].__setitem__("mean_velocity", -0.07287),
     ("fig9", "Fig. 9(b) eps 0.5, phi 3pi/2: backward")),
])
def test_a_wrong_value_of_ours_is_caught(synthetic, tmp_path, what, edit, claim):
    import shutil
    out = tmp_path / "s"
    shutil.copytree(synthetic, out)
    _edit_json(out / claim[0] / "run.json", edit)
    fig = {"fig2": figures.signatures, "fig6/a": figures.fig6, "fig8": figures.sec42,
           "fig9": figures.fig9}[claim[0]]
    rows = {c.claim: c for c in fig(out, 1)}
    assert rows[claim[1]].verdict is Verdict.CHECK_DISAGREES, rows[claim[1]]


def test_a_curve_off_its_bifurcation_is_caught(synthetic, tmp_path):
    import shutil
    out = tmp_path / "s"
    shutil.copytree(synthetic, out)
    p = out / "fig3" / "ad1.csv"
    rows = list(csv.DictReader(open(p)))
    for r in rows:
        r["eps"] = str(float(r["eps"]) + 0.01)
    with open(p, "w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    c = figures.fig3(out, 1)[1]
    assert c.verdict is Verdict.CHECK_DISAGREES and "ad1" in c.check


def test_the_reader_is_tolerant_and_loud(synthetic, tmp_path, monkeypatch):
    import shutil
    out = tmp_path / "s"
    shutil.copytree(synthetic, out)
    # the lead may rename "type" to "kind" in special points and add CSV columns
    _edit_json(out / "fig8" / "run.json", lambda d: d["branches"][0]["special_points"][0]
               .__setitem__("kind", d["branches"][0]["special_points"][0].pop("type")))
    p = out / "fig8" / "zd1.csv"
    text = p.read_text().splitlines()
    p.write_text("\n".join([text[0] + ",status"] + [t + ",ok" for t in text[1:]]) + "\n")
    run = read_run(out / "fig8")
    assert run.branches[0].special_points[0].label == "CS" and len(run.branches[0].points) == 8
    (out / "fig9" / "run.json").unlink()
    with pytest.raises(RunOutputError, match="fig9/run.json"):
        read_run(out / "fig9")
    monkeypatch.setattr(figures, "CLAIMS", (figures.signatures, figures.fig9))
    rows = reproduce.claims(out, 1)
    lost = [c for c in rows if c.ours == "unreadable"]
    assert len(rows) == 8 and len(lost) == 1
    assert lost[0].verdict is Verdict.UNCHECKED and "fig9" in lost[0].note


def test_the_report_counts_every_verdict(synthetic):
    rows = figures.signatures(synthetic, 1) + [
        Claim("x | y", "1", "2", "-", VsPaper.DIFFERS, VsCheck.NONE, "-", "no check"),
        Claim("z", "1", "1", "oracle 2", VsPaper.MATCHES, VsCheck.DISAGREES, "1e-9")]
    text = reproduce.report(rows, {"fig2": 1.0, "_claims": 2.0, "_total": 3.0}, 1, "test")
    assert reproduce.summary(rows) in text
    assert text.count("\n| ") == len(rows) + 1       # the header and one line per claim
    assert "paper misprint" in text and "x \\| y" in text
    assert "9 claims: 6 agrees, 0 differs from paper, 1 paper misprint, 1 CHECK DISAGREES, " \
        "1 unchecked" in text


# --------------------------------------------------------------------------
# slow: the whole reproduction, each claim re-checked against the oracle here
# --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def repro(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    r = subprocess.run([sys.executable, "-m", "vdbvp", "reproduce", "--out", str(out),
                        "--workers", "2"], cwd=ROOT, capture_output=True, text=True,
                       timeout=3600)
    assert r.returncode in (0, 1), r.stderr[-3000:]      # 1: some check disagrees
    data = json.loads((out / "reproduction.json").read_text())
    return {"out": out, "rows": {c["claim"]: c for c in data["claims"]},
            "times": data["times"], "rc": r.returncode, "stderr": r.stderr}


def _json(p):
    return json.loads(Path(p).read_text())


def _csv(p):
    with open(p) as f:
        return [{k: v for k, v in r.items()} for r in csv.DictReader(f)]


def _expected(paper_ok, check_ok) -> str:
    """The verdict (as written in reproduction.json) that the two comparisons imply."""
    return verdict(VsPaper.MATCHES if paper_ok else VsPaper.DIFFERS,
                   VsCheck.AGREES if check_ok else VsCheck.DISAGREES).value


@pytest.mark.slow
def test_signatures_recomputed(repro):
    printed = {p[2]: p for p in figures.PRINTED_SIGNATURES}
    for label, (run, name, _, sig, typ) in printed.items():
        o = next(o for o in _json(repro["out"] / run / "run.json")["orbits"] if o["name"] == name)
        p = o["parameters"]
        ref = oracle.periodic_orbit(p["eps"], p["alpha"], p["phi"])
        assert o["signature"] == oracle.triplets(ref) and o["orbit_type"] == ref["orbit_type"]
        np.testing.assert_allclose(o["switch_times"], ref["switch_times"], atol=1e-9)
        row = repro["rows"][f"{label} signature ({typ})"]
        want = "paper misprint" if label == "Fig. 4(e)" else "agrees"
        assert tuple(o["signature"]) == sig or label == "Fig. 4(e)"
        assert row["verdict"] == want


GRIDS = [("fig3", "Fig. 3: regions / stick-slip types (alpha = 0.456)")] + \
    [(f"fig5/{k}", None) for k in "abc"] + [(f"fig6/{k}", None) for k in "abc"] + \
    [(f"fig7/{k}", None) for k in "abc"]


@pytest.mark.slow
@pytest.mark.parametrize("folder", [g for g, _ in GRIDS])
def test_type_grids_recomputed(repro, folder):
    """64 random cells of each verify grid: the runner's type is the oracle's."""
    rec = _json(repro["out"] / folder / "run.json")
    d, plane = rec["discovery"], rec["plane"]
    rng = np.random.default_rng(zlib.crc32(folder.encode()))
    T = np.array(d["types"], dtype=object)
    for j, i in zip(rng.integers(0, T.shape[0], 64), rng.integers(0, T.shape[1], 64)):
        p = dict(rec["fixed"], **{plane["x"]["name"]: d["xs"][i], plane["y"]["name"]: d["ys"][j]})
        assert T[j, i] == oracle.periodic_orbit(p["eps"], p["alpha"], p["phi"])["orbit_type"], p


@pytest.mark.slow
def test_region_claims_recomputed(repro):
    """The paper's region statements, read off the (oracle-checked) grids here."""
    out, rows = repro["out"], repro["rows"]
    def grid(f):
        return np.array(_json(out / f / "run.json")["discovery"]["types"], dtype=object)
    T = grid("fig3")
    n = sum(ndimage.label(T == t)[1] for t in set(T.ravel()))
    assert rows[GRIDS[0][1]]["verdict"] == _expected((n, len(set(T.ravel()))) == (8, 6), True)
    area = {k: {t: int(np.sum(grid(f"fig5/{k}") == t)) for t in oracle.ORBIT_TYPES.values()}
            for k in "abc"}
    for t, trend in (("E3", -1), ("E6", -1), ("E1", 1), ("E2", 1), ("E4", 1), ("E5", 1)):
        a = [area[k][t] for k in "abc"]
        ok = all(trend * (y - x) > 0 for x, y in zip(a, a[1:]))
        word = "shrinks" if trend < 0 else "expands"
        assert rows[f"Fig. 5: region {t} {word} as alpha = 0.2, 0.45, 0.7"]["verdict"] \
            == _expected(ok, True)
    present = {f: set(grid(f).ravel()) for f in ("fig6/a", "fig6/b", "fig6/c", "fig7/a", "fig7/b")}
    assert "E2" in present["fig6/a"] and "E1" not in present["fig6/a"]
    assert "E1" in present["fig6/b"] and "E1" in present["fig6/c"]
    assert not {"E1", "E2"} & present["fig7/a"] and {"E1", "E2"} <= present["fig7/b"]
    for k in ("Fig. 6(a), phi = pi/3: E2 exists, E1 does not", "Fig. 6(b), phi = 2pi/3: E1 exists",
              "Fig. 6(c), phi = 4pi/3: E1 exists", "Fig. 7(a), eps = 0.4: no E1, no E2",
              "Fig. 7(b), eps = 0.6: E1 and E2 appear"):
        assert rows[k]["verdict"] == "agrees", rows[k]


def _branches(out, folder):
    rec = _json(out / folder / "run.json")
    return rec, [(b, _csv(out / folder / b["csv"])) for b in rec["branches"]]


def _margin_at(r):
    p = (float(r["eps"]), float(r["alpha"]), float(r["phi"]))
    return min(oracle.margins(*p), key=lambda m: abs(m.value))


@pytest.mark.slow
@pytest.mark.parametrize("folder", ["fig3", "fig5/a", "fig5/b", "fig5/c", "fig8", "fig10"])
def test_curves_are_their_bifurcation(repro, folder):
    """At 3 points of every curve (other points than the audit's), the oracle's
    vanishing margin is the curve's kind."""
    _, brs = _branches(repro["out"], folder)
    for b, rows in brs:
        for r in (rows[len(rows) // 4], rows[len(rows) // 2], rows[3 * len(rows) // 4]):
            m = _margin_at(r)
            assert m.kind == b["kind"] and abs(m.value) < 1e-9, (b["name"], r, m)


@pytest.mark.slow
@pytest.mark.parametrize("folder", ["fig6/b", "fig7/b", "fig7/c"])
def test_panel_curves_are_their_bifurcation(repro, folder):
    _, brs = _branches(repro["out"], folder)
    for b, rows in brs:
        for r in rows[len(rows) // 10: 9 * len(rows) // 10: max(len(rows) // 10, 1)]:
            m = _margin_at(r)
            assert m.kind == b["kind"] and abs(m.value) < 1e-9, (b["name"], r, m)


@pytest.mark.slow
def test_curve_claims_follow_the_oracle(repro):
    rows = repro["rows"]
    assert rows["Fig. 3: curves (cs crossing, ad adding sliding)"]["verdict"] == "agrees"
    assert rows["Fig. 5 (a)-(c): every curve is a sliding bifurcation of its kind"]["verdict"] \
        == "agrees"
    _, brs = _branches(repro["out"], "fig6/b")
    ss = [(b, r) for b, r in brs if b["kind"] == "switching_sliding"]
    assert len(ss) == 1
    r = ss[0][1][len(ss[0][1]) // 2]
    assert _margin_at(r).kind == "switching_sliding"
    # the two sides at the middle point, offset in eps
    p = {k: float(r[k]) for k in ("eps", "alpha", "phi")}
    sides = {oracle.periodic_orbit(p["eps"] + s, p["alpha"], p["phi"])["orbit_type"]
             for s in (-1e-3, 1e-3)}
    assert sides == {"E1", "E4"}
    assert rows["Fig. 6(b): a switching-sliding curve ss1 (E1 | E4)"]["verdict"] == "agrees"


def _bisect(f, a, b):
    fa = f(a)
    for _ in range(50):
        m = 0.5 * (a + b)
        a, b = (m, b) if f(m) == fa else (a, m)
    return 0.5 * (a + b)


@pytest.mark.slow
def test_numbers_recomputed(repro):
    out, rows = repro["out"], repro["rows"]
    def typ(*p):
        return oracle.periodic_orbit(*p)["orbit_type"]
    def vbar(*p):
        return oracle.periodic_orbit(*p)["mean_velocity"]
    cases = {   # claim -> (ours from the run outputs, oracle value computed here, printed)
        "Sec. 4.2: eps above which drift is forward exactly for phi in (pi/2, 3pi/2)":
            (min(s["eps"] for b in _json(out / "fig8/run.json")["branches"]
                 for s in b["special_points"] if abs(s["phi"] - PI / 2) < 1e-6
                 and s.get("kind", s.get("type")) == "CS"),
             _bisect(lambda e: typ(e, ALPHA, PI / 2), 0.70, 0.75), 0.7239),
        "Fig. 10 (eps = 0.6): alpha below which drift is forward exactly for phi in "
        "(pi/2, 3pi/2)":
            (min(s["alpha"] for b in _json(out / "fig10/run.json")["branches"]
                 for s in b["special_points"] if abs(s["phi"] - PI / 2) < 1e-6
                 and s.get("kind", s.get("type")) == "CS"),
             _bisect(lambda a: typ(0.6, a, PI / 2), 0.1, 0.3), 0.2278),
    }
    lows = sorted(min(float(r["phi"]) for r in rs) for _, rs in _branches(out, "fig10")[1])
    cases["Fig. 10 (eps = 0.6): backward for phi in (0, 1.2795), any alpha"] = (
        min(x for x in lows if x < PI), brentq(lambda f: vbar(0.6, 1.0, f), 1.1, 1.5,
                                               xtol=1e-13), 1.2795)
    cases["Fig. 10 (eps = 0.6): forward for phi in (pi/2, 4.4211), any alpha"] = (
        min(x for x in lows if x > PI), brentq(lambda f: vbar(0.6, 1.0, f), 1.1 + PI, 1.5 + PI,
                                               xtol=1e-13), 4.4211)
    for claim, (ours, ref, printed) in cases.items():
        assert abs(ours - ref) < 1e-6, (claim, ours, ref)
        assert rows[claim]["verdict"] == _expected(abs(ours - printed) <= 5e-5, True)
    ph = brentq(lambda f: vbar(0.4271, ALPHA, f), 1.0, 1.3, xtol=1e-13)
    assert abs(ph - 1.1121) < 5e-5
    assert abs(float(rows["Fig. 9(c): (eps, phi) = (0.4271, 1.1121) has zero drift"]["ours"])
               - ph) < 1e-6
    for k, sign, claim in (("a", 1, "Fig. 9(a) eps 0.5, phi pi/2: forward"),
                           ("b", -1, "Fig. 9(b) eps 0.5, phi 3pi/2: backward")):
        o = next(o for o in _json(out / "fig9/run.json")["orbits"] if o["name"] == k)
        ref = vbar(*(o["parameters"][n] for n in ("eps", "alpha", "phi")))
        assert abs(o["mean_velocity"] - ref) < 1e-9 and sign * ref > 0
        assert rows[claim]["verdict"] == "agrees"


@pytest.mark.slow
def test_progression_bands_recomputed(repro):
    """The oracle's drift in (pi/2, pi) and (3pi/2, 2pi) at points other than the
    audit's, and no point of our zero-drift curves there."""
    for ph in (1.7, 2.2, 2.9):
        for e in (0.05, 0.3, 0.55, 0.8, 0.97):
            assert oracle.periodic_orbit(e, ALPHA, ph)["mean_velocity"] > 0
            assert oracle.periodic_orbit(e, ALPHA, ph + PI)["mean_velocity"] < 0
    phis = [float(r["phi"]) % (2 * PI) for _, rs in _branches(repro["out"], "fig8")[1]
            for r in rs]
    assert not [p for p in phis if PI / 2 + 1e-9 < p < PI - 1e-9
                or 3 * PI / 2 + 1e-9 < p < 2 * PI - 1e-9]
    row = repro["rows"]["Sec. 4.2: forward for phi in (pi/2, pi), backward in (3pi/2, 2pi), "
                        "any eps"]
    assert row["verdict"] == "agrees"


@pytest.mark.slow
def test_table_exit_status_and_times(repro):
    rows = repro["rows"]
    assert len(rows) == 33
    assert (repro["out"] / "reproduction.md").read_text().count("\n| ") == len(rows) + 1
    disagree = [k for k, r in rows.items() if r["verdict"] == "CHECK DISAGREES"]
    assert repro["rc"] == (1 if disagree else 0)
    t = repro["times"]
    assert {"fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10"} <= set(t)
    assert t["_total"] > t["_claims"] > 0


@pytest.mark.slow
def test_no_check_disagrees(repro):
    assert not [k for k, r in repro["rows"].items() if r["verdict"] == "CHECK DISAGREES"]


def test_reproduce_refuses_a_file_as_out_before_any_work(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    r = subprocess.run([sys.executable, "-m", "vdbvp", "reproduce", "--out", str(f)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "is a file" in r.stderr
    assert f.read_text() == "x"


def test_a_curve_across_the_wrap_of_phi_is_sampled_right(synthetic):
    """A CSV may wrap phi into [0, 2 pi): a steep curve through phi = 0 keeps its
    direction (so its normal), and ad2 through phi = 0 is checked either way."""
    from vdbvp.audit import checks
    from vdbvp.audit.run_output import Branch, Point
    run = read_run(synthetic / "fig3")
    steep = Branch("x", "zero_drift", tuple(
        Point(0.6 + 0.01 * k, ALPHA, (-1) ** k * 1e-3 % (2 * PI), 0.0) for k in range(6)), ())
    assert np.max(np.abs(np.diff(checks.scaled_track(run, steep)[:, 0]))) < 1e-3
    fs = np.linspace(-0.25, 0.25, 9)
    pts = [(_ad_eps(ALPHA, f + PI), ALPHA, f) for f in fs]      # max h_f = 0: ad1's mirror
    for wrap in (False, True):
        b = Branch("ad2", "adding_sliding", tuple(
            Point(e, a, f % (2 * PI) if wrap else f, 0.0) for e, a, f in pts), ())
        samples = checks.sample_curve(run, b, 7)
        assert all(s.separates() and s.vanishes("adding_sliding") for s in samples), samples
