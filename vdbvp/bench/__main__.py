"""Benchmarks (not part of the test run): ``python -m vdbvp.bench [--json FILE]``.

(a) time per continuation step on cs1 (alpha = 0.456), with the eps error of
    every point against the closed-form crossing-sliding condition;
(b) wall time of the figure runs (fig3 + fig8; ``vdbvp reproduce`` does not exist yet);
(c) cold start of ``vdbvp run problems/fig3.yaml`` up to its first continuation point;
(d) time per step as NTST doubles;
(e) peak memory (max RSS).
Each for the IPOPT corrector (the default) and the Newton corrector.
"""

from __future__ import annotations

from ..app.provenance import machine

import argparse
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

ALPHA = 0.456


# ---- closed form of cs1, independent of the package's solvers
def _cs1_residual(eps: float, phi: float) -> float:
    """h_b at the end of the forward slip that starts at the stick exit h_f = 0."""
    a = ALPHA

    def h_f(t):
        return math.sin(t) - eps * (1 + a * math.sin(t + phi))
    ts = np.linspace(0, 2 * math.pi, 2001)
    hv = [h_f(t) for t in ts]
    k = next(i for i in range(len(ts) - 1) if hv[i] < 0 <= hv[i + 1])
    t0 = brentq(h_f, ts[k], ts[k + 1], xtol=1e-15)

    def v(t):
        d = t - t0
        return math.cos(t0) - math.cos(t) - eps * (d - a * (math.cos(t + phi) - math.cos(t0 + phi)))
    grid = np.linspace(t0 + 1e-3, t0 + 2 * math.pi, 4001)
    vals = [v(t) for t in grid]
    j = next(i for i in range(len(grid) - 1) if vals[i] > 0 >= vals[i + 1])
    ts_ = brentq(v, grid[j], grid[j + 1], xtol=1e-15)
    return math.sin(ts_) + eps * (1 + a * math.sin(ts_ + phi))


def cs1_eps_error(eps: float, phi: float) -> float:
    """|eps - eps*(phi)| from the closed-form condition, by a secant step."""
    g0, d = _cs1_residual(eps, phi), 1e-7
    g1 = _cs1_residual(eps + d, phi)
    return abs(g0 * d / (g1 - g0))


def _branch(corrector: str, ntst: int = 6, ncol: int = 5, max_steps: int = 400):
    from ..core.atlas import AtlasOptions
    from ..core.collocation import Collocation
    from ..app.runs import run_branch
    from ..app.schema import load_run
    from ..systems import VDS
    cfg = load_run(Path(__file__).resolve().parents[1] / "problems" / "fig3.yaml") \
        if (Path(__file__).resolve().parents[1] / "problems" / "fig3.yaml").exists() else None
    if cfg is None:
        raise SystemExit("run the benchmark from a source checkout (needs problems/fig3.yaml)")
    br = dict(next(b for b in cfg["branches"] if b["name"] == "cs1"), max_steps=max_steps)
    opts = AtlasOptions(**{**cfg.get("atlas", {}), "corrector": corrector})
    return run_branch(cfg, br, VDS, Collocation(ntst=ntst, ncol=ncol, adapt=False), opts)


def bench_steps(corrector: str, ntst: int = 6, ncol: int = 5) -> dict:
    res = _branch(corrector, ntst=ntst, ncol=ncol)
    two = res["continuation"]
    secs = np.array([c.seconds for c in res["charts"] if c.seconds > 0])
    errs = []
    for c in res["charts"][:: max(1, len(res["charts"]) // 40)]:
        eps, _, phi = two.params_of(c.u)
        try:
            errs.append(cs1_eps_error(eps, phi))
        except StopIteration:
            pass
    return {"corrector": corrector, "ntst": ntst, "ncol": ncol, "unknowns": two.bvp.nw + 2,
            "points": len(res["charts"]), "steps_timed": len(secs),
            "median_ms": 1e3 * float(np.median(secs)),
            "q25_ms": 1e3 * float(np.percentile(secs, 25)),
            "q75_ms": 1e3 * float(np.percentile(secs, 75)),
            "max_eps_error": float(max(errs)), "points_checked": len(errs),
            "atlas_stats": dict(two.atlas.stats)}


def bench_ntst(corrector: str) -> list:
    out = []
    for ntst in (3, 6, 12, 24, 48):
        res = _branch(corrector, ntst=ntst, max_steps=40)
        secs = [c.seconds for c in res["charts"] if c.seconds > 0]
        out.append({"ntst": ntst, "unknowns": res["continuation"].bvp.nw + 2,
                    "median_ms": 1e3 * float(np.median(secs))})
    return out


def bench_runs(corrector: str, root: Path) -> dict:
    out = {}
    for fig in ("fig3", "fig8"):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "vdbvp.cli", "run", str(root / "problems" /
                        f"{fig}.yaml"), "--out", f"/tmp/vdbvp-bench-{fig}", "--quiet"],
                       check=True, env=dict(os.environ, VDBVP_CORRECTOR=corrector),
                       capture_output=True)
        out[fig] = time.perf_counter() - t
    out["total"] = sum(out.values())
    return out


def first_point() -> None:
    """What a cold ``vdbvp run problems/fig3.yaml`` does up to its first continuation
    point: read and check the file, simulate, build and solve the BVP, one step."""
    from ..core.atlas import AtlasOptions
    from ..core.bvp import SignatureProblem
    from ..core.collocation import Collocation
    from ..core.continuation import Continuation
    from ..app.schema import load_run          # checks the file as the runner does
    from ..core.simulate import periodic_orbit
    from ..systems import VDS
    cfg = load_run(Path(__file__).resolve().parents[1] / "problems" / "fig3.yaml")
    br = cfg["branches"][0]
    params = dict(cfg["fixed"], **br["start"])
    orbit = periodic_orbit(VDS, params)
    prob = SignatureProblem(VDS, orbit.cyclic_signature)
    lp = br["locate"]["parameter"]
    fixed = {k: v for k, v in params.items() if k != lp}
    one = Continuation(prob, [lp], fixed, [], Collocation(**cfg.get("collocation", {})),
                       AtlasOptions(**{**cfg.get("atlas", {}), "max_steps": 1,
                                       "corrector": os.environ.get("VDBVP_CORRECTOR", "ipopt")}),
                       {lp: (0.001, 0.999)})
    sol = one.bvp.solve(params, orbit)
    one.watch_margins(one.u_of(sol.w, params))
    br = one.run(one.start(sol.w, params, {lp: 1}))
    assert len(br.charts) >= 2


def bench_cold(corrector: str) -> float:
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "vdbvp.bench", "--first-point"], check=True,
                   env=dict(os.environ, VDBVP_CORRECTOR=corrector))
    return time.perf_counter() - t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vdbvp.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    ap.add_argument("--first-point", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true", help="skip the NTST sweep and figure runs")
    args = ap.parse_args(argv)
    if args.first_point:
        first_point()
        return 0
    root = Path(__file__).resolve().parents[1]
    results = {"machine": machine(), "correctors": {}}
    for corr in ("ipopt", "newton"):
        r = {"steps": bench_steps(corr), "cold_start_s": bench_cold(corr)}
        if corr == "newton":
            r["steps_small_mesh"] = bench_steps(corr, ntst=4, ncol=5)
        if not args.quick:
            r["ntst"] = bench_ntst(corr)
            r["runs_s"] = bench_runs(corr, root)
        results["correctors"][corr] = r
    results["peak_rss_mb"] = max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                                 resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss) / 1024
    print(f"machine: {results['machine']}")
    for corr, r in results["correctors"].items():
        for key in ("steps", "steps_small_mesh"):
            if key not in r:
                continue
            s = r[key]
            print(f"[{corr}] (a) cs1, NTST={s['ntst']} NCOL={s['ncol']} ({s['unknowns']} unknowns): "
                  f"{s['points']} points, step median {s['median_ms']:.2f} ms (IQR "
                  f"{s['q25_ms']:.2f}-{s['q75_ms']:.2f}), max eps error {s['max_eps_error']:.1e} "
                  f"over {s['points_checked']} points; {s['atlas_stats']}")
        print(f"[{corr}] (c) cold start to first point: {r['cold_start_s']:.2f} s")
        for row in r.get("ntst", []):
            print(f"[{corr}] (d) ntst {row['ntst']:3d}: {row['unknowns']:5d} unknowns, "
                  f"{row['median_ms']:.2f} ms/step")
        if "runs_s" in r:
            print(f"[{corr}] (b) fig3 {r['runs_s']['fig3']:.1f} s + fig8 {r['runs_s']['fig8']:.1f} s "
                  f"= {r['runs_s']['total']:.1f} s (sequential; no `vdbvp reproduce` yet)")
    print(f"(e) peak memory (max RSS of this process or a child): {results['peak_rss_mb']:.0f} MB")
    if args.json:
        from ..io import write_json
        write_json(args.json, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
