"""Conditions through the Python API: a user condition, and inconsistent set-ups."""

import math

import numpy as np
import pytest

from vdbvp.audit import vds_oracle as oracle
from vdbvp.core import conditions as C
from vdbvp.core.atlas import AtlasOptions
from vdbvp.core.bvp import SignatureProblem
from vdbvp.core.collocation import Collocation
from vdbvp.core.continuation import Continuation
from vdbvp.core.results import PointKind, StopReason
from vdbvp.errors import ParameterError, SignatureError
from vdbvp.core.simulate import periodic_orbit
from vdbvp.systems import VDS


def test_user_condition_zero_drift_against_oracle():
    """A user callable (mean of v = 0) continued in (phi, eps); every point has zero
    mean velocity by the closed form."""
    start = dict(eps=0.2, alpha=0.456, phi=0.05)
    orbit = periodic_orbit(VDS, start)
    prob = SignatureProblem(VDS, orbit.cyclic_signature)
    one = Continuation(prob, ["phi"], {"eps": 0.2, "alpha": 0.456}, [], Collocation(),
                       AtlasOptions(), {})
    sol = one.bvp.solve(start, orbit)
    one.watch("mean", lambda u: one.output("mean_velocity", u), PointKind.UZ, 0.0, terminal=True)
    walk = one.run(one.start(sol.w, start, {"phi": 1}))
    assert walk.stops[0].reason is StopReason.TERMINAL and walk.kind_at(len(walk) - 1) is PointKind.UZ
    hit = walk.points[-1]
    cond = C.user("my zero drift", lambda v: v.integral("x") / (2 * math.pi))
    two = Continuation(prob, ["phi", "eps"], {"alpha": 0.456}, [cond], Collocation(),
                       AtlasOptions(max_steps=25, h_max=0.02), {"eps": (0.05, 0.35)})
    where = dict(zip(VDS.parameter_names, one.params_of(hit.u)))
    br = two.run(two.start(hit.u[: one.bvp.nw], where, {"eps": 1}))
    assert len(br.points) > 10
    for ch in br.points:
        eps, alpha, phi = two.params_of(ch.u)
        assert abs(oracle.periodic_orbit(eps, alpha, phi)["mean_velocity"]) < 1e-9
    eps_values = [two.params_of(ch.u)[0] for ch in br.points]
    assert max(eps_values) - min(eps_values) > 0.05          # it moved along the curve


def test_condition_count_must_match_free_parameters():
    prob = SignatureProblem(VDS, ["I1", "I3", "I4"])
    with pytest.raises(ParameterError, match="need 2 free parameter"):
        Continuation(prob, ["eps"], {"alpha": 0.456, "phi": 2.0},
                     [C.crossing_sliding(3, "h_b")], Collocation(), AtlasOptions(), {})
    with pytest.raises(ParameterError, match="neither free nor fixed"):
        Continuation(prob, ["eps"], {"alpha": 0.456}, [], Collocation(), AtlasOptions(), {})
    with pytest.raises(ParameterError, match="unknown parameter"):
        Continuation(prob, ["epsilon"], {"alpha": 0.456, "phi": 1}, [], Collocation(),
                     AtlasOptions(), {})


def test_condition_on_missing_segment_or_event():
    prob = SignatureProblem(VDS, ["I1", "I3", "I4"])
    with pytest.raises(SignatureError, match="segment 5"):
        Continuation(prob, ["phi", "eps"], {"alpha": 0.456}, [C.crossing_sliding(5, "h_b")],
                     Collocation(), AtlasOptions(), {})
    with pytest.raises(SignatureError, match="unknown event"):
        Continuation(prob, ["phi", "eps"], {"alpha": 0.456}, [C.crossing_sliding(3, "h_x")],
                     Collocation(), AtlasOptions(), {})
    with pytest.raises(SignatureError, match="'start' or 'end'"):
        C.crossing_sliding(3, "h_b", at="middle")


def test_adding_sliding_splits_the_segment():
    prob = SignatureProblem(VDS, ["I1", "I3"])
    c = Continuation(prob, ["phi", "eps"], {"alpha": 0.456}, [C.adding_sliding(1, "h_b")],
                     Collocation(), AtlasOptions(), {})
    assert c.problem.splits == (0,)
    labels = [b.name for b in c.bvp.equations]
    assert any("seg1a->seg1b: continuity at the cut" in n for n in labels)
    assert np.isfinite(c.bvp.nw)


def test_a_crossing_holds_the_duration_of_a_stick_it_enters_on_its_exit_surface():
    """cs1 located from the E3 side: h_b = 0 at the start of the stick I2, which ends at
    h_b = 0 too, so I2 lasts 0 all along the curve; its duration is held with the
    guard (watched, its rounding noise stopped the curve at random points). From
    the E4 side segment 3 is the backward slip (ends at h): only the guard."""
    from vdbvp.core.admissibility import MarginKey, MarginKind
    e3 = SignatureProblem(VDS, ["I1", "I3", "I2", "I4", "I5"])
    held = C.crossing_sliding(3, "h_b").held_margins(e3)
    assert held == {MarginKey(2, MarginKind.GUARD, "forward -> stick"),
                    MarginKey(3, MarginKind.DURATION)}
    e4 = SignatureProblem(VDS, ["I1", "I3", "I4", "I5"])
    assert C.crossing_sliding(3, "h_b").held_margins(e4) == \
        {MarginKey(2, MarginKind.GUARD, "forward -> backward")}
