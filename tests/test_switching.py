"""Where a segment of a curve's orbit vanishes, the curve switches signature and goes on."""

import math

import numpy as np

from vdbvp.audit import vds_oracle as oracle
from vdbvp.core.atlas import AtlasOptions
from vdbvp.core.collocation import Collocation
from vdbvp.app.discover import switch_at_vanishing
from vdbvp.app.runs import run_branch
from vdbvp.app.schema import load_run
from vdbvp.systems import VDS


def test_cs1_switches_to_the_stick_free_signature():
    """cs1 ({I1,I3,I4}, h_b = 0 where the forward slip crosses into backward slip) ends where
    its stick phase vanishes; continued as {I3,I4} with the same condition it becomes the
    E6|E5 boundary (cs4): by the closed form, E6 just below every point, E5 just above."""
    cfg = load_run("docs/examples/fig3-seeded.yaml")
    settings, options = Collocation(adapt=False), AtlasOptions(**cfg["atlas"])
    res = run_branch(cfg, cfg["branches"][0], VDS, settings, options)
    assert any(h.stop.startswith("SV") for h in res["halves"])
    out = switch_at_vanishing(res, cfg, VDS, settings, options)
    assert out, "no switched curve"
    for nxt in out:
        assert nxt["signature"] == ["I3", "I4"]
        assert nxt["charts"][0].label == "C2"
        assert len(nxt["charts"]) > 50
        two = nxt["continuation"]
        for c in nxt["charts"][3:-3:10]:
            e, a, p = two.params_of(c.u)
            assert oracle.periodic_orbit(e - 1e-6, a, p)["orbit_type"] == "E6", (e, p)
            assert oracle.periodic_orbit(e + 1e-6, a, p)["orbit_type"] == "E5", (e, p)
        # it starts where cs1 ended: the codimension-two point
        e0, _, p0 = two.params_of(nxt["charts"][0].u)
        ends = [res["continuation"].params_of(h.charts[-1].u) for h in res["halves"]]
        assert min(abs(e0 - e) + abs((p0 - p + math.pi) % (2 * math.pi) - math.pi)
                   for e, _, p in ends) < 1e-8
