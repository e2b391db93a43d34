"""Sweeps: the run-file block, how slices are named and joined (on curves whose
answer is known by construction), and a tiny real sweep checked against its
planes run one by one."""
import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import MINI_SWEEP, assert_same_results, vdbvp_cli

ROOT = Path(__file__).resolve().parents[1]
from vdbvp.app.config import Axis, Plane, load_run
from vdbvp.app.discover import PlaneGeometry
from vdbvp.app.surfaces import (SliceCurve, join_points, join_surfaces, match_names,
                                slice_points)
from vdbvp.errors import VdbvpError

SWEEP_LINE = "sweep: {alpha: [0.42, 0.48]}"


def _load(tmp_path, text):
    f = tmp_path / "run.yaml"
    f.write_text(text)
    return load_run(f)


# ------------------------------------------------------------------ the run file
@pytest.mark.parametrize("old, new, line, needle", [
    (SWEEP_LINE, "sweep: {phi: [1, 2]}", 4, "sweep.phi: phi is a parameter of the plane; "
     "sweep a parameter that is fixed in the plane (alpha)"),
    (SWEEP_LINE, "sweep: {eps: [0.5]}", 4, "eps is a parameter of the plane"),
    ("fixed: {}", "fixed: {alpha: 0.3}", 3, "fixed.alpha: alpha is swept; remove it from fixed"),
    (SWEEP_LINE, "sweep: {alpha: [0.5, 0.4]}", 4, "the values of alpha must increase strictly"),
    (SWEEP_LINE, "sweep: {alpha: [0.4, 0.4]}", 4, "must increase strictly"),
    (SWEEP_LINE, "sweep: {alpha: [0.5, 1.5]}", 4, "alpha = 1.5 is outside its domain"),
    (SWEEP_LINE, "sweep: {alpha: [0.4], eps: [0.5]}", 4, "sweep one parameter"),
    (SWEEP_LINE, "sweep: {}", 4, "should be non-empty"),
    (SWEEP_LINE, "sweep: {alpha: []}", 4, "sweep.alpha: [] should be non-empty"),
    (SWEEP_LINE, "sweep: {alpha: 0.5}", 4, "give a list of values or {from: A, to: B, num: N}"),
    (SWEEP_LINE, "sweep: {beta: [1]}", 4, "sweep.beta: unknown parameter 'beta'"),
    (SWEEP_LINE, "sweep: {alpha: {from: 0, to: 1}}", 4, "sweep.alpha: 'num' is required"),
    (SWEEP_LINE, "sweep: {alpha: {from: 0, to: 1, num: 1}}", 4, "less than the minimum of 2"),
    (SWEEP_LINE, "sweep: {alpha: {from: 0, to: 1, num: 201}}", 4, "greater than the maximum"),
    (SWEEP_LINE, "sweep: {alpha: {from: 0, to: 2, num: 3}}", 4, "alpha = 2 is outside"),
    (SWEEP_LINE, "sweep: {alpha: {from: 0, to: 1, num: 3, by: 2}}", 4, "unknown key 'by'"),
])
def test_bad_sweeps_are_one_line_errors(tmp_path, old, new, line, needle):
    assert old in MINI_SWEEP
    with pytest.raises(VdbvpError) as exc:
        _load(tmp_path, MINI_SWEEP.replace(old, new))
    msg = str(exc.value)
    assert "\n" not in msg and needle in msg and msg.startswith(f"{tmp_path}/run.yaml: line "
                                                              f"{line}:"), msg


def test_a_sweep_needs_a_discover_plane(tmp_path):
    seeded = MINI_SWEEP.replace(
        "discover: {grid: [2, 2], verify: [4, 2], max_steps: 14}",
        "branches:\n  - {name: a, kind: crossing_sliding, start: {phi: 2, eps: 0.7},\n"
        "     locate: {parameter: eps, direction: up}}")
    with pytest.raises(VdbvpError, match="use discover instead of branches"):
        _load(tmp_path, seeded)
    panels = MINI_SWEEP + "panels:\n  - {name: a, fixed: {eps: 0.5}}\n"
    with pytest.raises(VdbvpError, match="panels and a sweep do not mix"):
        _load(tmp_path, panels)


def test_a_range_gives_evenly_spaced_values(tmp_path):
    cfg = _load(tmp_path, MINI_SWEEP.replace(SWEEP_LINE,
                                             "sweep: {alpha: {from: 0.05, to: 0.95, num: 19}}"))
    assert cfg.sweep.parameter == "alpha"
    assert cfg.sweep.values == pytest.approx([0.05 * k for k in range(1, 20)], abs=1e-15)
    assert cfg.sweep.values[7] == 0.4                     # not 0.39999999999999997
    s = cfg.for_slice(7)
    assert s.fixed == {"alpha": 0.4} and s.sweep is None and s.problem == "mini-alpha-08"


def test_a_periodic_range_that_wraps_onto_itself_is_refused(tmp_path):
    text = MINI_SWEEP.replace(SWEEP_LINE, "sweep: {phi: {from: 0, to: 2*pi, num: 3}}") \
        .replace("x: {name: phi, min: 1.9, max: 2.3}", "x: {name: alpha, min: 0.3, max: 0.5}")
    with pytest.raises(VdbvpError, match="must increase strictly"):
        _load(tmp_path, text)                 # 2 pi is phi = 0 again


# ---------------------------------------------------- naming and joining slices
@pytest.fixture(scope="module")
def geometry(vds):
    return PlaneGeometry(Plane(Axis("phi", 0.0, 2 * math.pi), Axis("eps", 0.001, 0.999)), vds)


def _line(eps, n=30, lo=0.5, hi=5.5):
    x = np.linspace(lo, hi, n)
    return x, np.full(n, eps)


def test_names_follow_the_previous_slice(geometry):
    prev = [("cs1", "crossing_sliding", _line(0.3)), ("cs2", "crossing_sliding", _line(0.7)),
            ("ad1", "adding_sliding", _line(0.5))]
    used = {"cs1", "cs2", "ad1"}
    # discovery found them in another order, one moved a little, and a new one
    cur = [("cs1", "crossing_sliding", _line(0.72)), ("cs2", "crossing_sliding", _line(0.31)),
           ("ad1", "adding_sliding", _line(0.52)), ("cs3", "crossing_sliding", _line(0.95))]
    names = match_names(geometry, prev, cur, used, lambda k: "cs")
    assert names == {"cs1": "cs2", "cs2": "cs1", "ad1": "ad1", "cs3": "cs3"}
    assert used == {"cs1", "cs2", "cs3", "ad1"}


def test_a_new_curve_never_takes_a_used_name(geometry):
    prev = [("cs1", "crossing_sliding", _line(0.3))]
    used = {"cs1", "cs2"}                          # cs2 ended in an earlier slice
    cur = [("cs1", "crossing_sliding", _line(0.9)), ("cs2", "crossing_sliding", _line(0.31))]
    names = match_names(geometry, prev, cur, used, lambda k: "cs")
    assert names == {"cs2": "cs1", "cs1": "cs3"}   # far from cs1: new, and cs2 is taken


def test_kinds_are_never_matched_across(geometry):
    prev = [("cs1", "crossing_sliding", _line(0.3))]
    cur = [("ad1", "adding_sliding", _line(0.3))]
    assert match_names(geometry, prev, cur, {"cs1"}, lambda k: "ad") == {"ad1": "ad1"}


def test_matching_sees_through_the_wrap_of_phi(geometry):
    x = np.linspace(0.01, 0.3, 20)
    prev = [("zd1", "zero_drift", (2 * math.pi - x, np.linspace(0.2, 0.8, 20)))]
    cur = [("zd2", "zero_drift", (x - 0.02, np.linspace(0.2, 0.8, 20)))]
    assert match_names(geometry, prev, cur, {"zd1"}, lambda k: "zd") == {"zd2": "zd1"}


def _curve(name, kind, eps, alpha, specials=()):
    rows = [{"eps": float(eps), "alpha": alpha, "phi": float(p), "mean_velocity": 0.0,
             "label": "", "step": k} for k, p in enumerate(np.linspace(1, 2, 4))]
    return SliceCurve(name, kind, rows, list(specials))


def test_surfaces_join_the_curves_of_one_name(geometry):
    s0 = [_curve("cs1", "crossing_sliding", 0.3, 0.1), _curve("ad1", "adding_sliding", 0.5, 0.1)]
    s1 = [_curve("ad1", "adding_sliding", 0.55, 0.2)]
    s2 = [_curve("cs1", "crossing_sliding", 0.35, 0.3)]
    surfaces = join_surfaces([s0, s1, s2])
    assert [(s.name, s.kind, [i for i, _ in s.parts]) for s in surfaces] == \
        [("cs1", "crossing_sliding", [0, 2]), ("ad1", "adding_sliding", [0, 1])]
    rows = surfaces[0].rows()
    assert [r["slice"] for r in rows] == [1] * 4 + [3] * 4
    assert [r["eps"] for r in rows] == [0.3] * 4 + [0.35] * 4
    with pytest.raises(ValueError, match="cs1 is crossing_sliding and adding_sliding"):
        join_surfaces([s0, [_curve("cs1", "adding_sliding", 0.3, 0.2)]])


def _sp(kind, phi, eps, alpha):
    return {"type": kind, "phi": phi, "eps": eps, "alpha": alpha, "mean_velocity": 0.0}


def test_codimension_two_points_are_merged_then_chained(geometry, vds):
    names = vds.parameter_names
    slices = [
        [_curve("cs1", "crossing_sliding", 0.3, 0.1, [_sp("CS", 1.0, 0.5, 0.1),
                                                        _sp("EP", 2.0, 0.3, 0.1)]),
         _curve("cs2", "crossing_sliding", 0.3, 0.1, [_sp("CS", 1.0 + 1e-9, 0.5, 0.1),
                                                        _sp("C2", 4.1, 0.5, 0.1)]),
         _curve("cs5", "crossing_sliding", 0.3, 0.1, [_sp("C2", 1.0, 0.5 - 1e-9, 0.1)])],
        [_curve("cs1", "crossing_sliding", 0.3, 0.2, [_sp("CS", 1.03, 0.51, 0.2),
                                                        _sp("SV", 4.12, 0.51, 0.2)])],
        [_curve("cs1", "crossing_sliding", 0.3, 0.3, [_sp("CS", 1.06, 0.52, 0.3),
                                                        _sp("AS", 2.5, 0.9, 0.3)])],
    ]
    pts = [slice_points(geometry, c, i, names) for i, c in enumerate(slices)]
    assert [len(p) for p in pts] == [2, 2, 2]                 # EP is no codim-2 point
    first = pts[0][0]
    assert first.types == ["CS", "C2"] and first.curves == ["cs1", "cs2", "cs5"]
    chains = join_points(geometry, pts)
    got = [[(p.slice, p.params["phi"]) for p in ch] for ch in chains]
    assert got == [[(0, 1.0), (1, 1.03), (2, 1.06)], [(0, 4.1), (1, 4.12)], [(2, 2.5)]]


# ------------------------------------------------------------- a real tiny sweep
def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _copy_without(folder, to, keys=("file", "renamed")):
    """A copy of a run folder whose run.json lacks ``keys`` (the run file's path, and
    what only a sweep's slice records)."""
    import shutil
    shutil.copytree(folder, to)
    rec = json.loads((to / "run.json").read_text())
    (to / "run.json").write_text(json.dumps({k: v for k, v in rec.items() if k not in keys}))
    return to


@pytest.mark.slow
def test_surfaces_are_the_planes_run_one_by_one(mini_sweep, tmp_path):
    """Each slice of the sweep is the plane of that alpha run on its own (same CSV
    bytes, same run.json but timings); each surface is their curves, row for row."""
    import h5py

    from vdbvp.app.runs import run_file
    f, out = mini_sweep
    rec = json.loads((out / "run.json").read_text())
    assert rec["status"] == "complete" and rec["sweep"] == {"parameter": "alpha",
                                                            "values": [0.42, 0.48]}
    plane_rows = {}
    for i, alpha in enumerate((0.42, 0.48)):
        plane = MINI_SWEEP.replace("problem: mini", f"problem: mini-alpha-0{i + 1}") \
            .replace("fixed: {}", f"fixed: {{alpha: {alpha}}}").replace(SWEEP_LINE + "\n", "")
        pf = tmp_path / f"plane{i}.yaml"
        pf.write_text(plane)
        run_file(pf, tmp_path / f"plane{i}", quiet=True)
        sl = out / f"alpha-0{i + 1}"
        assert json.loads((sl / "run.json").read_text())["renamed"] == {}   # cs1 in both
        a, b = _copy_without(sl, tmp_path / f"a{i}"), _copy_without(tmp_path / f"plane{i}",
                                                                     tmp_path / f"b{i}")
        assert_same_results(a, b)
        for br in json.loads((b / "run.json").read_text())["branches"]:
            plane_rows.setdefault(br["name"], []).extend(
                (i + 1, line) for line in (b / br["csv"]).read_text().splitlines()[1:])
    assert sorted(plane_rows) == ["cs1"]
    assert [s["name"] for s in rec["surfaces"]] == ["cs1"]
    surf = (out / "surface-cs1.csv").read_text().splitlines()
    assert surf[0] == "slice,eps,alpha,phi,mean_velocity,stable,max_multiplier,label,step"
    assert surf[1:] == [f"{i},{line}" for i, line in plane_rows["cs1"]]
    assert rec["surfaces"][0] == {"name": "cs1", "kind": "crossing_sliding",
                                  "csv": "surface-cs1.csv", "slices": [1, 2],
                                  "points": len(surf) - 1}
    rows = _rows(out / "surface-cs1.csv")
    with h5py.File(out / "mini.h5", "r") as h:
        assert h.attrs["format"] == "vdbvp-sweep/1" and h.attrs["swept"] == "alpha"
        assert list(h.attrs["values"]) == [0.42, 0.48]
        g = h["surfaces/cs1"]
        cols = [str(c) for c in g["params"].attrs["columns"]]
        for k, c in enumerate(cols):
            assert list(g["params"][:, k]) == [float(r[c]) for r in rows]
        assert list(g["slice"][()]) == [int(r["slice"]) for r in rows]
    for png in ("mini.png", "mini-3d.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (out / png).stat().st_size > 20_000


@pytest.mark.slow
def test_a_resumed_sweep_keeps_its_finished_slices(mini_sweep, tmp_path):
    """Interrupted after the first slice: --resume computes only the second, and
    the results are those of the uninterrupted run."""
    import shutil
    f, out = mini_sweep
    run = tmp_path / "run"
    shutil.copytree(out, run)
    rec = json.loads((run / "run.json").read_text())
    rec["status"] = "interrupted"
    for k in ("surfaces", "codim2", "figure", "figure_3d"):
        rec.pop(k)
    (run / "run.json").write_text(json.dumps(rec))
    for p in list((run / "alpha-02").iterdir()) + [q for q in run.iterdir() if q.is_file()
                                                     and q.name != "run.json"]:
        p.unlink()
    kept = {p.name: p.stat().st_mtime_ns for p in (run / "alpha-01").iterdir()}
    r = vdbvp_cli("run", f, "--out", run, "--quiet", "--resume")
    assert r.returncode == 0, r.stderr
    assert {p.name: p.stat().st_mtime_ns for p in (run / "alpha-01").iterdir()} == kept
    assert_same_results(out, run)


@pytest.mark.slow
def test_reproduce_runs_the_paper_files_only(tmp_path, mini_file):
    """`vdbvp reproduce` runs the paper's run files it is given, not every file in
    problems/ (a long sweep); the runs' files are written by the caller from the tasks'
    bytes; a missing paper file is a one-line error before any work."""
    import shutil

    from vdbvp.app.engine import SerialEngine
    from vdbvp.audit.reproduce import run_all
    root = tmp_path / "problems"
    root.mkdir()
    (root / "sweep.yaml").write_text(mini_file.read_text())
    with pytest.raises(VdbvpError, match="fig2.yaml are missing"):
        run_all(root, tmp_path / "out", SerialEngine(), names=("fig2",))
    assert not (tmp_path / "out").exists()
    shutil.copy(ROOT / "problems" / "fig2.yaml", root / "fig2.yaml")
    times = run_all(root, tmp_path / "out", SerialEngine(), names=("fig2",))
    assert sorted(times) == ["fig2"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["fig2"]
    rec = json.loads((tmp_path / "out" / "fig2" / "run.json").read_text())
    assert rec["status"] == "complete" and rec["orbits"][0]["orbit_type"] == "E4"
    assert {p.name for p in (tmp_path / "out" / "fig2").iterdir()} == \
        {"run.json", "fig2.png"} | {f"{o['name']}.{x}" for o in rec["orbits"]
                                    for x in ("json", "png")}