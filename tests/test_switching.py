"""Where a segment of a curve's orbit vanishes, the curve switches signature and goes on."""

import math


from vdbvp.audit import vds_oracle as oracle
from vdbvp.app.config import load_run
from vdbvp.app.runs import branch_spec
from vdbvp.core.curves import Curve, continue_curve, switch_at_vanishing
from vdbvp.core.results import PointKind
from vdbvp.systems import VDS


def test_cs1_switches_to_the_stick_free_signature():
    """cs1 ({I1,I3,I4}, h_b = 0 where the forward slip crosses into backward slip) ends where
    its stick phase vanishes; continued as {I3,I4} with the same condition it becomes the
    E6|E5 boundary (cs4): by the closed form, E6 just below every point, E5 just above."""
    cfg = load_run("docs/examples/fig3-seeded.yaml")
    numerics = cfg.numerics
    res = continue_curve(VDS, branch_spec(cfg, cfg.branches[0]), numerics)
    sv = res.branch.specials(PointKind.SV)
    assert sv and all(sp.terminal for sp in sv), res.branch.stops
    out = switch_at_vanishing(res, numerics)
    assert out and all(isinstance(nxt, Curve) for nxt in out), out
    for nxt in out:
        assert nxt.signature == ["I3", "I4"]
        assert nxt.branch.kind_at(0) is PointKind.C2
        assert len(nxt.branch.points) > 20
        two = nxt.continuation
        for c in nxt.branch.points[3:-3:5]:
            e, a, p = two.params_of(c.u)
            assert oracle.periodic_orbit(e - 1e-6, a, p)["orbit_type"] == "E6", (e, p)
            assert oracle.periodic_orbit(e + 1e-6, a, p)["orbit_type"] == "E5", (e, p)
        # it starts where cs1 ended: the codimension-two point
        e0, _, p0 = two.params_of(nxt.branch.points[0].u)
        ends = [res.continuation.params_of(res.branch.points[i].u) for i in (0, -1)]
        assert min(abs(e0 - e) + abs((p0 - p + math.pi) % (2 * math.pi) - math.pi)
                   for e, _, p in ends) < 1e-8
