"""Discovery does not continue a switch that would walk again a curve its walk already
continued (vdbvp.app.discover._retraces): the curves kept are those without the skip,
and the skip is counted."""
import math
from types import SimpleNamespace

import numpy as np

import vdbvp.app.discover as D
from vdbvp.app.config import Axis, Plane, load_run

# fig3's plane with coarse numerics: the walk across E3|E4 at eps = 0.55 finds cs1
# (I4I1I3), whose two ends are junctions where I1 vanishes; the switch from the first
# junction (I4I3) runs to the second one
WALK = """\
problem: w
fixed: {alpha: 0.456}
plane:
  x: {name: phi, min: 0, max: 2*pi}
  y: {name: eps, min: 0.001, max: 0.999}
collocation: {ntst: 4, ncol: 4}
atlas: {h0: 0.01, h_max: 0.06, max_steps: 200, corrector: newton}
discover: {grid: [16, 10]}
"""


def _kept(cfg, res):
    state = D._State(D.PlaneGeometry(cfg.plane, cfg.system), {}, None)
    state.take(res)
    return state


def test_a_switch_retracing_its_walks_curve_is_skipped_and_counted(tmp_path, monkeypatch):
    f = tmp_path / "w.yaml"
    f.write_text(WALK)
    cfg = load_run(f)
    dx = 2 * math.pi / 16
    br = D.Bracket((1.5 * dx, 0.5499), (2.5 * dx, 0.5499), "x", "E3", "E4")
    job = D.Walk(cfg.portable(), br, None)
    res = D.walk_bracket(job)
    monkeypatch.setattr(D, "_retraces", lambda *a: None)           # every switch continued
    full = D.walk_bracket(job)
    assert [f.data.record["signature"] for f in full.found] == \
        [["I4", "I1", "I3"], ["I4", "I3"], ["I4", "I3"]]
    assert (len(res.found), res.skipped, full.skipped) == (2, 1, 0)
    with_skip, without = _kept(cfg, res), _kept(cfg, full)
    # the second switch is the first one walked back: dropped without the skip
    assert (with_skip.dropped, with_skip.skipped) == (0, 1)
    assert (without.dropped, without.skipped) == (1, 0)
    assert [c.name for c in with_skip.curves] == [c.name for c in without.curves]
    assert [c.rows for c in with_skip.curves] == [c.rows for c in without.curves]
    assert with_skip.separation.keys() == without.separation.keys()


def test_only_a_junction_on_a_curve_of_the_same_system_is_skipped(vds):
    """Another curve may pass the junction (the walk's own curve does, in another
    signature; a curve of another condition may cross there): not a reason to skip."""
    plane = D.PlaneGeometry(Plane(Axis("phi", 0, 2 * math.pi), Axis("eps", 0.001, 0.999)), vds)
    P = np.zeros((50, len(vds.parameter_names)))
    P[:, plane.ix], P[:, plane.iy] = np.linspace(1.0, 3.0, 50), 0.5
    cond = SimpleNamespace(name="crossing_sliding(h_b at start of segment 1)")
    known = SimpleNamespace(signature=["I4", "I3"], condition=cond, params=lambda: P)
    skipped = []
    skip = D._retraces(plane, known, skipped)
    same = (["I4", "I3"], known.condition)
    other = SimpleNamespace(name="crossing_sliding(h_f at start of segment 2)")
    assert skip(*same, {"phi": 2.0, "eps": 0.5}, [])
    assert not skip(*same, {"phi": 2.0, "eps": 0.55}, [])           # off the curve
    assert not skip(["I4", "I1", "I3"], known.condition, {"phi": 2.0, "eps": 0.5}, [])
    assert not skip(["I4", "I3"], other, {"phi": 2.0, "eps": 0.5}, [])
    assert len(skipped) == 1


def _round_of(cfg, brackets, monkeypatch=None):
    """One round of walks over ``brackets`` (each its own pair: all in one round)."""
    from vdbvp.app.engine import SerialEngine
    plane = D.PlaneGeometry(cfg.plane, cfg.system)
    state = D._State(plane, {}, None)
    walks = D._Walks(cfg, plane, None, SerialEngine(), state, None)
    continued = []
    real = D.continue_walk
    if monkeypatch:
        monkeypatch.setattr(D, "continue_walk", lambda t: continued.append(t) or real(t))
    walks.run(list(brackets), key=id, max_rounds=1)
    return state, continued


def test_two_brackets_of_one_curve_in_a_round_continue_it_once(tmp_path, monkeypatch):
    """Two brackets of a round locate points of cs1: the second walk is not continued
    (it would find cs1 again and be dropped with its switch), and it is counted as
    skipped; the curves kept are the same."""
    f = tmp_path / "w.yaml"
    f.write_text(WALK)
    cfg = load_run(f)
    dx = 2 * math.pi / 16
    brs = [D.Bracket((1.5 * dx, eps), (2.5 * dx, eps), "x", "E3", "E4") for eps in (0.5499, 0.58)]
    state, continued = _round_of(cfg, brs, monkeypatch)
    assert [t[0].bracket for t in continued] == brs[:1]
    monkeypatch.undo()
    monkeypatch.setattr(D._Walks, "_retraced", lambda *a: False)    # every walk continued
    full, _ = _round_of(cfg, brs)
    # continued, the second walk finds cs1 and its switch again (both dropped) and skips
    # the switch retracing the first; not continued, it is the one thing skipped
    assert (full.dropped, full.skipped) == (2, 2)
    assert (state.dropped, state.skipped) == (0, 2)
    assert state.tried == full.tried == 2 and state.failures == full.failures == []
    assert len(state.curves) == 2                                  # cs1 and its switch
    assert [c.name for c in state.curves] == [c.name for c in full.curves]
    assert [c.rows for c in state.curves] == [c.rows for c in full.curves]
