"""The run's HDF5 file read as docs/hdf5.md describes it, with h5py alone.

A short cs1 run; then, knowing only the documented layout, every stored orbit
node v(t) is compared with the closed-form VDS oracle at the stored parameters,
and vdbvp's own reader (vdbvp.io.read_branch) is checked against the raw file.
"""
import math
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from vdbvp.audit import vds_oracle as oracle

ROOT = Path(__file__).resolve().parents[1]
TWO_PI = 2 * math.pi

RUN = """problem: mini
fixed: {alpha: 0.456}
plane:
  x: {name: phi, min: 0, max: 2*pi}
  y: {name: eps, min: 0.001, max: 0.999}
atlas: {h0: 0.01, h_max: 0.03}
branches:
  - name: cs1
    kind: crossing_sliding
    start: {phi: 2*pi/3, eps: 0.6}
    locate: {parameter: eps, direction: up}
    max_steps: 8
"""


@pytest.fixture(scope="module")
def h5(tmp_path_factory):
    d = tmp_path_factory.mktemp("h5")
    (d / "mini.yaml").write_text(RUN)
    r = subprocess.run([sys.executable, "-m", "vdbvp", "run", str(d / "mini.yaml"), "--out",
                        str(d / "out"), "--quiet"], cwd=ROOT, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    return d / "out" / "mini.h5"


def v_oracle(t, eps, alpha, phi):
    r = oracle.periodic_orbit(eps, alpha, phi)
    t = t % TWO_PI
    v_start = [r["v0"]] + [0.0] * (len(r["segments"]) - 1)   # interior ends sit at v = 0
    for (mode, a, b), v0 in zip(r["segments"], v_start):
        if a <= t <= b:
            return 0.0 if mode == "stick" else float(oracle.velocity(mode, v0, a, t, eps, alpha, phi))
    raise AssertionError(t)


def test_orbits_rebuilt_from_the_documented_layout(h5):
    with h5py.File(h5, "r") as f:
        assert f.attrs["format"] == "vdbvp-run/2" and f.attrs["system"] == "vds"
        states = list(f.attrs["states"])
        g = f["cs1"]
        cols = list(g["params"].attrs["columns"])
        assert cols == list(f.attrs["parameters"]) == ["eps", "alpha", "phi"]
        assert list(g["outputs"].attrs["columns"]) == ["mean_velocity"]
        n = g["params"].shape[0]
        assert g["labels"].shape == (n,) and n >= 8
        worst = 0.0
        for step in range(0, n, 3):
            eps, alpha, phi = g["params"][step]
            for piece in g["segments"]:
                s = g["segments"][piece]
                assert list(s["states"].attrs["columns"]) == states
                t = s["times"][step]
                v = s["states"][step, :, states.index("v")]
                ref = [v_oracle(x, eps, alpha, phi) for x in t]
                worst = max(worst, float(np.max(np.abs(v - ref))))
            vbar = g["outputs"][step, 0]
            assert vbar == pytest.approx(oracle.periodic_orbit(eps, alpha, phi)["mean_velocity"],
                                         abs=1e-9)
    assert worst < 1e-7, worst          # Gauss nodes: O(h^(ncol+1)), not superconvergent


def test_reader_matches_the_file(h5):
    from vdbvp.io import read_branch
    data = read_branch(h5, "cs1")
    with h5py.File(h5, "r") as f:
        np.testing.assert_array_equal(data.params, f["cs1"]["params"][()])
        assert data.signature == ["I1", "I3", "I4"] and data.system_ref == "vds"
    t, y = data.orbit(2)
    assert t.shape[0] == y.shape[0] and np.all(np.diff(t) >= -1e-12)
    assert np.array_equal(data.column("eps"), data.params[:, 0])
    assert [sp["kind"] for sp in data.special_points][-1] in ("CS", "EP", "SV")


def test_reader_errors(tmp_path, h5):
    from vdbvp.io import RunFileError, read_branch
    with pytest.raises(RunFileError, match="no such file"):
        read_branch(tmp_path / "missing.h5", "cs1")
    (tmp_path / "text.h5").write_text("not hdf5")
    with pytest.raises(RunFileError, match="cannot read it as HDF5"):
        read_branch(tmp_path / "text.h5", "cs1")
    with pytest.raises(RunFileError, match="no branch 'nope'"):
        read_branch(h5, "nope")
