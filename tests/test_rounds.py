"""Discovery walks its brackets in rounds (vdbvp.app.discover): which brackets a round
takes, on type grids whose answer is seen by eye."""
import numpy as np

from vdbvp.app.discover import TypeGrid, _round, _round_key, brackets


def _grid(rows):
    T = np.array([r.split() for r in rows], dtype=object)[::-1]     # first row on top
    ny, nx = T.shape
    return TypeGrid(np.arange(nx) + 0.5, np.arange(ny) + 0.5, T)


def test_a_round_walks_each_pair_of_orbit_types_once():
    g = _grid(["A A B B",
               "A A B B",
               "C C B B"])
    br = brackets(g, periodic_x=False)
    got = _round(br, _round_key(g, False, None))
    assert [frozenset((b.type_a, b.type_b)) for b in got] == \
        [frozenset("CA"), frozenset("CB"), frozenset("AB")]
    assert got[0] is br[0]                           # the first of each, in bracket order


def test_zero_drift_rounds_walk_each_pair_of_regions_once():
    # two forward regions and two backward ones, touching along four boundaries: one
    # type pair, four pairs of regions
    g = _grid(["f f b b",
               "f f b b",
               "b b f f"])
    br = brackets(g, periodic_x=False)
    got = _round(br, _round_key(g, False, "mean_velocity"))
    assert len({frozenset((b.type_a, b.type_b)) for b in got}) == 1
    assert len(got) == 4
    # with x periodic, the b columns at the left and right edges are one region
    g2 = _grid(["b f f b",
                "b f f b"])
    assert len(_round(brackets(g2, True), _round_key(g2, True, "mean_velocity"))) == 1
    assert len(_round(brackets(g2, False), _round_key(g2, False, "mean_velocity"))) == 2


def _found(eps, kind, parent=None):
    """A walk's curve as a worker returns it: unnamed; a continuation's parent is
    unnamed too (named by the caller)."""
    from vdbvp.app.curvedata import CurveData
    from vdbvp.app.discover import Found, Separation
    xy = (np.linspace(0.5, 2.5, 20), np.full(20, eps))
    data = CurveData("", kind, [], [], {"name": "", "csv": ".csv", "switched_from": parent}, b"")
    return Found(data, xy, xy, Separation())


def test_a_walks_curves_are_kept_in_order_with_their_continuations(vds):
    import math

    from vdbvp.app.config import Axis, Plane
    from vdbvp.app.discover import PlaneGeometry, WalkResult, _State
    from vdbvp.core.curves import CurveKind
    geometry = PlaneGeometry(Plane(Axis("phi", 0, 2 * math.pi), Axis("eps", 0.001, 0.999)), vds)
    kept = []
    state = _State(geometry, {"cs1": (1.0, 0.7)}, kept.append)
    cs, ad = CurveKind.CROSSING_SLIDING, CurveKind.ADDING_SLIDING
    state.take(WalkResult([_found(0.7, cs), _found(0.3, cs, ""), _found(0.5, ad, "")],
                          ["f1"], 2))
    # found again (a later walk of the same curve): it and its continuations are dropped
    state.take(WalkResult([_found(0.7 + 1e-4, cs), _found(0.9, cs, "")], [], 1))
    assert [(d.name, d.record["switched_from"]) for d in kept] == \
        [("cs1", None), ("cs2", "cs1"), ("ad1", "cs1")]
    assert [d.record["csv"] for d in kept] == ["cs1.csv", "cs2.csv", "ad1.csv"]
    assert state.tried == 3 and state.failures == ["f1"] and len(state.xys) == 3


THIN = """\
problem: thin
fixed: {alpha: 0.456}
plane:
  x: {name: phi, min: 2.0, max: 2.2}
  y: {name: eps, min: 0.60, max: 0.74}
collocation: {ntst: 5, ncol: 4}
atlas: {h0: 0.01, h_max: 0.06, max_steps: 40}
discover: {grid: [2, 2], verify: [2, 5], max_steps: 14}
"""


def test_a_change_only_the_fine_grid_sees_is_walked_too(tmp_path):
    """cs1 (eps = 0.718 at phi = 2 pi/3) lies above both rows of the coarse grid
    (eps 0.635, 0.705: E4 only) and below the top row of the fine one (0.726: E3). The
    fine grid's bracket is walked: cs1 is found, nothing is left unexplained."""
    import json

    from vdbvp.app.runs import run_file
    from vdbvp.audit import vds_oracle as oracle
    f = tmp_path / "thin.yaml"
    f.write_text(THIN)
    rec = run_file(f, tmp_path / "out", quiet=True)
    d = rec["discovery"]
    coarse = {oracle.periodic_orbit(y, 0.456, x)["orbit_type"]
              for x in (2.05, 2.15) for y in (0.635, 0.705)}
    assert coarse == {"E4"}                               # no bracket on the coarse grid
    assert d["types"][-1] == ["E3", "E3"]                 # the fine grid's top row
    assert [oracle.periodic_orbit(0.726, 0.456, x)["orbit_type"] for x in (2.05, 2.15)] \
        == ["E3", "E3"]
    assert [b["kind"] for b in rec["branches"]] == ["crossing_sliding"]
    assert d["unexplained"] == []
    rows = (tmp_path / "out" / rec["branches"][0]["csv"]).read_text().splitlines()
    assert len(rows) > 5 and json.loads((tmp_path / "out" / "run.json").read_text())[
        "status"] == "complete"


def test_the_coarse_grid_is_cells_of_the_fine_grid_where_its_sizes_divide():
    from vdbvp.app.discover import subgrid

    def centres(n, lo=0.0, hi=1.0):          # cell centres, as type_grid places them
        return lo + (np.arange(n) + 0.5) * (hi - lo) / n

    T = np.array([[f"t{i}{j}" for i in range(6)] for j in range(9)], dtype=object)
    fine = TypeGrid(centres(6), centres(9), T, {(4, 4): "failed", (3, 4): "failed"})
    g = subgrid(fine, 2, 3)                  # k = 3 by 3: the middle cell of each block
    assert np.allclose(g.xs, centres(2)) and np.allclose(g.ys, centres(3))
    assert g.types.tolist() == [["t11", "t41"], ["t14", "t44"], ["t17", "t47"]]
    assert g.errors == {(1, 1): "failed"} and g.nested == (3, 3)
    h = subgrid(fine, 3, 9)                  # k = 2: the lower middle, a quarter cell off
    assert np.allclose(h.xs, centres(3) - 0.25 / 3) and np.allclose(h.ys, centres(9))
    assert subgrid(fine, 4, 3) is None and subgrid(fine, 2, 2) is None
