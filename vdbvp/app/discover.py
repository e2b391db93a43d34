"""Automatic discovery of the sliding-bifurcation curves in a parameter plane.

1. Sample orbit types on a coarse grid with the simulator.
2. Every pair of grid neighbours of different type brackets a curve. Unless a
   curve already computed crosses the bracket, walk from one end towards the
   other until an admissibility margin vanishes (that names the bifurcation),
   add the condition and continue the curve both ways (``runs.run_branch``).
   If the walk meets a vanishing segment first, try from the other end.
3. Completeness: on a finer verification grid every type change must be
   crossed by a computed curve; the ones that are not are reported.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import numpy as np

from ..errors import VdbvpError
from ..core.simulate import SimOptions, periodic_orbit
from ..systems import SYSTEMS

FAST = SimOptions(rtol=1e-10, atol=1e-12, max_step=0.2, substeps=6)


def _row(args):
    system_name, fixed, xn, yn, xs, y = args
    system = SYSTEMS[system_name]()
    out = []
    for x in xs:
        try:
            o = periodic_orbit(system, dict(fixed, **{xn: x, yn: y}), FAST)
            out.append((o.orbit_type, o.mean_velocity))
        except VdbvpError:
            out.append(("?", float("nan")))
    return out


def type_grid(system, fixed: dict, plane: dict, nx: int, ny: int, workers: int = 1,
              drift: bool = False):
    """Orbit types at cell centres: (xs, ys, T) with T[j][i] the type at (xs[i], ys[j]).

    With ``drift`` the cells hold the direction of progression instead (sign of the
    mean velocity): "forward", "backward" or "zero" (|v̄| < 1e-12).
    """
    ax, ay = plane["x"], plane["y"]
    xs = ax["min"] + (np.arange(nx) + 0.5) * (ax["max"] - ax["min"]) / nx
    ys = ay["min"] + (np.arange(ny) + 0.5) * (ay["max"] - ay["min"]) / ny
    jobs = [(system.name, fixed, ax["name"], ay["name"], xs, y) for y in ys]
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            rows = list(pool.map(_row, jobs))
    else:
        rows = [_row(j) for j in jobs]
    if drift:
        T = [[("?" if not np.isfinite(v) else "zero" if abs(v) < 1e-12 else
               "forward" if v > 0 else "backward") for _, v in row] for row in rows]
    else:
        T = [[t for t, _ in row] for row in rows]
    return xs, ys, np.array(T, dtype=object)


def brackets(xs, ys, T, periodic_x: bool) -> list:
    """Neighbour pairs of different type: ((x1, y1), (x2, y2), axis, type1, type2)."""
    out = []
    ny, nx = T.shape
    for j in range(ny):
        for i in range(nx):
            nbrs = [(i + 1, j, "x"), (i, j + 1, "y")]
            for i2, j2, axis in nbrs:
                if i2 == nx and periodic_x:
                    continue              # across the wrap; the other side covers it
                if i2 >= nx or j2 >= ny:
                    continue
                a, b = T[j, i], T[j2, i2]
                if a != b and "?" not in (a, b):
                    out.append(((xs[i], ys[j]), (xs[i2], ys[j2]), axis, a, b))
    return out


def crossed(curves: list, bracket, period_x: float | None) -> bool:
    """Does any computed curve (list of (x, y) arrays) cross the bracket segment?"""
    (x1, y1), (x2, y2), axis = bracket[:3]
    for x, y in curves:
        for k in range(len(x) - 1):
            px, py, qx, qy = x[k], y[k], x[k + 1], y[k + 1]
            if period_x and abs(qx - px) > period_x / 2:
                continue                  # the wrap of a periodic coordinate
            if axis == "x":               # horizontal bracket at y1
                if (py - y1) * (qy - y1) <= 0 and py != qy:
                    xc = px + (y1 - py) * (qx - px) / (qy - py)
                    if min(x1, x2) <= xc <= max(x1, x2):
                        return True
            else:
                if (px - x1) * (qx - x1) <= 0 and px != qx:
                    yc = py + (x1 - px) * (qy - py) / (qx - px)
                    if min(y1, y2) <= yc <= max(y1, y2):
                        return True
    return False


def discover(cfg: dict, system, settings, options, progress=None, workers: int = 1,
             on_result=None) -> dict:
    """Find every curve of the plane ``cfg['plane']``; see the module docstring."""
    from .runs import RunError, run_branch
    d = cfg["discover"]
    plane, fixed = cfg["plane"], cfg["fixed"]
    xn, yn = plane["x"]["name"], plane["y"]["name"]
    var_x = next(v for v in system.parameters if v.name == xn)
    period_x = getattr(var_x.domain, "period", None)
    drift = d.get("kind", "sliding") == "zero_drift"
    xs, ys, T = type_grid(system, fixed, plane, *d["grid"], workers=workers, drift=drift)
    results, curves, tried = [], [], 0
    counters, used = {}, set()
    for br in brackets(xs, ys, T, periodic_x=period_x is not None):
        if crossed(curves, br, period_x):
            continue
        (x1, y1), (x2, y2), axis, ta, tb = br
        name_axis = xn if axis == "x" else yn
        lo, hi = (x1, x2) if axis == "x" else (y1, y2)
        pad = 0.05 * (hi - lo)
        # walk from the simpler orbit: on the other side the extra segment is the one
        # that vanishes on the curve, a degenerate place to continue from
        walks = [((x1, y1), "up", ta), ((x2, y2), "down", tb)]
        if not drift:
            walks.sort(key=lambda w: len(system.orbit_types.get(w[2], ())) or 99)
        for (sx, sy), direction, _ in walks:
            tried += 1
            spec = {"name": "?", "kind": "zero_drift" if drift else "auto", "start": {xn: float(sx), yn: float(sy)},
                    "locate": {"parameter": name_axis, "direction": direction},
                    "locate_box": (lo - pad, hi + pad), "max_steps": d.get("max_steps", 400)}
            try:
                res = run_branch(cfg, spec, system, settings, options, progress=progress)
            except (RunError, VdbvpError):
                continue
            kind = res["condition"].kind
            prefix = {"crossing_sliding": "cs", "switching_sliding": "ss",
                      "adding_sliding": "ad", "zero_drift": "zd"}.get(kind, "c")
            two = res["continuation"]
            P = np.array([two.params_of(c.u) for c in res["charts"]])
            ix, iy = system.parameter_names.index(xn), system.parameter_names.index(yn)
            cx = P[:, ix] % period_x if period_x else P[:, ix]
            if _duplicate((cx, P[:, iy]), curves, plane, period_x):
                break                     # found twice: the first copy stays
            spec["name"] = _name_for((cx, P[:, iy]), prefix, d.get("names", {}), used,
                                     counters, plane, period_x)
            used.add(spec["name"])
            spec["kind"] = kind
            spec["found_between"] = [ta, tb]
            curves.append((cx, P[:, iy]))
            results.append(res)
            if on_result:
                on_result(res)
            # where a segment of this curve's orbit vanished, switch signature and go on
            for nxt in switch_at_vanishing(res, cfg, system, settings, options, progress):
                Q = np.array([nxt["continuation"].params_of(c.u) for c in nxt["charts"]])
                qx = Q[:, ix] % period_x if period_x else Q[:, ix]
                if _duplicate((qx, Q[:, iy]), curves, plane, period_x):
                    continue
                kind2 = nxt["condition"].kind
                p2 = {"crossing_sliding": "cs", "switching_sliding": "ss",
                      "adding_sliding": "ad", "zero_drift": "zd"}.get(kind2, "c")
                nxt["branch"]["name"] = _name_for((qx, Q[:, iy]), p2, d.get("names", {}), used,
                                                  counters, plane, period_x)
                used.add(nxt["branch"]["name"])
                curves.append((qx, Q[:, iy]))
                results.append(nxt)
                if on_result:
                    on_result(nxt)
            break
    fine = d.get("verify", [2 * d["grid"][0], 2 * d["grid"][1]])
    fxs, fys, FT = type_grid(system, fixed, plane, *fine, workers=workers, drift=drift)
    missing = [b for b in brackets(fxs, fys, FT, periodic_x=period_x is not None)
               if not crossed(curves, b, period_x)]
    return {"results": results, "grid": (xs, ys, T), "verify_grid": (fxs, fys, FT),
            "unexplained": missing, "walks_tried": tried}


def switch_at_vanishing(res: dict, cfg, system, settings, options, progress=None) -> list:
    """Curves that continue ``res`` past an end where a segment's duration vanished.

    The end solution is restarted without that segment (``restart_signature``), the
    same condition is re-indexed onto the shorter signature and continued; only
    the direction whose orbit stays admissible is kept. Its first point is
    labelled C2 (the codimension-two point where the two curves meet).
    """
    import re

    from ..core.conditions import crossing_sliding, switching_sliding, zero_drift
    from ..core.continuation import Continuation
    from ..core.restart import restart_signature
    from .runs import _boxes
    two, cond = res["continuation"], res["condition"]
    if two.problem.splits or cond.kind not in ("crossing_sliding", "switching_sliding",
                                               "zero_drift"):
        return []
    axes = [cfg["plane"][a]["name"] for a in ("x", "y")]
    out = []
    for half in res["halves"]:
        end = half.charts[-1]
        sol = two.solution(end.u)
        T = sol.durations
        d = int(np.argmin(T))
        if T[d] > 1e-6 or len(two.problem.signature) < 3:
            continue
        sig = [t for i, t in enumerate(two.problem.signature) if i != d]
        if cond.kind == "zero_drift":
            new = zero_drift()
        else:
            m = re.search(r"\((\w+) at start of segment (\d+)\)", cond.name)
            ev, seg = m.group(1), int(m.group(2))
            if seg - 1 == d:
                continue
            seg2 = seg - 1 if d < seg - 1 else seg
            new = (crossing_sliding if cond.kind == "crossing_sliding" else
                   switching_sliding)(seg2, ev, "start")
        try:
            start = restart_signature(sol, sig)
            nxt = Continuation(start.bvp.problem, axes, dict(cfg["fixed"]), [new], settings,
                               options, _boxes(cfg, system, axes))
            where = start.params
            w0 = start.w
            u0 = nxt.u_of(w0, where)
            # margins that are zero at the switch are watched too, after two steps:
            # one of them is held by the condition, the others end the new curve
            held = {k for k, m in nxt.margins(u0).items() if abs(m.value) < 1e-6}
            nxt.watch_margins(u0, grace=2)
            cond_key = next((mo.name for mo in nxt.manifold.monitors
                             if mo.grace and _holds(nxt, mo, new)), None)
            nxt.manifold.monitors[:] = [mo for mo in nxt.manifold.monitors if mo.name != cond_key]
            best = None
            for sign in (-1, 1):
                br = nxt.run(nxt.start(w0, where, {axes[0]: sign}), progress=progress)
                if len(br.charts) < 4:
                    continue
                probe = nxt.margins(br.charts[2].u)
                if any(probe[k].value < -1e-9 for k in held if k in probe and
                       f"seg{k[0]} {probe[k].triplet}: {k[1]}" != cond_key):
                    continue              # that way the shorter signature is no orbit
                if best is None or len(br.charts) > len(best.charts):
                    best = br
        except VdbvpError:
            continue
        if best is None:
            continue
        best.charts[0].label, best.charts[0].note = "C2", "signature switch"
        spec = {"name": "?", "kind": new.kind, "start": {a: where[a] for a in axes},
                "switched_from": res["branch"]["name"], "found_between": ["C2", "C2"]}
        out.append({"branch": spec, "continuation": nxt, "charts": best.charts,
                    "halves": [best], "locate": {"stop": "signature switch", "point": where,
                                                 "steps": 0},
                    "condition": new, "signature": start.bvp.problem.signature,
                    "wall_time": best.wall_time})
    return out


def _holds(cont, monitor, cond) -> bool:
    """Is this zero margin the one the condition holds (its guard at the same boundary)?"""
    import re
    m = re.search(r"at start of segment (\d+)", cond.name)
    if not m:
        return False
    seg = int(m.group(1))
    nseg = len(cont.problem.triplets)
    before = (seg - 2) % nseg + 1        # the guard sits at the end of the previous segment
    return monitor.name.startswith(f"seg{before} ") and "guard" in monitor.name


def _scaled_distance(x, y, curve, plane, period_x) -> float:
    """Distance from (x, y) to a curve's points, in units of the plane's box."""
    cx, cy = curve
    wx = plane["x"]["max"] - plane["x"]["min"]
    wy = plane["y"]["max"] - plane["y"]["min"]
    dx = np.abs(cx - x)
    if period_x:
        dx = np.minimum(dx, period_x - dx)
    return float(np.min(np.hypot(dx / wx, (cy - y) / wy)))


def _duplicate(new, curves, plane, period_x, tol: float = 2e-3) -> bool:
    """Do most points of ``new`` lie on one curve already found?"""
    x, y = new
    for c in curves:
        near = [_scaled_distance(a, b, c, plane, period_x) < tol for a, b in zip(x, y)]
        if np.mean(near) > 0.5:
            return True
    return False


def _name_for(curve, prefix: str, names: dict, used: set, counters: dict, plane,
              period_x) -> str:
    """The name of the point a curve passes through (e.g. the paper's cs1), else the
    next free ``<prefix><n>`` that no named point reserves."""
    for name, (x, y) in names.items():
        if name not in used and _scaled_distance(x, y, curve, plane, period_x) < 0.02:
            return name
    while True:
        counters[prefix] = counters.get(prefix, 0) + 1
        name = f"{prefix}{counters[prefix]}"
        if name not in used and name not in names:
            return name


def regions(xs, ys, T) -> list:
    """Connected regions of equal type: [(type, cells, x, y)], with (x, y) the cell
    deepest inside the region (a band's centroid can lie in another region)."""
    from scipy import ndimage
    out = []
    for typ in sorted(set(T.ravel())):
        lab, n = ndimage.label(T == typ)
        for k in range(1, n + 1):
            mask = lab == k
            depth = ndimage.distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1]
            j, i = np.unravel_index(np.argmax(depth), mask.shape)
            out.append((typ, int(mask.sum()), float(xs[i]), float(ys[j])))
    return out


def region_areas(xs, ys, T) -> dict:
    """Area of each orbit type on the grid (in parameter units)."""
    cell = (xs[1] - xs[0]) * (ys[1] - ys[0]) if len(xs) > 1 and len(ys) > 1 else 0.0
    types, counts = np.unique(T.astype(str), return_counts=True)
    return {str(t): float(c * cell) for t, c in zip(types, counts)}
