"""Every claim of the reproduction table (docs/reproduction.md) as a test.

`vdbvp reproduce` runs once per session (all files in problems/, 2 processes).
Numeric claims are re-checked here against the closed-form oracle; where the
paper's printed number disagrees beyond its precision, the test asserts our
value against the oracle and records the paper's value and the discrepancy.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from scipy.optimize import brentq

from vdbvp.audit import vds_oracle as oracle

ROOT = Path(__file__).resolve().parents[1]
PAPER_DISCREPANCIES = {   # claim prefix -> (paper value, what the oracle gives)
    "Sec. 4.2: eps threshold": 0.7239,
    "Fig. 10 (eps = 0.6): alpha below which": 0.2278,
}


@pytest.fixture(scope="session")
def repro(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    r = subprocess.run([sys.executable, "-m", "vdbvp.app.cli", "reproduce", "--out", str(out),
                        "--workers", "2"], cwd=ROOT, capture_output=True, text=True,
                       timeout=3000)
    assert r.returncode == 0, r.stderr[-3000:]
    data = json.loads((out / "reproduction.json").read_text())
    return {"out": out, "claims": data["claims"], "times": data["times"]}


def bisect_type(f, a, b, n=45):
    fa = f(a)
    for _ in range(n):
        m = 0.5 * (a + b)
        a, b = (m, b) if f(m) == fa else (a, m)
    return 0.5 * (a + b)


EXPECTED_COUNT = 30


def test_every_claim_is_in_the_table(repro):
    assert len(repro["claims"]) == EXPECTED_COUNT
    assert (repro["out"] / "reproduction.md").read_text().count("\n| ") >= EXPECTED_COUNT


@pytest.mark.parametrize("k", range(EXPECTED_COUNT))
def test_claim(repro, k):
    row = repro["claims"][k]
    claim = row["claim"]
    disc = next((v for key, v in PAPER_DISCREPANCIES.items() if claim.startswith(key)), None)
    if claim.startswith("Fig. 4(e)"):
        # misprint: eq. 18 rules the printed {I4,I3,I1,I7} out; the system does {I4,I3,I2,I7}
        assert row["verdict"] == "paper misprint" and row["ours"] == "{I4,I3,I2,I7}"
        r = oracle.periodic_orbit(0.6, 0.456, 5 * math.pi / 3)
        assert [m for m, _, _ in r["segments"]] == ["backward", "forward", "stick", "backward"]
    elif disc is not None:
        ours = float(row["ours"])
        if claim.startswith("Sec. 4.2"):
            ref = bisect_type(lambda e: oracle.periodic_orbit(e, 0.456, math.pi / 2)
                              ["orbit_type"], 0.70, 0.75)
        else:
            ref = bisect_type(lambda a: oracle.periodic_orbit(0.6, a, math.pi / 2)
                              ["orbit_type"], 0.1, 0.3)
        assert abs(ours - ref) < 1e-6, (ours, ref)
        assert abs(disc - ours) > 5e-5          # the paper's value is off, recorded here
        assert row["verdict"] == "DIFFERS"
    else:
        assert row["verdict"] == "agrees", row


def test_fig10_phases_against_oracle(repro):
    rows = {r["claim"][:40]: r for r in repro["claims"]}
    f = lambda p: oracle.periodic_orbit(0.6, 1.0, p)["mean_velocity"]  # noqa: E731
    lo, hi = brentq(f, 1.1, 1.5, xtol=1e-12), brentq(f, 1.1 + math.pi, 1.5 + math.pi, xtol=1e-12)
    got = [float(r["ours"]) for c, r in rows.items() if "1.2795" in r["paper"] or
           "4.4211" in r["paper"]]
    assert abs(got[0] - lo) < 1e-6 and abs(got[1] - hi) < 1e-6, (got, lo, hi)


def test_run_times_recorded(repro):
    t = repro["times"]
    assert {"fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10"} <= set(t)
    assert t["_total"] > 0
