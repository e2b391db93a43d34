"""The generic atlas on manifolds with known geometry, and restarts from saved points."""

import json
import math
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from vdbvp.errors import VdbvpError

from vdbvp.core.atlas import Atlas, AtlasOptions, Manifold, Monitor
from vdbvp.core.results import LocateStatus, PointKind, StopReason


def circle(r=1.0):
    u = ca.SX.sym("u", 2)
    return Manifold(u, ca.vertcat(u[0] ** 2 + u[1] ** 2 - r ** 2), {"x": 0, "y": 1},
                    periodic={"x": 100.0})   # a loop check needs a periodic coordinate


def test_circle_closes_and_folds():
    m = circle(1.0)
    m.monitors.append(Monitor("x=0.5", lambda u: u[0], PointKind.UZ, value=0.5))
    atlas = Atlas(m, AtlasOptions(h0=0.05, h_max=0.2, max_steps=500))
    start = atlas.initial(np.array([1.0, 0.0]), np.array([0.0, 1.0]))
    br = atlas.run(start)
    assert br.stops[0].reason is StopReason.CLOSED
    U = np.array([p.u for p in br.points])
    assert np.abs(np.hypot(U[:, 0], U[:, 1]) - 1).max() < 1e-9      # on the circle

    def at(kind, what=None):
        return [br.points[sp.index].u for sp in br.special_points
                if sp.kind is kind and (what is None or sp.what == what)]
    # a fold in x is where x is extremal (x = -1, and x = 1 where the loop closes);
    # a fold in y at y = +-1
    fx, fy = at(PointKind.FP, "x"), at(PointKind.FP, "y")
    assert any(abs(u[0] + 1) < 1e-8 and abs(u[1]) < 1e-6 for u in fx), fx
    assert len(fy) == 2 and sorted(round(u[1]) for u in fy) == [-1, 1]
    assert all(abs(abs(u[1]) - 1) < 1e-8 for u in fy)
    uz = at(PointKind.UZ)
    assert len(uz) == 2 and all(abs(u[0] - 0.5) < 1e-9 for u in uz)
    assert sorted(np.sign([u[1] for u in uz])) == [-1, 1]
    located = [sp for sp in br.special_points if sp.kind in (PointKind.FP, PointKind.UZ)]
    assert all(sp.status is LocateStatus.LOCATED and sp.residual <= 1e-10 for sp in located)


def test_box_ends_branch():
    m = circle(2.0)
    m.boxes["y"] = (-1.0, 1.0)
    atlas = Atlas(m, AtlasOptions(h0=0.05, h_max=0.2))
    br = atlas.run(atlas.initial(np.array([2.0, 0.0]), np.array([0.0, 1.0])))
    end = br.points[-1]
    assert br.stops[0].reason is StopReason.BOX and br.kind_at(len(br.points) - 1) is PointKind.EP
    assert abs(end.u[1] - 1.0) < 1e-9
    assert abs(end.u[0] - math.sqrt(3)) < 1e-9


def test_bad_manifold_and_options():
    u = ca.SX.sym("u", 3)
    with pytest.raises(Exception, match="n\\+1 unknowns"):
        Atlas(Manifold(u, ca.vertcat(u[0]), {"a": 0}))
    with pytest.raises(Exception, match="h_min"):
        AtlasOptions(h0=1.0, h_max=0.5)


def cs1_run(problem: str, max_steps: str = "") -> str:
    """A one-branch run file: cs1 of Fig. 3 seeded at the Fig. 2 point."""
    return f"""
problem: {problem}
fixed: {{alpha: 0.456}}
plane:
  x: {{name: phi, min: 0, max: 2*pi}}
  y: {{name: eps, min: 0.001, max: 0.999}}
branches:
  - name: cs1
    kind: crossing_sliding
    start: {{phi: 2*pi/3, eps: 0.6}}
    locate: {{parameter: eps, direction: up}}
{max_steps}"""


def test_restart_from_saved_point(tmp_path):
    run = tmp_path / "mini.yaml"
    run.write_text(cs1_run("mini", "    max_steps: 15"))
    r = subprocess.run([sys.executable, "-m", "vdbvp.app.cli", "run", str(run), "--out",
                        str(tmp_path / "out"), "--quiet"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    rec = json.loads((tmp_path / "out" / "run.json").read_text())
    br = rec["branches"][0]
    assert br["signature"] == ["I1", "I3", "I4"] and br["points"] > 10
    from vdbvp.app.outputs import load_solution
    step = br["points"] // 3
    sol = load_solution(tmp_path / "out" / "mini.h5", "cs1", step)
    assert np.abs(np.asarray(sol.bvp.F(sol.w, sol.p))).max() < 1e-9
    # the restarted point re-solves in place (warm start) and still satisfies cs1: h_b at
    # the start of the backward slip is zero
    again = sol.bvp.solve(sol.params, sol)
    orbit = again.to_orbit(anchored=False)
    t_star = orbit.segments[2].t_start
    p = again.params
    h_b = math.sin(t_star) + p["eps"] * (1 + p["alpha"] * math.sin(t_star + p["phi"]))
    assert abs(h_b) < 1e-8
    with pytest.raises(VdbvpError, match="no branch"):
        load_solution(tmp_path / "out" / "mini.h5", "nope", 0)


def test_restart_with_another_signature(tmp_path):
    """At the SV end of cs1 the stick phase has shrunk to zero: restart there as the
    stick-free E6 signature {I3, I4}, and check the orbit against the closed form."""
    from vdbvp.audit import vds_oracle as oracle
    from vdbvp.core.restart import restart_signature
    from vdbvp.app.runs import run_file
    run = tmp_path / "sv.yaml"
    run.write_text(cs1_run("sv"))
    rec = run_file(run, tmp_path / "out", quiet=True)
    sv = [s for s in rec["branches"][0]["special_points"] if s["type"] == "SV"]
    assert sv, rec["branches"][0]["stopped"]
    from vdbvp.app.outputs import load_solution
    sol = load_solution(tmp_path / "out" / "sv.h5", "cs1", sv[0]["step"])
    assert min(sol.durations) < 1e-8
    new = restart_signature(sol, ["I3", "I4"])
    orbit = new.to_orbit()
    p = new.params
    # just inside E6 the oracle's stick-free orbit has the same switch times (continuity)
    ref = oracle.periodic_orbit(p["eps"] - 1e-7, p["alpha"], p["phi"])
    assert ref["orbit_type"] == "E6"
    assert np.abs(np.array(orbit.switch_times) - ref["switch_times"]).max() < 1e-5
    with pytest.raises(Exception, match="cannot restart"):
        restart_signature(sol, ["I1", "I4"])
