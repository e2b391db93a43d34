import math
import sys
from pathlib import Path

import pytest


ALPHA = 0.456
# The paper's points (alpha = 0.456): Fig. 2 and the six panels of Fig. 4.
PAPER_POINTS = {
    "fig2": (0.6, 2 * math.pi / 3),
    "fig4a": (0.8, math.pi),
    "fig4b": (0.8, 0.0),
    "fig4c": (0.8, 2 * math.pi / 3),
    "fig4d": (0.6, 2 * math.pi / 3),
    "fig4e": (0.6, 5 * math.pi / 3),
    "fig4f": (0.2, 2 * math.pi / 3),
}


@pytest.fixture(scope="session")
def vds():
    from vdbvp.systems import VDS
    return VDS


def draw_by_type(seed: int, per_type: int, eps_range: dict, max_draws: int):
    """``per_type`` random (eps, alpha, phi, oracle orbit) of each orbit type.

    Each draw targets a type still short of its quota (through its eps range);
    the point is kept for whatever type the oracle finds, if that type still
    needs points. Points are not filtered otherwise.
    """
    import numpy as np

    from vdbvp.audit import vds_oracle as oracle
    rng = np.random.default_rng(seed)
    sample = {t: [] for t in eps_range}
    for k in range(max_draws):
        short = [t for t in eps_range if len(sample[t]) < per_type]
        if not short:
            return sample
        lo, hi = eps_range[short[k % len(short)]]
        p = (float(rng.uniform(lo, hi)), float(rng.uniform(0, 1)),
             float(rng.uniform(0, 2 * math.pi)))
        ref = oracle.periodic_orbit(*p)
        if ref["orbit_type"] in short:
            sample[ref["orbit_type"]].append((*p, ref))
    raise RuntimeError(f"sample quota not met: { {t: len(s) for t, s in sample.items()} }")


# ---------------------------------------------------------------- a tiny sweep
# Two slices of a small corner of Fig. 3 (cs1 only, short curves): what the sweep,
# engine and cluster tests run. Not a problem file: `vdbvp reproduce` never sees it.
MINI_SWEEP = """\
problem: mini
title: "a tiny sweep"
fixed: {}
sweep: {alpha: [0.42, 0.48]}
plane:
  x: {name: phi, min: 1.9, max: 2.3}
  y: {name: eps, min: 0.62, max: 0.78}
collocation: {ntst: 5, ncol: 4}
atlas: {h0: 0.01, h_max: 0.06, max_steps: 40}
discover: {grid: [2, 2], verify: [4, 2], max_steps: 14}
"""
# what may differ between two runs of the same results: timings (also the multipliers'
# cost), the engine, and where the run file lives (a restart needs its folder)
TIMINGS = {"wall_time", "time_per_step", "task_time", "engine", "seconds", "ms_per_point",
           "file", "system_dir"}


def vdbvp_cli(*args, timeout=600):
    import subprocess
    root = Path(__file__).resolve().parents[1]
    return subprocess.run([sys.executable, "-m", "vdbvp", *map(str, args)], cwd=root,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="session")
def mini_file(tmp_path_factory):
    """The tiny sweep's run file."""
    f = tmp_path_factory.mktemp("mini") / "mini.yaml"
    f.write_text(MINI_SWEEP)
    return f


@pytest.fixture(scope="session")
def mini_sweep(mini_file):
    """(run file, output folder) of the tiny sweep, run once, serially, by the CLI
    (about 10 s of CPU: the tests that use it are marked slow)."""
    out = mini_file.parent / "serial"
    r = vdbvp_cli("run", mini_file, "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    return mini_file, out


def without_timings(obj):
    """A run.json without what may differ between runs of the same results (TIMINGS)."""
    if isinstance(obj, dict):
        return {k: without_timings(v) for k, v in obj.items() if k not in TIMINGS}
    if isinstance(obj, list):
        return [without_timings(v) for v in obj]
    return obj


def assert_same_results(a: Path, b: Path) -> None:
    """Two output folders hold the same results: the same files, CSV files equal byte
    for byte (floats are written by repr: equal to the last digit), run.json equal
    but for timings and the engine, HDF5 files with equal groups, attributes, data."""
    import json

    import h5py
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert files, "no results"
    for rel in files:
        x, y = a / rel, b / rel
        if rel.suffix == ".csv":
            assert x.read_bytes() == y.read_bytes(), rel
        elif rel.suffix == ".json":
            assert without_timings(json.loads(x.read_text())) == \
                without_timings(json.loads(y.read_text())), rel
        elif rel.suffix == ".h5":
            with h5py.File(x, "r") as f, h5py.File(y, "r") as g:
                names = []
                f.visit(names.append)
                other = []
                g.visit(other.append)
                assert names == other, rel
                for n in [""] + names:
                    fx, gx = (f[n] if n else f), (g[n] if n else g)
                    assert sorted(fx.attrs) == sorted(gx.attrs), (rel, n)
                    for k in set(fx.attrs) - TIMINGS:
                        assert _equal(fx.attrs[k], gx.attrs[k]), (rel, n, k)
                    if isinstance(fx, h5py.Dataset):
                        assert _equal(fx[()], gx[()]), (rel, n)


def _equal(x, y) -> bool:
    import numpy as np
    x, y = np.asarray(x), np.asarray(y)
    if x.dtype.kind == "f":
        return np.array_equal(x, y, equal_nan=True)       # NaN residuals of end points
    return np.array_equal(x, y)
