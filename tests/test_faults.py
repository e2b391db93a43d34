"""Fault injection: a corrector that fails, NaN in the residual mid-continuation, an event
that cannot be located, a run that fails. Each is a labelled, reported outcome."""
import math
import json
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from vdbvp.core.atlas import Atlas, AtlasOptions, Manifold, Monitor
from vdbvp.core.correctors import CorrectorError, IpoptCorrector, NewtonCorrector
from vdbvp.core.results import LocateStatus, PointKind, StopReason

ROOT = Path(__file__).resolve().parents[1]


def circle(extra=0):
    u = ca.SX.sym("u", 2)
    return Manifold(u, ca.vertcat(u[0] ** 2 + u[1] ** 2 - 1 + extra * 0), {"x": 0, "y": 1})


def test_nan_in_the_residual_ends_in_mx():
    """F is NaN beyond x < 0: the corrector fails there, the step halves down to h_min,
    and the branch ends with MX at the last good point; nothing past it is kept."""
    u = ca.SX.sym("u", 2)
    F = u[0] ** 2 + u[1] ** 2 - 1 + ca.if_else(u[0] < 0, np.nan, 0)
    for corr in (IpoptCorrector(), NewtonCorrector()):
        atlas = Atlas(Manifold(u, ca.vertcat(F), {"x": 0, "y": 1}),
                      AtlasOptions(h0=0.1, h_max=0.1, h_min=1e-3), corr)
        br = atlas.run(atlas.initial(np.array([1.0, 0.0]), np.array([0.0, 1.0])))
        assert br.stops[0].reason is StopReason.CORRECTOR_FAILED, br.stops
        (mx,) = br.specials(PointKind.MX)
        assert mx.index == len(br.points) - 1 and mx.terminal
        U = np.array([p.u for p in br.points])
        assert np.all(U[:, 0] >= 0) and U[-1, 0] < 1e-2       # it got as close as h_min allows
        assert np.abs(np.hypot(U[:, 0], U[:, 1]) - 1).max() < 1e-9


class FailAfter(IpoptCorrector):
    def __init__(self, n):
        super().__init__()
        self.n = n

    def correct(self, system, u_pred, t, tol):
        self.n -= 1
        if self.n < 0:
            raise CorrectorError("injected failure")
        return super().correct(system, u_pred, t, tol)


def test_a_failing_corrector_is_reported_not_retried_forever():
    atlas = Atlas(circle(), AtlasOptions(h0=0.1, h_max=0.1, h_min=1e-2), FailAfter(6))
    br = atlas.run(atlas.initial(np.array([1.0, 0.0]), np.array([0.0, 1.0])))
    assert br.stops[0].reason is StopReason.CORRECTOR_FAILED
    assert "injected failure" in br.stops[0].detail
    assert len(br.points) == 6 and br.specials(PointKind.MX)


class FailNear(IpoptCorrector):
    """Fails for predictions with x in a band: steps jump over it, location cannot."""

    def correct(self, system, u_pred, t, tol):
        if abs(u_pred[0] - 0.45) < 0.05:
            raise CorrectorError("injected failure near x = 0.45")
        return super().correct(system, u_pred, t, tol)


@pytest.mark.parametrize("terminal", [True, False])
def test_an_event_that_cannot_be_located(terminal):
    m = circle()
    m.monitors.append(Monitor("x = 0.45", lambda u: u[0], PointKind.UZ, terminal=terminal,
                              value=0.45))
    atlas = Atlas(m, AtlasOptions(h0=0.2, h_max=0.2, h_min=0.2), FailNear())
    br = atlas.run(atlas.initial(np.array([1.0, 0.0]), np.array([0.0, 1.0])))
    (uz,) = br.specials(PointKind.UZ)[:1]
    assert uz.status is LocateStatus.FAILED and uz.bracket[1] > uz.bracket[0]
    x = br.points[uz.index].u[0]
    assert x > 0.45                           # the point reported is the last one before it
    if terminal:                              # the branch does not run past it
        assert br.stops[0].reason is StopReason.LOCATE_FAILED
        assert uz.index == len(br.points) - 1
    else:
        assert any(p.u[0] < 0.45 for p in br.points)


def test_a_run_that_fails_says_so(tmp_path):
    run = tmp_path / "bad.yaml"
    run.write_text("""problem: bad
fixed: {alpha: 0.456}
plane:
  x: {name: phi, min: 0, max: 2*pi}
  y: {name: eps, min: 0.001, max: 0.999}
branches:
  - name: nothing
    kind: adding_sliding
    start: {phi: 2*pi/3, eps: 0.2}
    locate: {parameter: eps, direction: down}
    max_steps: 30
""")
    r = subprocess.run([sys.executable, "-m", "vdbvp", "run", str(run), "--out",
                        str(tmp_path / "out"), "--quiet"], cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "found no adding_sliding point" in r.stderr
    rec = json.loads((tmp_path / "out" / "run.json").read_text())
    assert rec["status"] == "failed" and "found no adding_sliding point" in rec["error"]


def _noisy_locate(f, tol=1e-10):
    """IllinoisLocator on a scalar 'branch' u = s, event f(s), bracket (0, 1)."""
    from vdbvp.core.locators import IllinoisLocator
    return IllinoisLocator().locate(lambda s: np.array([s]), lambda u: f(float(u[0])),
                                    0.0, f(0.0), 1.0, np.array([1.0]), f(1.0), tol)


def test_a_root_in_rounding_noise_is_located_where_its_sign_changes():
    """An event function whose values carry noise of 3 tol (a monitor at a fold, where the
    corrected point is ill-conditioned) never drops below tol; its sign change is pinned to
    a bracket over which it moves by less than tol: located there, the value its noise."""
    def f(s):
        noise = 3e-10 * math.sin(1e13 * s)          # deterministic, 3x the tolerance
        return 0.4 - s + noise
    loc = _noisy_locate(f)
    assert loc.status is LocateStatus.LOCATED
    assert abs(loc.s - 0.4) < 1e-9 and 1e-10 < abs(loc.value) <= 1e-9
    assert loc.bracket[1] - loc.bracket[0] <= 1e-10


def test_a_jump_is_not_located():
    """A sign change without a zero (a jump of 1) is bracketed ever closer but never
    located: its values stay large."""
    loc = _noisy_locate(lambda s: 0.5 if s < 0.3 else -0.5)
    assert loc.status is LocateStatus.NOT_CONVERGED and abs(loc.value) == 0.5
