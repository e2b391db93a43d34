"""The benchmark harness: its closed form of cs1 against the independent oracle, and
``python -m vdbvp.bench --quick`` as a real process writing its report."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from vdbvp.audit import vds_oracle
from vdbvp.bench.cs1 import ALPHA, PHI0, cs1_eps_error, cs1_orbit

ROOT = Path(__file__).resolve().parents[1]


def test_cs1_closed_form_is_the_oracle_boundary_between_e4_and_e3():
    orb = cs1_orbit(PHI0)
    below = vds_oracle.periodic_orbit(orb.eps - 1e-6, ALPHA, PHI0)
    above = vds_oracle.periodic_orbit(orb.eps + 1e-6, ALPHA, PHI0)
    assert {below["orbit_type"], above["orbit_type"]} == {"E3", "E4"}
    e4 = below if below["orbit_type"] == "E4" else above
    # the E4 orbit's switches are the closed form's stick exit, slip reversal, slip end
    got = sorted(t % (2 * math.pi) for t in (orb.t0, orb.ts, orb.te))
    assert got == pytest.approx(sorted(e4["switch_times"]), abs=1e-4)
    assert cs1_eps_error(orb.eps, PHI0) < 1e-13
    assert cs1_eps_error(orb.eps + 1e-6, PHI0) == pytest.approx(1e-6, rel=1e-4)


@pytest.mark.slow
def test_quick_benchmark_runs_and_reports(tmp_path):
    md, out = tmp_path / "perf.md", tmp_path / "res.json"
    run = subprocess.run([sys.executable, "-m", "vdbvp.bench", "--quick", "--md", str(md),
                          "--json", str(out), "--cache", str(tmp_path / "cache")],
                         cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    res = json.loads(out.read_text())
    runs = {r["config"]: r for r in res["runs"]}
    assert set(runs) == {"ipopt", "newton", "newton-compiled"}
    for r in runs.values():
        assert r["steps"] >= 40 and r["ms_per_step"] > 0 and len(r["cpu_s"]) == 1
        assert r["max_eps_error"] <= 1e-10 and r["accurate"]
    text = md.read_text()
    assert "| vdbvp | newton-compiled | 2 x 5 |" in text and "AUTO-07p was not run" in text


def test_the_ipopt_floor_is_one_iteration_of_the_smallest_problem():
    """The floor the IPOPT target is judged against: a converged single iteration, so
    its time is IPOPT's cost per call and not a harder problem's."""
    from vdbvp.bench.__main__ import ipopt_floor
    floor = ipopt_floor(solves=5)
    assert floor["status"] == "Solve_Succeeded" and floor["iterations"] == 1
    assert 0 < floor["ms_per_solve"] < 1e3
