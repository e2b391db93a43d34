"""Figures: single orbits (the paper's Figs. 2, 4, 9) and parameter planes (Figs. 3, 5-8, 10).

Every figure is written as PNG, PDF or SVG (``formats``). Plane figures shade the
regions as polygons bounded by the computed curves (:mod:`vdbvp.app.shading`), mark
special points by kind with a legend, and place branch and region names off the
curves and off each other (:mod:`vdbvp.app.labels`). Orbit panels of one figure share
their axes: t in units of pi where the period allows, the same limits throughout.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from fractions import Fraction
from functools import lru_cache
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.layout_engine import TightLayoutEngine  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.ticker import FixedLocator, FuncFormatter  # noqa: E402
from scipy import ndimage  # noqa: E402

from ..core.model import Periodic  # noqa: E402
from ..core.results import PointKind  # noqa: E402
from ..errors import VdbvpError  # noqa: E402
from ..io import atomic_path  # noqa: E402
from .labels import Crowd, along_curve, around, place  # noqa: E402
from .shading import Box, Seed, near_curves, region_map, split_polyline  # noqa: E402

FORMATS = ("png", "pdf", "svg")
UNCURVED = "0.3"      # the line of a type change that no computed curve explains
DPI = 150
SHORT = 0.01          # a segment shorter than this fraction of the period gets a marker
MODE_COLORS = ["tab:green", "tab:red", "tab:blue", "tab:orange", "tab:purple", "tab:brown"]
REGION_PALETTE = ["#fbb4ae", "#b3cde3", "#ccebc5", "#decbe4", "#fed9a6", "#ffffcc",
                  "#e5d8bd", "#fddaec", "#d9d9d9", "#c7e9c0"]
DRIFT = {"forward": ("#fbb4ae", "forward drift"), "backward": ("#b3cde3", "backward drift"),
         "zero": ("#ffffff", "zero drift")}       # the drift types of app.discover
GREEK = {"alpha": "α", "beta": "β", "gamma": "γ", "delta": "δ", "eps": "ε", "epsilon": "ε",
         "zeta": "ζ", "eta": "η", "theta": "θ", "kappa": "κ", "lambda": "λ", "mu": "μ",
         "nu": "ν", "xi": "ξ", "rho": "ρ", "sigma": "σ", "tau": "τ", "phi": "φ",
         "chi": "χ", "psi": "ψ", "omega": "ω"}
MARKERS = {             # kind: (marker, size, face colour); see marker_style
    "CS": ("o", 6, "white"), "AS": ("s", 6, "gold"), "GS": ("D", 5.5, "orchid"),
    "SS": ("^", 7, "deepskyblue"), "C2": ("*", 11, "black"), "FP": ("v", 7, "orange"),
    "SV": ("X", 7, "tomato"), "UZ": ("P", 7, "limegreen"), "MX": ("x", 8, "red"),
    "TG": ("<", 7, "white"), "PD": ("h", 7, "white"), "NS": ("H", 7, "white"),
    "BP": ("p", 7, "white"), "ST": ("d", 7, "white"), "EP": ("o", 4, "0.6")}


def display_name(name: str) -> str:
    return GREEK.get(name, name)


def display_value(v: float) -> str:
    """A parameter value, in units of pi when it is a simple multiple (2pi/3)."""
    q = Fraction(v / np.pi).limit_denominator(12)
    if v != 0 and abs(float(q) * np.pi - v) < 1e-9 * max(1.0, abs(v)):
        return _pi_label(float(q))
    return f"{v:.4g}"


# ------------------------------------------------------------------ files
def figure_paths(path, formats=None) -> list:
    """The files a figure is written to: ``path`` in its own format, or with its
    suffix replaced by each of ``formats``."""
    path = Path(path)
    if formats is None:
        formats = (path.suffix.lower().lstrip("."),)
    for f in formats:
        if f not in FORMATS:
            raise VdbvpError(f"{path.with_suffix('.' + f) if f else path}: a figure is written "
                             f"as {', '.join(FORMATS)}, not {f or 'a file without suffix'!r}")
    return [path.with_suffix(f".{f}") for f in dict.fromkeys(formats)]


def save(fig, paths: list) -> list:
    """Write ``fig`` to each of ``paths`` (see :func:`figure_paths`; atomic files),
    close it, return the paths."""
    with plt.rc_context({"pdf.fonttype": 42, "svg.fonttype": "path"}):
        for p in paths:
            with atomic_path(p) as tmp:
                fig.savefig(tmp, dpi=DPI, format=p.suffix[1:])
    plt.close(fig)
    return paths


def tight_layout(fig, rect=(0, 0, 1, 1)) -> None:
    """``fig.tight_layout``, but leaving the figure without a layout engine: with one
    (even the placeholder that tight_layout leaves), savefig draws the figure an
    extra time before drawing it into the file. Each axes is measured once: with a
    ``rect`` matplotlib measures all of them twice, at the same positions."""
    for ax in fig.axes:
        ax.get_tightbbox = _measured_once(ax.get_tightbbox)
    try:
        TightLayoutEngine(rect=rect).execute(fig)
    finally:
        for ax in fig.axes:
            del ax.get_tightbbox         # the method again


def _measured_once(get_tightbbox):
    box = []

    def measured(*args, **kwargs):
        if not box:
            box.append(get_tightbbox(*args, **kwargs))
        return box[0]
    return measured


# ------------------------------------------------------------------ orbits
@dataclass
class OrbitAxes:
    """Limits shared by the orbit panels of one figure."""

    v: tuple
    x: tuple | None
    t_v: float
    t_x: float | None


def orbit_axes(items: list) -> OrbitAxes:
    """Common limits over [(orbit, periods)], with room inside for segment labels."""
    vs, xs, tx = [], [], []
    for orbit, periods in items:
        _, Y, _ = orbit.sample(300)
        vs += [Y[:, 0].min(), Y[:, 0].max()]
        if periods:
            t = np.linspace(0, periods * orbit.period, 100 * periods)
            xs += [orbit.displacement(t).min(), orbit.displacement(t).max()]
            tx.append(periods * orbit.period)
    lo, hi = min(vs), max(vs)
    span = (hi - lo) or 1.0
    v = (lo - 0.2 * span, hi + 0.25 * span)
    x = None
    if xs:
        xl, xh = min(xs), max(xs)
        xspan = (xh - xl) or 1.0
        x = (xl - 0.08 * xspan, xh + 0.08 * xspan)
    return OrbitAxes(v, x, max(o.period for o, _ in items), max(tx) if tx else None)


def plot_orbit(orbit, path, periods: int | None = None, title: str | None = None,
               formats=None) -> list:
    """v(t) over one period, segments coloured by mode; x(t) over ``periods`` periods.
    The format is the suffix of ``path`` unless ``formats`` are given."""
    paths = figure_paths(path, formats)      # a bad name fails before any drawing
    return save(orbit_grid_figure([(orbit, periods, title)]), paths)


def plot_orbit_grid(items: list, path, title: str, formats=None) -> list:
    """Several orbits [(orbit, periods, title)] in a grid of panels sharing their axes."""
    paths = figure_paths(path, formats)
    return save(orbit_grid_figure(items, title), paths)


def orbit_grid_figure(items: list, title: str | None = None):
    """The figure of :func:`plot_orbit_grid`: one column per orbit up to three, else two;
    v(t) on top of x(t) for the orbits with ``periods``."""
    n = len(items)
    cols = n if n <= 3 else 2
    rows_per = 2 if any(p for _, p, _ in items) else 1
    nrow = (n + cols - 1) // cols
    width = 7.0 if cols == 1 else 6.5 if cols == 2 else 5.4
    fig, axes = plt.subplots(nrow * rows_per, cols, squeeze=False,
                             figsize=(width * cols, 2.9 * nrow * rows_per + 1.0))
    lims = orbit_axes([(o, p) for o, p, _ in items])
    pending = []
    for k, (orbit, periods, t) in enumerate(items):
        r, c = divmod(k, cols)
        pending += draw_orbit(axes[r * rows_per:(r + 1) * rows_per, c], orbit, periods, t, lims)
    for k in range(n, nrow * cols):
        r, c = divmod(k, cols)
        for ax in axes[r * rows_per:(r + 1) * rows_per, c]:
            ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=12)
    room = _mode_legend(fig, [o for o, _, _ in items], rows_per == 2)
    tight_layout(fig, rect=(0, (room + 0.1) / fig.get_figheight(), 1, 1))
    _place_orbit_labels(fig, pending)
    return fig


@dataclass
class SegmentLabel:
    """A segment's name, placed once the figure's layout is final."""

    ax: object
    text: str
    t: np.ndarray
    v: np.ndarray


def draw_orbit(axes, orbit, periods=None, title=None, lims: OrbitAxes | None = None) -> list:
    """Draw v(t) (and x(t) when ``periods``); return the segment labels to place."""
    ax = axes[0]
    lims = lims or orbit_axes([(orbit, periods)])
    modes = list(orbit.system.modes)
    labels = []
    for seg in orbit.segments:
        n = max(3, int(400 * seg.duration / orbit.period))
        t = np.linspace(seg.t_start, seg.t_end, n)
        v = np.array([seg.dense(ti)[0] for ti in t])
        color = MODE_COLORS[modes.index(seg.mode) % len(MODE_COLORS)]
        ax.plot(t, v, color=color, lw=2, solid_capstyle="butt", zorder=3)
        name = seg.triplet or "?"
        if seg.duration < SHORT * orbit.period:     # visible however short
            mid = 0.5 * (seg.t_start + seg.t_end)
            ax.plot([mid], [seg.dense(mid)[0]], "o", ms=6, mfc=color, mec="k", mew=0.7,
                    zorder=4)
            name = f"{name} (Δt = {seg.duration:.2g})"
        labels.append(SegmentLabel(ax, name, t, v))
    for t_sw in orbit.switch_times:
        ax.axvline(t_sw, color="0.82", lw=0.8, zorder=0)
    ax.axhline(0, color="k", lw=0.6, zorder=1)
    ax.set_xlim(0, lims.t_v)
    ax.set_ylim(*lims.v)
    _pi_ticks(ax, lims.t_v)
    ax.set_xlabel("t")
    ax.set_ylabel(orbit.system.states[0].name)
    head = title or ", ".join(f"{display_name(k)} = {display_value(v)}"
                              for k, v in orbit.params.items())
    outs = ", ".join(f"{k} = {v:.4g}" for k, v in orbit.outputs.items())
    ax.set_title(f"{head}\n{orbit.orbit_type}: {{{', '.join(orbit.signature)}}}   {outs}",
                 fontsize=9.5)
    if periods:
        _draw_progression(axes[1], orbit, periods, lims)
    elif len(axes) > 1:
        axes[1].axis("off")
    return labels


def _draw_progression(ax, orbit, periods: int, lims: OrbitAxes) -> None:
    t = np.linspace(0, periods * orbit.period, 200 * periods)
    q = next(iter(orbit.system.quadratures))
    ax.plot(t, orbit.displacement(t), color="k", lw=1.5)
    ax.plot(t, orbit.mean(q) * t, color="0.5", ls="--", lw=1)
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlim(0, lims.t_x)
    ax.set_ylim(*lims.x)
    _pi_ticks(ax, lims.t_x)
    ax.set_xlabel("t")
    ax.set_ylabel(q)
    ax.set_title(f"{q}(t) over {periods} periods", fontsize=9.5)


def _mode_legend(fig, orbits: list, progression: bool) -> float:
    modes = list(dict.fromkeys(m for o in orbits for m in o.system.modes))
    used = {s.mode for o in orbits for s in o.segments}
    handles = [Line2D([], [], color=MODE_COLORS[k % len(MODE_COLORS)], lw=2, label=m)
               for k, m in enumerate(modes) if m in used]
    if any(s.duration < SHORT * o.period for o in orbits for s in o.segments):
        handles.append(Line2D([], [], ls="", marker="o", mfc="0.7", mec="k",
                              label=f"segment shorter than {SHORT:.0%} of the period"))
    if progression:
        q = next(iter(orbits[0].system.quadratures))
        handles.append(Line2D([], [], color="0.5", ls="--", lw=1, label=f"mean rate of {q} × t"))
    return bottom_legend(fig, handles, fontsize=8.5)


def bottom_legend(fig, handles: list, fontsize: float = 8) -> float:
    """A legend centred below the panels, in as many columns as the figure's width
    holds; returns its height in inches (the room to keep for it)."""
    renderer = fig.canvas.get_renderer()
    for ncol in range(len(handles), 0, -1):
        leg = fig.legend(handles=handles, loc="lower center", ncol=ncol, fontsize=fontsize,
                         frameon=False)
        box = leg.get_window_extent(renderer)
        if box.width <= 0.98 * fig.bbox.width or ncol == 1:
            return box.height / fig.dpi
        leg.remove()
    return 0.0


def _place_orbit_labels(fig, pending: list) -> None:
    renderer = fig.canvas.get_renderer()
    crowds = {}
    for lab in pending:
        if lab.ax not in crowds:
            crowds[lab.ax] = Crowd(lab.ax, renderer)
            crowds[lab.ax].add_curves([(p.t, p.v) for p in pending if p.ax is lab.ax])
    pt = fig.dpi / 72.0
    for lab in pending:
        crowd = crowds[lab.ax]
        P = crowd.to_px(lab.t, lab.v)
        place(crowd, lab.text, along_curve(P, [g * pt for g in (3, 6.5, 11.5, 19, 29)]),
              leader_from=10 * pt, fontsize=8.5, zorder=5)


def _pi_ticks(ax, t_max: float) -> None:
    """x ticks on [0, t_max] in units of pi when ``t_max`` is a multiple of pi/4 (at
    most seven of them), else matplotlib's."""
    q = t_max / np.pi
    if not np.isclose(q * 4, round(q * 4), rtol=0, atol=1e-9) or q <= 0:
        return
    step = 0.25
    while q / step > 6:
        step *= 2
    ticks = np.arange(0, q + 1e-9, step)
    ax.xaxis.set_major_locator(FixedLocator(ticks * np.pi))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: _pi_label(x / np.pi)))


def _pi_label(q: float) -> str:
    f = Fraction(q).limit_denominator(12)
    if f == 0:
        return "0"
    num = {1: "", -1: "-"}.get(f.numerator, str(f.numerator))
    return f"{num}π" if f.denominator == 1 else f"{num}π/{f.denominator}"


# ------------------------------------------------------------------ planes
@dataclass
class CurveArt:
    name: str
    color: str
    pieces: list
    label_at: tuple | None = None


@dataclass
class PlaneArt:
    """What :func:`draw_plane` drew and what its labels must avoid."""

    ax: object
    curves: list = field(default_factory=list)
    specials: list = field(default_factory=list)     # (kind, x, y)
    regions: object = None                           # shading.RegionMap or None
    shading: dict = field(default_factory=dict)      # type -> its filled contours
    region_labels: list = field(default_factory=list)   # labels.Placed
    curve_labels: list = field(default_factory=list)


@dataclass
class PlaneFigure:
    """A written plane figure: its files, the labels that found no free place, and
    the curve-bounded areas left unshaded (no classified point inside)."""

    files: list
    crowded: list
    unshaded: int

    def notes(self) -> dict:
        """For run.json: what a reader of the figure should know."""
        return {"crowded_labels": self.crowded, "unshaded_regions": self.unshaded}


@dataclass
class PlaneDrawing:
    """A plane figure before it is written: the figure, what each axes drew, and the
    names that found no free place."""

    fig: object
    arts: list
    crowded: list

    def save(self, paths: list) -> PlaneFigure:
        files = save(self.fig, paths)
        return PlaneFigure(files, self.crowded, sum(_unshaded(a) for a in self.arts))


def plot_plane(record: dict, out_dir, path, formats=None) -> PlaneFigure:
    """The curves of a run in its parameter plane, labelled by branch name."""
    paths = figure_paths(path, formats)
    return plane_figure(record, out_dir).save(paths)


def plot_panels(records: list, dirs: list, path, title: str, formats=None) -> PlaneFigure:
    """Panels of a multi-panel figure side by side, one legend below them."""
    paths = figure_paths(path, formats)
    return panels_figure(records, dirs, title).save(paths)


def plane_figure(record: dict, out_dir) -> PlaneDrawing:
    fig, ax = plt.subplots(figsize=(9.2, 5.4))
    colors = region_colors([record])
    art = draw_plane(ax, record, out_dir, colors)
    ax.legend(handles=legend_handles([art], colors), loc="upper left",
              bbox_to_anchor=(1.02, 1.0), borderaxespad=0, fontsize=8, frameon=False)
    tight_layout(fig)
    return PlaneDrawing(fig, [art], label_plane(art, fig.canvas.get_renderer()))


def panels_figure(records: list, dirs: list, title: str) -> PlaneDrawing:
    fig, axes = plt.subplots(1, len(records), figsize=(5.4 * len(records), 5.0), squeeze=False)
    colors = region_colors(records)
    arts = [draw_plane(ax, rec, d, colors) for ax, rec, d in zip(axes[0], records, dirs)]
    room = bottom_legend(fig, legend_handles(arts, colors))
    fig.suptitle(title, fontsize=11)
    tight_layout(fig, rect=(0, (room + 0.1) / fig.get_figheight(), 1, 1))
    renderer = fig.canvas.get_renderer()
    return PlaneDrawing(fig, arts, [c for art in arts for c in label_plane(art, renderer)])


def _unshaded(art: PlaneArt) -> int:
    return art.regions.unseeded if art.regions is not None else 0


def region_colors(records: list) -> dict:
    """One colour per region type: the system's orbit types in their declared order
    (so a type has the same colour in every figure), then any other type seen."""
    seen = {s.kind for rec in records for s in seeds_of(rec)} - {"?"} - set(DRIFT)
    declared = []
    for ref in dict.fromkeys(rec.get("system", "vds") for rec in records):
        declared += list(_system(ref).orbit_types) if _system(ref) else []
    kinds = list(dict.fromkeys(declared)) + sorted(seen - set(declared))
    colors = {k: REGION_PALETTE[i % len(REGION_PALETTE)] for i, k in enumerate(kinds)}
    colors.update({k: c for k, (c, _) in DRIFT.items()})
    return colors


@lru_cache(maxsize=8)
def _system(ref: str):
    """The run's system, or None when it is not a known one (then: no wrap, no types)."""
    from ..systems import resolve
    try:
        return resolve(ref)
    except VdbvpError:
        return None


def seeds_of(record: dict) -> list:
    """The classified points of a run: its verification grid, or its region samples."""
    d = record.get("discovery")
    if d:
        return [Seed(x, y, t) for y, row in zip(d["ys"], d["types"])
                for x, t in zip(d["xs"], row)]
    return [Seed(s["x"], s["y"], s["type"]) for s in record.get("region_samples", [])]


def plane_box(record: dict) -> Box:
    """The run's box; x is periodic when its parameter is and the box spans a period."""
    plane = record["plane"]
    xn = plane["x"]["name"]
    x0, x1 = plane["x"]["min"], plane["x"]["max"]
    system = _system(record.get("system", "vds"))
    var = next((v for v in system.parameters if v.name == xn), None) if system else None
    periodic = (var is not None and isinstance(var.domain, Periodic)
                and np.isclose(x1 - x0, var.domain.period))
    return Box(x0, x1, plane["y"]["min"], plane["y"]["max"], bool(periodic))


def read_curves(record: dict, out_dir, box: Box) -> list:
    """Each branch's CSV as (branch record, rows, pieces to draw)."""
    xn, yn = record["plane"]["x"]["name"], record["plane"]["y"]["name"]
    out = []
    for br in record["branches"]:
        with open(Path(out_dir) / br["csv"]) as f:
            rows = list(csv.DictReader(f))
        x = np.array([float(r[xn]) for r in rows])
        y = np.array([float(r[yn]) for r in rows])
        out.append((br, rows, split_polyline(x, y, box)))
    return out


def draw_plane(ax, record: dict, out_dir, colors: dict | None = None) -> PlaneArt:
    """Shaded regions, curves and special points of one run; the names are placed
    later by :func:`label_plane`, once the layout is final."""
    plane = record["plane"]
    xn, yn = plane["x"]["name"], plane["y"]["name"]
    box = plane_box(record)
    curves = read_curves(record, out_dir, box)
    art = PlaneArt(ax)
    seeds = seeds_of(record)
    if seeds:
        art.regions = region_map([p for _, _, ps in curves for p in ps], box, seeds)
        art.shading = _shade(ax, art.regions, colors or region_colors([record]))
        bad = [s for s in seeds if s.kind == "?"]
        if bad:
            ax.plot([s.x for s in bad], [s.y for s in bad], ls="", marker="x", ms=4,
                    color="0.35", zorder=2)
            art.specials += [("?", s.x, s.y) for s in bad]
    for k, (br, rows, pieces) in enumerate(curves):
        color = f"C{k % 10}"
        for x, y in pieces:
            ax.plot(x, y, color=color, lw=1.8, zorder=3, solid_capstyle="round")
        at = br.get("label_at")
        art.curves.append(CurveArt(br["name"], color, pieces, (at["x"], at["y"]) if at else None))
        for sp in br.get("special_points", []):
            if sp["type"] == "EP" and not sp.get("terminal", True):
                continue                 # the start of a direction is not worth a marker
            art.specials += [(sp["type"], x, float(sp[yn])) for x in _faces(float(sp[xn]), box)]
    for kind in dict.fromkeys(k for k, _, _ in art.specials):
        if kind == "?":
            continue
        pts = np.array([(x, y) for k, x, y in art.specials if k == kind])
        ax.plot(pts[:, 0], pts[:, 1], ls="", zorder=5 if kind != "EP" else 4, clip_on=False,
                gid=f"special-{kind}", **marker_style(kind))
    _plane_axes(ax, record, box)
    return art


def _faces(x: float, box: Box) -> list:
    """A point on a periodic face is drawn on both faces."""
    tol = 1e-6 * box.width
    if box.periodic_x and min(x - box.x0, box.x1 - x) < tol:
        return [box.x0, box.x1]
    return [x]


def _plane_axes(ax, record: dict, box: Box) -> None:
    plane = record["plane"]
    xn, yn = plane["x"]["name"], plane["y"]["name"]
    ax.set_xlim(box.x0, box.x1)
    ax.set_ylim(box.y0, box.y1)
    if box.periodic_x and box.x0 == 0:
        _pi_ticks(ax, box.x1)
    ax.set_xlabel(display_name(xn))
    ax.set_ylabel(display_name(yn))
    fixed = ", ".join(f"{display_name(k)} = {display_value(v)}"
                      for k, v in record["fixed"].items())
    title = record.get("title") or record["problem"]
    panel = title.startswith("(") and title.endswith(")")     # "(a)": "(a) φ = π/3"
    ax.set_title(f"{title} {fixed}" if panel else f"{title} ({fixed})", fontsize=10)
    ax.grid(alpha=0.25, lw=0.5, zorder=1)


def _shade(ax, rmap, colors: dict) -> dict:
    """Each type as filled contours of the raster (polygons), edge-stroked in its own
    colour so neighbouring polygons leave no hairline between them."""
    xc, yc = rmap.centres()
    b = rmap.box
    X = np.concatenate([[b.x0], xc, [b.x1]])
    Y = np.concatenate([[b.y0], yc, [b.y1]])
    img = np.pad(rmap.image, 1, mode="edge")
    near = np.pad(near_curves(rmap), 1, mode="edge") if rmap.mixed else None
    out = {}
    for k, kind in enumerate(rmap.kinds):
        mask = img == k
        if not mask.any():
            continue
        # its bounding box and one pixel around: beyond, no contour
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        r = slice(max(rows[0] - 1, 0), rows[-1] + 2)
        c = slice(max(cols[0] - 1, 0), cols[-1] + 2)
        color = colors.get(kind, "#eeeeee")
        out[kind] = cs = ax.contourf(X[c], Y[r], mask[r, c].astype(float), levels=[0.5, 1.5],
                                     colors=[color], zorder=0)
        cs.set_edgecolor(color)
        cs.set_linewidth(0.4)
        if near is not None:     # a type change no computed curve explains: a thin line
            ax.contour(X, Y, np.ma.masked_where(near, mask.astype(float)), levels=[0.5],
                       colors=[UNCURVED], linewidths=0.8, zorder=2)
    return out


def marker_style(kind: str) -> dict:
    """The marker of a special point kind (line markers such as x take its colour)."""
    m, ms, face = MARKERS.get(kind, ("o", 6, "white"))
    edge = face if m in "x+|_" else "k"
    return {"marker": m, "ms": ms, "mfc": face, "mec": edge, "mew": 1.6 if edge == face else 0.8}


def region_name(kind: str) -> str:
    if kind in DRIFT:
        return DRIFT[kind][1]
    return kind.replace("other: ", "")


def legend_handles(arts: list, colors: dict) -> list:
    """Region types, special point kinds (in PointKind order) and unclassified points."""
    handles = []
    kinds = [k for a in arts if a.regions is not None for k in a.regions.kinds]
    for k in dict.fromkeys(sorted(kinds, key=lambda k: (k in DRIFT, k))):
        handles.append(Patch(facecolor=colors.get(k, "#eeeeee"), edgecolor="0.6", lw=0.5,
                             label=region_name(k)))
    if any(a.regions is not None and a.regions.mixed for a in arts):
        handles.append(Line2D([], [], color=UNCURVED, lw=0.8,
                              label="type change on no computed curve"))
    if any(_unshaded(a) for a in arts):
        handles.append(Patch(facecolor="white", edgecolor="0.6", lw=0.5,
                             label="no classified point inside"))
    present = {k for a in arts for k, _, _ in a.specials}
    for kind in PointKind:
        if kind.name in present:
            handles.append(Line2D([], [], ls="", label=f"{kind.name}  "
                                  f"{kind.value.split(':')[0]}", **marker_style(kind.name)))
    for kind in sorted(present - {k.name for k in PointKind} - {"?"}):
        handles.append(Line2D([], [], ls="", label=kind, **marker_style(kind)))
    if "?" in present:
        handles.append(Line2D([], [], ls="", marker="x", ms=4, color="0.35",
                              label="grid point not classified"))
    return handles


def label_plane(art: PlaneArt, renderer) -> list:
    """Region names deep inside their regions, then branch names beside their curves,
    none on a curve, a marker or another name; returns the names that found no
    free place (drawn where they collide least)."""
    ax = art.ax
    crowd = Crowd(ax, renderer)
    crowd.add_curves([p for c in art.curves for p in c.pieces])
    pt = ax.figure.dpi / 72.0
    if art.specials:
        sx, sy = np.array([(x, y) for _, x, y in art.specials]).T
        crowd.add_markers(sx, sy, 4 * pt)
    crowded = []
    if art.regions is not None:
        for kind, mask in art.regions.patches():
            if mask.mean() < 0.004:
                continue
            placed = _region_label(crowd, art.regions, kind, mask)
            art.region_labels.append(placed)
            if not placed.clean:
                crowded.append(placed.text)
    for c in art.curves:
        if not c.pieces:
            continue
        x, y = max(c.pieces, key=lambda p: len(p[0]))
        P = crowd.to_px(x, y)
        prefer = 0.5
        if c.label_at is not None and len(P) > 1:
            q = crowd.to_px(*c.label_at)[0]
            s = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(P, axis=0).T))])
            prefer = s[np.argmin(np.hypot(*(P - q).T))] / max(s[-1], 1e-12)
        gaps = [g * pt for g in (3, 7, 13, 22, 34)]
        placed = place(crowd, c.name, along_curve(P, gaps, prefer), leader_from=11 * pt,
                       color=c.color, fontsize=10, fontweight="bold", zorder=6)
        art.curve_labels.append(placed)
        if not placed.clean:
            crowded.append(placed.text)
    return crowded


def _region_label(crowd: Crowd, rmap, kind: str, mask: np.ndarray):
    """A region's name at the points deepest inside it (in display distance)."""
    ny, nx = mask.shape
    a = crowd.area
    # on the region's bounding box (padded with background: the same depths, as all
    # beyond it is background too), not the whole raster
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    j0, i0 = rows[0], cols[0]
    box = mask[j0: rows[-1] + 1, i0: cols[-1] + 1]
    depth = ndimage.distance_transform_edt(np.pad(box, 1),
                                           sampling=(a.height / ny, a.width / nx))[1:-1, 1:-1]
    xc, yc = rmap.centres()
    pts = [crowd.to_px(xc[i0 + i], yc[j0 + j])[0] for j, i in _deepest(depth, a, mask.shape)]
    placed = None
    for size in (11, 8.5):
        if placed is not None:
            placed.artist.remove()
            crowd.boxes.pop()
        placed = place(crowd, region_name(kind), around(pts), fontsize=size, color="0.2",
                       zorder=2)
        if placed.clean:
            break
    return placed


def _deepest(depth: np.ndarray, area, shape: tuple, n: int = 12) -> list:
    """Up to ``n`` pixels [(j, i)] of ``depth``: the deepest, then each time the
    deepest farther than half its depth (in display distance) from those found.
    Only a window around a found pixel is cleared: no pixel beyond it is that near."""
    ny, nx = shape
    jj, ii = np.ogrid[:depth.shape[0], :depth.shape[1]]
    out = []
    for _ in range(n):
        j, i = np.unravel_index(np.argmax(depth), depth.shape)
        if depth[j, i] <= 0:
            break
        out.append((j, i))
        r = 0.5 * depth[j, i]
        dj, di = int(r * ny / area.height) + 1, int(r * nx / area.width) + 1
        rs, cs = slice(max(j - dj, 0), j + dj + 1), slice(max(i - di, 0), i + di + 1)
        depth[rs, cs][((jj[rs] - j) * area.height / ny) ** 2
                      + ((ii[:, cs] - i) * area.width / nx) ** 2 <= r ** 2] = 0
    return out


def region_samples(record: dict, out_dir, system, drift: str | None = None) -> list:
    """For a run without a type grid: a few classified points deep inside every
    curve-bounded area (orbit type, or drift direction when ``drift`` names the mean
    output), so its figure can shade the regions. A failed simulation is "?"."""
    from .discover import classify
    from .shading import sample_points
    box = plane_box(record)
    pieces = [p for _, _, ps in read_curves(record, out_dir, box) for p in ps]
    xn, yn = record["plane"]["x"]["name"], record["plane"]["y"]["name"]
    out = []
    for x, y in sample_points(pieces, box):
        kind, error = classify(system, dict(record["fixed"], **{xn: x, yn: y}), drift)
        out.append({"x": x, "y": y, "type": kind, **({"error": error} if error else {})})
    return out


# ------------------------------------------------------------------ sweeps
def _pieces(x, period):
    """Index runs of a curve, cut where a periodic x wraps."""
    if not period or len(x) < 2:
        return [np.arange(len(x))]
    cuts = np.where(np.abs(np.diff(x)) > 0.5 * period)[0] + 1
    return np.split(np.arange(len(x)), cuts)


def plot_sweep(cfg, per_slice: list, surfaces: list, chains: list, path, path_3d) -> None:
    """The curves of all slices in one plane, coloured by the swept value, and a
    3-D view (x, y, swept value): the curves, each surface as a light mesh, the
    codimension-two curves in black."""
    from matplotlib import cm
    from matplotlib.colors import Normalize
    xn, yn = cfg.plane.names
    sw = cfg.sweep
    var_x = next(v for v in cfg.system.parameters if v.name == xn)
    period = getattr(var_x.domain, "period", None)
    norm = Normalize(min(sw.values), max(sw.values))
    cmap = plt.get_cmap("viridis")
    label = {n: display_name(n) for n in (xn, yn, sw.parameter)}
    title = f"{cfg.title or cfg.problem}: {len(sw.values)} slices in {label[sw.parameter]}"

    fig, ax = plt.subplots(figsize=(8.5, 5.6))
    fig3 = plt.figure(figsize=(9, 7))
    ax3 = fig3.add_subplot(projection="3d")
    for i, curves in enumerate(per_slice):
        z = sw.values[i]
        for c in curves:
            x, y = c.xy(xn, yn)
            for idx in _pieces(x, period):
                ax.plot(x[idx], y[idx], color=cmap(norm(z)), lw=1.1)
                ax3.plot(x[idx], y[idx], np.full(len(idx), z), color=cmap(norm(z)), lw=0.9,
                          axlim_clip=True)
    for chain in chains:
        x = np.array([p.params[xn] for p in chain])
        y = np.array([p.params[yn] for p in chain])
        z = np.array([sw.values[p.slice] for p in chain])
        ax.plot(x, y, "k.", ms=3.5)
        for idx in _pieces(x, period):
            ax3.plot(x[idx], y[idx], z[idx], "k.-", lw=1.6, ms=3, axlim_clip=True)
    for s in surfaces:
        _surface_mesh(ax3, s, xn, yn, sw.values, period)
    for a in (ax, ax3):
        if period and cfg.plane.x.min == 0:       # as the plane figures do
            _pi_ticks(a, cfg.plane.x.max)
        a.set_xlim(cfg.plane.x.min, cfg.plane.x.max)
        a.set_ylim(cfg.plane.y.min, cfg.plane.y.max)
        a.set_xlabel(label[xn])
        a.set_ylabel(label[yn])
    ax3.set_zlabel(label[sw.parameter])
    ax3.set_zlim(min(sw.values), max(sw.values))
    ax3.view_init(elev=22, azim=-62)
    ax.grid(alpha=0.3)
    ax.set_title(title + " (black: codimension-two points)", fontsize=10)
    ax3.set_title(title + " (black: codimension-two curves)", fontsize=10)
    sm = cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=ax, label=label[sw.parameter])
    fig3.colorbar(sm, ax=ax3, label=label[sw.parameter], shrink=0.6, pad=0.1)
    for f, p in ((fig, path), (fig3, path_3d)):
        tight_layout(f)
        with atomic_path(p) as tmp:
            f.savefig(tmp, dpi=110, format="png")
        plt.close(f)


def _surface_mesh(ax3, surface, xn, yn, values, period, m: int = 40) -> None:
    """A surface between its curves of consecutive slices, each curve resampled at
    ``m`` points by arclength (turned to run like its neighbour); a curve that
    wraps around a periodic x is left as lines."""
    prev, strips = None, []
    for i, rows in surface.parts:
        x = np.array([r[xn] for r in rows])
        y = np.array([r[yn] for r in rows])
        if len(x) < 2 or (period and np.any(np.abs(np.diff(x)) > 0.5 * period)):
            prev = None
            continue
        s = np.concatenate([[0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
        t = np.linspace(0, s[-1], m)
        cur = (np.interp(t, s, x), np.interp(t, s, y), np.full(m, values[i]), i)
        if prev is not None and prev[3] == i - 1:
            if np.hypot(*(np.array(prev[:2])[:, 0] - np.array(cur[:2])[:, -1])) < \
                    np.hypot(*(np.array(prev[:2])[:, 0] - np.array(cur[:2])[:, 0])):
                cur = (cur[0][::-1], cur[1][::-1], cur[2], i)
            strips.append((prev, cur))
        prev = cur
    for a, b in strips:
        X, Y, Z = (np.vstack([a[k], b[k]]) for k in range(3))
        ax3.plot_surface(X, Y, Z, color="0.55", alpha=0.25, linewidth=0, shade=False,
                         axlim_clip=True)
