"""The paper's claims, one function per figure, each returning its Claim rows.

Every function reads the run outputs of ``vdbvp reproduce`` (through run_output)
and checks them with the closed-form oracle (through checks). ``CLAIMS`` is the
registry, in the order of the report.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np

from . import checks, vds_oracle
from .claims import Claim, VsCheck, VsPaper, agrees, matches, numeric_claim
from .run_output import Orbit, Run, RunOutputError, read_run

PI = math.pi
ALPHA = 0.456
SWITCH_TOL = 1e-9            # switch times, ours against the oracle
VELOCITY_TOL = 1e-9          # mean velocities, ours against the oracle
THRESHOLD_TOL = 1e-6         # thresholds and zeros, ours against the oracle
CELL_TOL = 0.005             # fraction of grid cells whose type may differ
DISCREPANCIES = "see docs/paper-discrepancies.md"


def _orbit(run: Run, name: str) -> Orbit:
    o = next((o for o in run.orbits if o.name == name), None)
    if o is None:
        raise RunOutputError(f"{run.folder}/run.json: no orbit {name!r}")
    return o


# --------------------------------------------------------------------------
# Figs. 2 and 4: signatures, in the triplets of eq. 18
# --------------------------------------------------------------------------
PRINTED_SIGNATURES = (       # (run, orbit, label, printed signature, printed type)
    ("fig2", "fig2", "Fig. 2", ("I1", "I3", "I4", "I5"), "E4"),
    ("fig4", "a", "Fig. 4(a)", ("I1", "I3", "I5"), "E1"),
    ("fig4", "b", "Fig. 4(b)", ("I4", "I2", "I7"), "E2"),
    ("fig4", "c", "Fig. 4(c)", ("I1", "I3", "I2", "I4", "I5"), "E3"),
    ("fig4", "d", "Fig. 4(d)", ("I1", "I3", "I4", "I5"), "E4"),
    ("fig4", "e", "Fig. 4(e)", ("I4", "I3", "I1", "I7"), "E5"),
    ("fig4", "f", "Fig. 4(f)", ("I4", "I3", "I7"), "E6"),
)
MODE = {"I1": "stick", "I2": "stick", "I3": "forward", "I4": "backward", "I5": "stick",
        "I6": "forward", "I7": "backward"}
NEXT = {"I1": ("forward",), "I2": ("backward",),          # eq. 18: stick ends on h_f / h_b
        "I3": ("stick", "backward"), "I4": ("stick", "forward")}   # v = 0: eq. 12


def broken_link(signature) -> str:
    """Why a signature cannot be an orbit by eq. 18 ("" if every link holds)."""
    for i, (a, b) in enumerate(zip(signature, signature[1:])):
        if a not in NEXT:
            return f"{a} ends at t = 2*pi but is segment {i + 1} of {len(signature)}"
        if MODE[b] not in NEXT[a]:
            return (f"{a} ends towards {' or '.join(NEXT[a])} and cannot precede {b} "
                    f"({MODE[b]}; eq. 18)")
    if signature[-1] in NEXT:
        return f"the last segment {signature[-1]} does not end at t = 2*pi"
    return ""


def _signature_claim(label: str, printed: tuple, ptype: str, o: Orbit) -> Claim:
    ref = checks.orbit(o.params)
    if ref is None:
        check, vs_check = "the oracle failed at this point", VsCheck.NONE
    else:
        sig = tuple(vds_oracle.triplets(ref))
        same_n = len(ref["switch_times"]) == len(o.switch_times)
        dt = max((abs(a - b) for a, b in zip(ref["switch_times"], o.switch_times)),
                 default=0.0) if same_n else math.inf
        vs_check = agrees(sig == o.signature and ref["orbit_type"] == o.orbit_type
                          and dt <= SWITCH_TOL)
        check = (f"oracle: {{{','.join(sig)}}} {ref['orbit_type']}, switch times "
                 f"within {dt:.1e}")
    note = ""
    if o.signature == printed and o.orbit_type == ptype:
        vs_paper = VsPaper.MATCHES
    elif broken_link(printed):
        vs_paper, note = VsPaper.MISPRINT, f"{broken_link(printed)}; {DISCREPANCIES}"
    else:
        vs_paper = VsPaper.DIFFERS
    return Claim(f"{label} signature ({ptype})", "{" + ",".join(printed) + "}",
                 "{" + ",".join(o.signature) + "} " + o.orbit_type, check, vs_paper,
                 vs_check, f"same triplets and type; switch times within {SWITCH_TOL:g}",
                 note)


def signatures(out: Path, workers: int = 1) -> list:
    runs = {name: read_run(out / name) for name in ("fig2", "fig4")}
    return [_signature_claim(label, printed, ptype, _orbit(runs[run], name))
            for run, name, label, printed, ptype in PRINTED_SIGNATURES]


# --------------------------------------------------------------------------
# Fig. 3: regions and curves at alpha = 0.456
# --------------------------------------------------------------------------
FIG3_CURVES = {"cs1": "crossing_sliding", "cs2": "crossing_sliding", "cs3": "crossing_sliding",
               "cs4": "crossing_sliding", "ad1": "adding_sliding", "ad2": "adding_sliding"}


def _cells_ok(g: checks.GridCheck) -> bool:
    return g.failed == 0 and g.mismatched <= CELL_TOL * g.types.size


def _cell_tolerance(g: checks.GridCheck) -> str:
    return f"at most {int(CELL_TOL * g.types.size)} of {g.types.size} cells differ"


def curve_samples(pairs, n: int = 5) -> tuple:
    """(text, ok, samples): the oracle at ``n`` points of each (panel, run, branch) in
    ``pairs``; ok when every point separates two classes and has a vanishing margin
    of its branch's kind."""
    bad, samples, sep, van = [], [], 0, 0
    for panel, run, b in pairs:
        for s in checks.sample_curve(run, b, n):
            samples.append(s)
            sep += s.separates()
            van += s.vanishes(b.kind)
            if not (s.separates() and s.vanishes(b.kind)):
                m = "failed" if s.margin is None else f"{s.margin.kind} {s.margin.value:.1e}"
                bad.append(f"{panel}{b.name} at ({', '.join(f'{v:.4f}' for v in s.params)}): "
                           f"sides {'|'.join(s.sides)}, margin {m}")
    text = (f"oracle at {len(samples)} curve points: {sep} separate two classes, {van} have "
            f"a vanishing margin (|m| <= {checks.MARGIN_TOL:g}) of the curve's kind")
    if bad:
        text += f"; {len(bad)} do not: " + "; ".join(bad[:3]) + ("; ..." if len(bad) > 3 else "")
    return text, bool(samples) and not bad, samples


KIND_PREFIX = {"crossing_sliding": "cs", "adding_sliding": "ad", "switching_sliding": "ss"}
SLIDING = ("crossing_sliding", "adding_sliding", "switching_sliding")


def curves_claim(label: str, run: Run, kinds: tuple, n: int = 8) -> Claim:
    """The caption of a panel figure: every curve is a sliding bifurcation of the
    kind its name gives (ad, cs, ss)."""
    pairs = [(f"({k}) ", p, b) for k, p in run.panels.items() for b in p.branches]
    named = all(b.kind in kinds and b.name.startswith(KIND_PREFIX[b.kind]) for _, _, b in pairs)
    counts = Counter(KIND_PREFIX.get(b.kind, b.kind) for _, _, b in pairs)
    text, ok, _ = curve_samples(pairs, n)
    return Claim(label, " / ".join(KIND_PREFIX[k] for k in kinds) + " curves",
                 ", ".join(f"{c} {k}" for k, c in sorted(counts.items())), text,
                 matches(named and bool(pairs)), agrees(ok),
                 "every sampled point separates two oracle types and the oracle's "
                 "vanishing margin has the curve's kind")


def fig3(out: Path, workers: int = 1) -> list:
    run = read_run(out / "fig3")
    g = checks.grid_check(run, workers)
    regs = run.discovery.regions
    ours = (len(regs), len({r.type for r in regs}))
    oreg = checks.grid_regions(g.types)
    theirs = (len(oreg), len({t for t, _ in oreg}))
    rows = [Claim("Fig. 3: regions / stick-slip types (alpha = 0.456)", "8 / 6",
                  "%d / %d" % ours, f"{g.summary()}; oracle regions / types %d / %d" % theirs,
                  matches(ours == (8, 6)), agrees(ours == theirs and _cells_ok(g)),
                  f"same counts; {_cell_tolerance(g)}",
                  f"{len(run.discovery.unexplained)} unexplained type changes")]
    names = sorted((b.name, b.kind) for b in run.branches)
    text, ok, _ = curve_samples([("", run, b) for b in run.branches])
    rows.append(Claim("Fig. 3: curves (cs crossing, ad adding sliding)", "cs1-cs4, ad1, ad2",
                      ", ".join(n for n, _ in names), text,
                      matches(names == sorted(FIG3_CURVES.items())), agrees(ok),
                      "every sampled point separates two oracle types and the oracle's "
                      "vanishing margin has the curve's kind"))
    return rows


# --------------------------------------------------------------------------
# Figs. 5, 6, 7: regions as a parameter changes
# --------------------------------------------------------------------------
def _panels(out: Path, fig: str, workers: int) -> tuple:
    run = read_run(out / fig)
    return run, {k: checks.grid_check(p, workers) for k, p in run.panels.items()}


def _trend(areas: list, trend: str) -> bool:
    pairs = list(zip(areas, areas[1:]))
    return all(a > b for a, b in pairs) if trend == "shrinks" else all(a < b for a, b in pairs)


def fig5(out: Path, workers: int = 1) -> list:
    run, grids = _panels(out, "fig5", workers)
    keys = ("a", "b", "c")
    rows = []
    for t, trend in (("E3", "shrinks"), ("E6", "shrinks"), ("E1", "expands"),
                     ("E2", "expands"), ("E4", "expands"), ("E5", "expands")):
        ours = [run.panels[k].discovery.areas.get(t, 0.0) for k in keys]
        ref = [grids[k].areas().get(t, 0.0) for k in keys]
        cells = all(_cells_ok(grids[k]) for k in keys)
        rows.append(Claim(f"Fig. 5: region {t} {trend} as alpha = 0.2, 0.45, 0.7", trend,
                          "areas " + ", ".join(f"{a:.3f}" for a in ours),
                          "oracle on the same grids: " + ", ".join(f"{a:.3f}" for a in ref)
                          + f" ({sum(grids[k].mismatched for k in keys)} cells differ)",
                          matches(_trend(ours, trend)),
                          agrees(cells and _trend(ref, trend) == _trend(ours, trend)),
                          f"same trend; per grid, {_cell_tolerance(grids['a'])}"))
    rows.append(curves_claim("Fig. 5 (a)-(c): every curve is a sliding bifurcation of its "
                             "kind", run, ("crossing_sliding", "adding_sliding")))
    return rows


def _presence(run: Run, g: checks.GridCheck, label: str, paper: str, want: dict) -> Claim:
    """``want``: type -> should it be present (the paper's statement)."""
    ours = {t for t in want if t in {r.type for r in run.discovery.regions}}
    ref = {t for t in want if t in g.present()}
    def say(s):
        return ", ".join(f"{t} {'yes' if t in s else 'no'}" for t in want)
    return Claim(label, paper, say(ours), f"{g.summary()}; oracle: {say(ref)}",
                 matches(all((t in ours) == w for t, w in want.items())),
                 agrees(ours == ref and _cells_ok(g)),
                 f"same types present; {_cell_tolerance(g)}")


def fig6(out: Path, workers: int = 1) -> list:
    run, grids = _panels(out, "fig6", workers)
    rows = [_presence(run.panels["a"], grids["a"], "Fig. 6(a), phi = pi/3: E2 exists, "
                      "E1 does not", "E2 yes, E1 no", {"E2": True, "E1": False})]
    for k, ph in (("b", "2pi/3"), ("c", "4pi/3")):
        rows.append(_presence(run.panels[k], grids[k], f"Fig. 6({k}), phi = {ph}: E1 exists",
                              "E1 yes", {"E1": True}))
    b = run.panels["b"]
    ss = [br for br in b.branches if br.kind == "switching_sliding"]
    text, ok, samples = curve_samples([("(b) ", b, br) for br in ss])
    sides = {frozenset(s.sides) for s in samples}
    rows.append(Claim("Fig. 6(b): a switching-sliding curve ss1 (E1 | E4)", "ss1",
                      ", ".join(br.name for br in ss) or "none",
                      text + "; oracle sides " + ", ".join(sorted("|".join(sorted(s))
                                                                  for s in sides)),
                      matches(len(ss) == 1), agrees(ok and sides == {frozenset(("E1", "E4"))}),
                      "every sampled point has E1 and E4 on its two sides and a vanishing "
                      "switching-sliding margin"))
    rows.append(curves_claim("Fig. 6 (a)-(c): every curve is a sliding bifurcation of its "
                             "kind", run, SLIDING))
    return rows


def fig7(out: Path, workers: int = 1) -> list:
    run, grids = _panels(out, "fig7", workers)
    both = {"E1": True, "E2": True}
    rows = [_presence(run.panels["a"], grids["a"], "Fig. 7(a), eps = 0.4: no E1, no E2",
                      "E1 no, E2 no", {"E1": False, "E2": False}),
            _presence(run.panels["b"], grids["b"], "Fig. 7(b), eps = 0.6: E1 and E2 appear",
                      "E1 yes, E2 yes", both)]
    ours = {k: run.panels[k].discovery.areas for k in "bc"}
    ref = {k: grids[k].areas() for k in "bc"}
    def grow(a):
        return all(a["c"].get(t, 0.0) > a["b"].get(t, 0.0) for t in both)
    def say(a):
        return ", ".join(f"{t} {a['b'].get(t, 0):.3f} -> {a['c'].get(t, 0):.3f}" for t in both)
    rows.append(Claim("Fig. 7(c), eps = 0.8: E1 and E2 expand", "expand", "areas " + say(ours),
                      f"oracle on the same grids: {say(ref)}", matches(grow(ours)),
                      agrees(grow(ref) == grow(ours) and _cells_ok(grids["b"])
                             and _cells_ok(grids["c"])),
                      f"same trend; per grid, {_cell_tolerance(grids['b'])}"))
    rows.append(curves_claim("Fig. 7 (a)-(c): every curve is a sliding bifurcation of its "
                             "kind", run, SLIDING))
    return rows


# --------------------------------------------------------------------------
# Sec. 4.2 and Figs. 8, 9, 10: the direction of progression
# --------------------------------------------------------------------------
def _cs_at_half_pi(run: Run, coord: str) -> float:
    vals = [getattr(s, coord) for b in run.branches for s in b.special_points
            if s.label == "CS" and abs(s.phi - PI / 2) < 1e-6]
    return min(vals) if vals else math.nan


BAND_GRID = (6, 10)          # phi x eps points per band


def _bands_check(run: Run) -> tuple:
    """(no zero drift in the bands by the oracle, our curves are zero-drift curves,
    text): the oracle's drift on a grid of phi in (pi/2, pi) and (3pi/2, 2pi), and
    the oracle at sampled points of our curves."""
    nphi, neps = BAND_GRID
    eps = np.linspace(0.01, 0.99, neps)
    wrong = 0
    for lo, want in ((PI / 2, "forward"), (3 * PI / 2, "backward")):
        for ph in lo + (np.arange(nphi) + 0.5) * (PI / 2) / nphi:
            wrong += sum(checks.drift(checks.mean_velocity((e, ALPHA, ph))) != want for e in eps)
    text, on_curve, _ = curve_samples([("", run, b) for b in run.branches], 3)
    return wrong == 0, on_curve, (f"oracle drift on 2x{nphi * neps} points of the bands: "
                                  f"{wrong} not in the stated direction; {text}")


def sec42(out: Path, workers: int = 1) -> list:
    run = read_run(out / "fig8")
    thr = _cs_at_half_pi(run, "eps")
    ref = checks.type_change(lambda e: checks.oracle_type_at((e, ALPHA, PI / 2)), 0.6, 0.85)
    rows = [numeric_claim("Sec. 4.2: eps above which drift is forward exactly for phi in "
                          "(pi/2, 3pi/2)", "0.7239", thr, ref, THRESHOLD_TOL,
                          "oracle: its type changes (E4 -> E3) on phi = pi/2 at eps",
                          note=DISCREPANCIES)]
    phis = np.concatenate([[p.phi for p in b.points] for b in run.branches])
    phis = np.remainder(phis, 2 * PI)
    inside = int(np.sum(((phis > PI / 2 + 1e-9) & (phis < PI - 1e-9)) |
                        ((phis > 3 * PI / 2 + 1e-9) & (phis < 2 * PI - 1e-9))))
    none_there, on_curve, text = _bands_check(run)
    rows.append(Claim("Sec. 4.2: forward for phi in (pi/2, pi), backward in (3pi/2, 2pi), "
                      "any eps", "no zero drift there", f"{inside} zero-drift curve points "
                      "there", text, matches(inside == 0),
                      agrees(on_curve and none_there == (inside == 0)),
                      "the oracle's drift has the stated sign everywhere in the bands iff "
                      "our curves stay out; our curves have |v̄| <= 1e-9 by the oracle"))
    return rows


def fig10(out: Path, workers: int = 1) -> list:
    run = read_run(out / "fig10")
    lows = [min(p.phi for p in b.points) for b in run.branches if b.points]
    left = min((x for x in lows if x < PI), default=math.nan)
    right = min((x for x in lows if x > PI), default=math.nan)
    def v(ph):
        return checks.mean_velocity((0.6, 1.0, ph))
    rows = [numeric_claim("Fig. 10 (eps = 0.6): backward for phi in (0, 1.2795), any alpha",
                          "1.2795", left, checks.zero_drift(v, 1.1, 1.5), THRESHOLD_TOL,
                          "oracle: v̄ = 0 at alpha = 1, phi", digits=6),
            numeric_claim("Fig. 10 (eps = 0.6): forward for phi in (pi/2, 4.4211), any alpha",
                          "4.4211", right, checks.zero_drift(v, 1.1 + PI, 1.5 + PI),
                          THRESHOLD_TOL, "oracle: v̄ = 0 at alpha = 1, phi", digits=6)]
    thr = _cs_at_half_pi(run, "alpha")
    ref = checks.type_change(lambda a: checks.oracle_type_at((0.6, a, PI / 2)), 0.05, 0.5)
    rows.append(numeric_claim("Fig. 10 (eps = 0.6): alpha below which drift is forward "
                              "exactly for phi in (pi/2, 3pi/2)", "0.2278", thr, ref,
                              THRESHOLD_TOL, "oracle: its type changes (E3 -> E4) on "
                              "phi = pi/2 at alpha", note=DISCREPANCIES))
    return rows


def _velocity_claim(label: str, paper: str, o: Orbit, sign: int) -> Claim:
    ref = checks.mean_velocity(o.params)
    vs_check = VsCheck.NONE if math.isnan(ref) else agrees(abs(o.mean_velocity - ref)
                                                           <= VELOCITY_TOL)
    return Claim(label, paper, f"v̄ = {o.mean_velocity:.9f}", f"oracle: v̄ = {ref:.9f}",
                 matches(sign * o.mean_velocity > 0), vs_check,
                 f"|ours - oracle| <= {VELOCITY_TOL:g}")


def _curve_phi_at(run: Run, eps: float, near: float) -> float:
    """phi where our zero-drift curves cross ``eps`` (cubic through the nearest
    points), the crossing nearest to ``near``."""
    found = []
    for b in run.branches:
        e = np.array([p.eps for p in b.points])
        ph = np.array([p.phi for p in b.points])
        for k in np.flatnonzero((e[:-1] - eps) * (e[1:] - eps) <= 0):
            idx = np.arange(max(k - 1, 0), min(k + 3, len(e)))
            if np.all(np.diff(e[idx]) > 0) or np.all(np.diff(e[idx]) < 0):
                found.append(float(np.polyval(np.polyfit(e[idx], ph[idx], len(idx) - 1), eps)))
            else:
                found.append(float(np.interp(eps, *zip(*sorted(zip(e[k:k + 2], ph[k:k + 2]))))))
    return min(found, key=lambda x: abs(x - near)) if found else math.nan


def fig9(out: Path, workers: int = 1) -> list:
    run = read_run(out / "fig9")
    rows = [_velocity_claim("Fig. 9(a) eps 0.5, phi pi/2: forward", "v̄ > 0",
                            _orbit(run, "a"), 1),
            _velocity_claim("Fig. 9(b) eps 0.5, phi 3pi/2: backward", "v̄ < 0",
                            _orbit(run, "b"), -1)]
    phi = _curve_phi_at(read_run(out / "fig8"), 0.4271, 1.1121)
    ref = checks.zero_drift(lambda p: checks.mean_velocity((0.4271, ALPHA, p)), 1.0, 1.3)
    rows.append(numeric_claim("Fig. 9(c): (eps, phi) = (0.4271, 1.1121) has zero drift",
                              "1.1121", phi, ref, THRESHOLD_TOL,
                              "oracle: v̄ = 0 at eps = 0.4271, phi",
                              note=f"phi of our fig8 curve at eps = 0.4271; our v̄ at the "
                              f"printed point: {_orbit(run, 'c').mean_velocity:.1e}"))
    return rows


CLAIMS = (signatures, fig3, fig5, fig6, fig7, sec42, fig10, fig9)
# the run outputs each reads: it can start once they are written
READS = {signatures: ("fig2", "fig4"), fig3: ("fig3",), fig5: ("fig5",), fig6: ("fig6",),
         fig7: ("fig7",), sec42: ("fig8",), fig10: ("fig10",), fig9: ("fig9", "fig8")}


def all_claims(out: Path, workers: int = 1) -> list:
    return [c for f in CLAIMS for c in f(Path(out), workers)]
