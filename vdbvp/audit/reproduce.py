"""``vdbvp reproduce``: every run file in problems/, then a table of the paper's claims.

Each claim row: the claim, the paper's value, ours (from the run outputs), an
independent check (the closed-form solution in vdbvp/audit/vds_oracle.py, which shares
no code with the solvers) and a verdict. Run files run in parallel processes.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import time
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from ..io import write_json, write_text

PI = math.pi


def _one(path):
    """A task: one run file into a fresh temporary folder; its files come back as
    bytes ({relative path: bytes}) for the caller to write (a retried task cannot
    leave a half-written folder behind)."""
    import tempfile

    from ..app.runs import run_file
    t = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="vdbvp-reproduce-") as tmp:
        run_file(path, Path(tmp) / "out", quiet=True)
        files = {str(f.relative_to(Path(tmp) / "out")): f.read_bytes()
                 for f in sorted((Path(tmp) / "out").rglob("*")) if f.is_file()}
    return files, time.perf_counter() - t


def run_all(problems: Path, out: Path, engine) -> dict:
    """Every run file of ``problems`` (but those with ``reproduce: false``, e.g. a long
    sweep), each a task of ``engine``, written to ``out/<stem>`` as it arrives."""
    from ..app.config import load_run
    from ..app.outdir import OutputFolder
    from ..io import atomic_path
    files = [f for f in sorted(problems.glob("*.yaml")) if load_run(f).reproduce]
    # the slow multi-panel files first, so that two workers finish together
    files.sort(key=lambda f: -len(f.read_text()))
    times = {}

    def arrived(i, result):
        data, sec = result
        with OutputFolder.open(out / files[i].stem, force=True) as folder:   # regenerated
            for rel, blob in data.items():
                (folder.path / rel).parent.mkdir(parents=True, exist_ok=True)
                with atomic_path(folder.path / rel) as tmp:
                    tmp.write_bytes(blob)
        times[files[i].stem] = sec
    engine.map(_one, files, [f"run {f.name}" for f in files], arrived)
    return times


def _oracle(root: Path):
    from . import vds_oracle
    return vds_oracle


def _json(p: Path) -> dict:
    return json.loads(p.read_text())


def _rows(d: Path, name: str) -> list:
    with open(d / f"{name}.csv") as f:
        return [{k: (float(v) if k not in ("label",) else v) for k, v in r.items()}
                for r in csv.DictReader(f)]


def _bisect(f, a, b, n=45):
    fa = f(a)
    for _ in range(n):
        m = 0.5 * (a + b)
        if f(m) == fa:
            a = m
        else:
            b = m
    return 0.5 * (a + b)


def claims(out: Path, root: Path) -> list:
    """The table: one dict per claim (see module docstring)."""
    orc = _oracle(root)
    rows = []

    def add(claim, paper, ours, check, ok, note=""):
        rows.append({"claim": claim, "paper": paper, "ours": ours, "check": check,
                     "verdict": ok if isinstance(ok, str) else ("agrees" if ok else "DIFFERS"),
                     "note": note})

    # Figs. 2 and 4: signatures
    printed = {"fig2": "I1,I3,I4,I5", "a": "I1,I3,I5", "b": "I4,I2,I7", "c": "I1,I3,I2,I4,I5",
               "d": "I1,I3,I4,I5", "e": "I4,I3,I1,I7", "f": "I4,I3,I7"}
    types = {"fig2": "E4", "a": "E1", "b": "E2", "c": "E3", "d": "E4", "e": "E5", "f": "E6"}
    for fig in ("fig2", "fig4"):
        for o in _json(out / fig / "run.json")["orbits"]:
            name = o["name"]
            ours = ",".join(o["signature"])
            p = o["parameters"]
            check = "-"
            if orc:
                r = orc.periodic_orbit(p["eps"], p["alpha"], p["phi"])
                err = max(abs(a - b) for a, b in zip(o["switch_times"], r["switch_times"]))
                check = f"oracle: {r['orbit_type']}, switch times agree to {err:.1e}"
            label = "Fig. 2" if fig == "fig2" else f"Fig. 4({name})"
            if name == "e":
                add(f"{label} signature ({types[name]})", "{" + printed[name] + "}",
                    "{" + ours + "}", check, "paper misprint",
                    "I1 ends in forward slip and cannot precede I7 (eq. 18); "
                    "see docs/paper-discrepancies.md")
            else:
                add(f"{label} signature ({types[name]})", "{" + printed[name] + "}",
                    "{" + ours + "}", check, ours == printed[name] and o["orbit_type"] == types[name])

    # Fig. 3: regions and types
    f3 = _json(out / "fig3" / "run.json")
    d = f3["discovery"]
    nreg, ntyp = len(d["regions"]), len({r["type"] for r in d["regions"]})
    add("Fig. 3: regions / stick-slip types (alpha = 0.456)", "8 / 6", f"{nreg} / {ntyp}",
        f"no unexplained type change on the {d['verify'][0]}x{d['verify'][1]} grid"
        if not d["unexplained"] else f"{len(d['unexplained'])} unexplained", nreg == 8 and ntyp == 6)
    add("Fig. 3: curves", "cs1-cs4, ad1, ad2",
        ", ".join(sorted(b["name"] for b in f3["branches"])), "discovered, not seeded",
        sorted(b["name"] for b in f3["branches"]) == ["ad1", "ad2", "cs1", "cs2", "cs3", "cs4"])

    # Fig. 5: areas as alpha grows
    f5 = {p["name"]: _json(out / "fig5" / p["dir"] / "run.json")["discovery"]["areas"]
          for p in _json(out / "fig5" / "run.json")["panels"]}
    ref5 = {k: _oracle_areas(orc, alpha=al) for k, al in (("a", 0.2), ("b", 0.45), ("c", 0.7))} \
        if orc else None

    def monotone(a, trend):
        return all(x > y for x, y in zip(a, a[1:])) if trend == "shrinks" else \
            all(x < y for x, y in zip(a, a[1:]))
    for t, trend in (("E3", "shrinks"), ("E6", "shrinks"), ("E1", "expands"), ("E2", "expands"),
                     ("E4", "expands"), ("E5", "expands")):
        a = [f5[k].get(t, 0.0) for k in ("a", "b", "c")]
        check = "-"
        if ref5:
            b = [ref5[k].get(t, 0.0) for k in ("a", "b", "c")]
            check = "oracle, 16x10 grid: " + ", ".join(f"{x:.3f}" for x in b) + \
                (" (same trend)" if monotone(b, trend) else " (OTHER TREND)")
        add(f"Fig. 5: region {t} {trend} as alpha = 0.2, 0.45, 0.7", trend,
            "areas " + ", ".join(f"{x:.3f}" for x in a), check, monotone(a, trend))

    # Fig. 6 and 7: which of E1/E2 exist
    def present(fig, panel):
        return {r["type"] for r in _json(out / fig / panel / "run.json")["discovery"]["regions"]}

    def confirm(fig, panel, wanted):
        """Independent: the oracle's type at each wanted region's label point."""
        if not orc:
            return "-"
        rec = _json(out / fig / panel / "run.json")
        xn, yn = rec["plane"]["x"]["name"], rec["plane"]["y"]["name"]
        got = []
        for r in rec["discovery"]["regions"]:
            if r["type"] in wanted:
                p = dict(rec["fixed"], **{xn: r["x"], yn: r["y"]})
                got.append(f"{r['type']}->{orc.periodic_orbit(p['eps'], p['alpha'], p['phi'])['orbit_type']}")
        return "oracle at the region points: " + (", ".join(got) or "none")
    s6 = {k: present("fig6", k) for k in "abc"}
    add("Fig. 6(a), phi = pi/3: E2 exists, E1 does not", "E2 yes, E1 no",
        f"E2 {'yes' if 'E2' in s6['a'] else 'no'}, E1 {'yes' if 'E1' in s6['a'] else 'no'}",
        confirm("fig6", "a", ("E1", "E2")), "E2" in s6["a"] and "E1" not in s6["a"])
    for k, ph in (("b", "2pi/3"), ("c", "4pi/3")):
        add(f"Fig. 6({k}), phi = {ph}: E1 exists", "yes", "yes" if "E1" in s6[k] else "no",
            confirm("fig6", k, ("E1",)), "E1" in s6[k])
    ss = [b for b in _json(out / "fig6" / "b" / "run.json")["branches"] if b["kind"] ==
          "switching_sliding"]
    add("Fig. 6(b): a switching-sliding curve ss1", "ss1", ss[0]["name"] if ss else "none",
        "E1|E4 boundary, see docs/bifurcations.md", bool(ss))
    s7 = {k: present("fig7", k) for k in "abc"}
    a7 = {k: _json(out / "fig7" / k / "run.json")["discovery"]["areas"] for k in "abc"}
    add("Fig. 7(a), eps = 0.4: no E1, no E2", "none",
        ", ".join(sorted(t for t in s7["a"] if t in ("E1", "E2"))) or "none",
        "types on the 32x20 grid (simulator)", not ({"E1", "E2"} & s7["a"]))
    add("Fig. 7(b), eps = 0.6: E1 and E2 appear", "both",
        ", ".join(sorted(t for t in s7["b"] if t in ("E1", "E2"))) or "none",
        confirm("fig7", "b", ("E1", "E2")), {"E1", "E2"} <= s7["b"])
    grow = all(a7["c"].get(t, 0) > a7["b"].get(t, 0) for t in ("E1", "E2"))
    add("Fig. 7(c), eps = 0.8: E1 and E2 expand", "expand",
        "areas E1 {:.3f} -> {:.3f}, E2 {:.3f} -> {:.3f}".format(
            a7["b"].get("E1", 0), a7["c"].get("E1", 0), a7["b"].get("E2", 0), a7["c"].get("E2", 0)),
        "area of the 32x20 type grid (simulator)", grow)

    # Sec. 4.2 and Figs. 8, 9, 10: drift
    f8 = _json(out / "fig8" / "run.json")
    ends = [s for b in f8["branches"] for s in b["special_points"]
            if s["type"] == "CS" and abs(s["phi"] - PI / 2) < 1e-6]
    thr = min(s["eps"] for s in ends) if ends else float("nan")
    check = "-"
    if orc:
        ref = _bisect(lambda e: orc.periodic_orbit(e, 0.456, PI / 2)["orbit_type"], 0.70, 0.75)
        check = f"oracle: cs1 crosses phi = pi/2 at eps = {ref:.7f}"
    add("Sec. 4.2: eps threshold above which drift is forward exactly for phi in (pi/2, 3pi/2)",
        "0.7239", f"{thr:.7f}", check, abs(thr - 0.7239) < 5e-5,
        "beyond the printed precision; see docs/paper-discrepancies.md")
    phis = np.concatenate([[r["phi"] for r in _rows(out / "fig8", b["name"])]
                           for b in f8["branches"]])
    inside = np.sum(((phis > PI / 2 + 1e-9) & (phis < PI - 1e-9)) |
                    ((phis > 3 * PI / 2 + 1e-9) & (phis < 2 * PI - 1e-9)))
    add("Sec. 4.2: forward for phi in (pi/2, pi), backward in (3pi/2, 2pi), any eps",
        "no zero drift there", f"{inside} zero-drift points there", "fig8 curves", inside == 0)
    f10 = _json(out / "fig10" / "run.json")
    p10 = {b["name"]: _rows(out / "fig10", b["name"]) for b in f10["branches"]}
    lefts = [min(r["phi"] for r in rs) for rs in p10.values() if min(r["phi"] for r in rs) < PI]
    rights = [min(r["phi"] for r in rs) for rs in p10.values() if min(r["phi"] for r in rs) > PI]
    a_thr = [s["alpha"] for b in f10["branches"] for s in b["special_points"]
             if s["type"] == "CS" and abs(s["phi"] - PI / 2) < 1e-6]
    c1 = c2 = c3 = "-"
    if orc:
        f = lambda p: orc.periodic_orbit(0.6, 1.0, p)["mean_velocity"]  # noqa: E731
        c1 = f"oracle: v̄ = 0 at alpha = 1, phi = {brentq(f, 1.1, 1.5, xtol=1e-12):.6f}"
        c2 = f"oracle: {brentq(f, 1.1 + PI, 1.5 + PI, xtol=1e-12):.6f}"
        c3 = "oracle: E4/E3 at phi = pi/2: alpha = {:.7f}".format(
            _bisect(lambda a: orc.periodic_orbit(0.6, a, PI / 2)["orbit_type"], 0.1, 0.3))
    lo = min(lefts) if lefts else float("nan")
    hi = min(rights) if rights else float("nan")
    add("Fig. 10 (eps = 0.6): backward for phi in (0, 1.2795), any alpha", "1.2795",
        f"{lo:.6f}", c1, abs(lo - 1.2795) < 5e-5)
    add("Fig. 10 (eps = 0.6): forward for phi in (pi/2, 4.4211), any alpha", "4.4211",
        f"{hi:.6f}", c2, abs(hi - 4.4211) < 5e-5)
    at = min(a_thr) if a_thr else float("nan")
    add("Fig. 10 (eps = 0.6): alpha below which drift is forward exactly for (pi/2, 3pi/2)",
        "0.2278", f"{at:.7f}", c3, abs(at - 0.2278) < 5e-5,
        "beyond the printed precision; see docs/paper-discrepancies.md")
    f9 = {o["name"]: o for o in _json(out / "fig9" / "run.json")["orbits"]}
    add("Fig. 9(a) eps 0.5, phi pi/2: forward", "v̄ > 0", f"{f9['a']['mean_velocity']:.6f}",
        "-", f9["a"]["mean_velocity"] > 0)
    add("Fig. 9(b) eps 0.5, phi 3pi/2: backward", "v̄ < 0", f"{f9['b']['mean_velocity']:.6f}",
        "-", f9["b"]["mean_velocity"] < 0)
    cands = []                            # the curves through eps = 0.4271, interpolated
    for b in f8["branches"]:
        rs = sorted(_rows(out / "fig8", b["name"]), key=lambda r: r["eps"])
        es = [r["eps"] for r in rs]
        if es[0] < 0.4271 < es[-1] and abs(rs[0]["phi"] - rs[-1]["phi"]) < 1:
            cands.append(float(np.interp(0.4271, es, [r["phi"] for r in rs])))
    curve_phi = min(cands, key=lambda p: abs(p - 1.1121)) if cands else float("nan")
    check = "-"
    if orc:
        ph = brentq(lambda p: orc.periodic_orbit(0.4271, 0.456, p)["mean_velocity"], 1.0, 1.3,
                    xtol=1e-13)
        check = f"oracle: v̄ = 0 at phi = {ph:.7f}"
    add("Fig. 9(c): (eps, phi) = (0.4271, 1.1121) has zero drift", "1.1121",
        f"v̄ = {f9['c']['mean_velocity']:.1e}; fig8 curve at eps 0.4271: phi {curve_phi:.5f}",
        check, abs(curve_phi - 1.1121) < 5e-5)
    return rows


def _oracle_areas(orc, alpha: float, nx: int = 16, ny: int = 10) -> dict:
    """Areas of the orbit types in (phi, eps) by the closed form, on cell centres."""
    xs = (np.arange(nx) + 0.5) * 2 * PI / nx
    ys = 0.001 + (np.arange(ny) + 0.5) * 0.998 / ny
    cell = (2 * PI / nx) * (0.998 / ny)
    out = {}
    for y in ys:
        for x in xs:
            t = orc.periodic_orbit(y, alpha, x)["orbit_type"]
            out[t] = out.get(t, 0.0) + cell
    return out


def report(rows: list, times: dict, workers: int, machine: str) -> str:
    ok = sum(r["verdict"] == "agrees" for r in rows)
    lines = ["# Reproduction of Li & Jiang (2018)", "",
             "Generated by `vdbvp reproduce --report docs/reproduction.md`; do not edit by hand.", "",
             f"{len(rows)} claims: {ok} agree, "
             f"{sum(r['verdict'] == 'DIFFERS' for r in rows)} differ (beyond the paper's "
             f"printed precision), {sum(r['verdict'] == 'paper misprint' for r in rows)} "
             "misprint.", "",
             "| claim | paper | ours | independent check | verdict |", "|---|---|---|---|---|"]
    for r in rows:
        v = r["verdict"] + (f" ({r['note']})" if r["note"] and r["verdict"] != "agrees" else "")
        lines.append(f"| {r['claim']} | {r['paper']} | {r['ours']} | {r['check']} | {v} |")
    lines += ["", f"Run times with {workers} worker(s) on {machine}:", ""]
    lines += [f"- {k}: {v:.1f} s" for k, v in sorted(times.items()) if k != "_total"]
    lines.append(f"- total wall time: {times.get('_total', float('nan')):.1f} s")

    return "\n".join(lines) + "\n"


def reproduce(out: Path, workers: int, report_path: Path | None = None,
              root: Path | None = None, engine=None) -> dict:
    from ..app.provenance import machine
    root = root or Path.cwd()
    problems = root / "problems"
    if not problems.is_dir():
        from ..errors import VdbvpError
        raise VdbvpError(f"no problems/ folder in {root}; run vdbvp reproduce from the "
                         "repository root")
    t0 = time.perf_counter()
    from ..app.engine import SerialEngine
    times = run_all(problems, out, engine or SerialEngine())
    times["_total"] = time.perf_counter() - t0
    rows = claims(out, root)
    text = report(rows, {k: v for k, v in times.items()}, workers, machine())
    write_text(out / "reproduction.md", text)
    write_json(out / "reproduction.json", {"claims": rows, "times": times, "workers": workers})
    if report_path:
        write_text(report_path, text)
    return {"claims": rows, "times": times}
