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
