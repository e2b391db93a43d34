"""The figure of an optimisation run: the simulated objective over the plane of the
two ``over`` parameters, orbit-type regions outlined, the optima marked."""

from __future__ import annotations

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import ndimage  # noqa: E402

from ..io import atomic_path  # noqa: E402
from .plot import tight_layout  # noqa: E402

GREEK = {"phi": "φ", "eps": "ε", "alpha": "α", "beta": "β", "gamma": "γ", "omega": "ω",
         "mu": "μ", "theta": "θ"}
MARKS = {"maximize": ("*", "max"), "minimize": ("P", "min")}


def _name(n: str) -> str:
    return GREEK.get(n, n)


def plot_optimum(scan, optima: dict, path, title: str, periodic: dict) -> None:
    """``scan``: a GridScan over two parameters; ``optima``: {sense: Optimum};
    ``periodic``: {parameter: period} of axes that span a whole period (drawn closed)."""
    xn, yn = scan.names
    xs, ys, V, T = _closed(scan, periodic.get(xn))
    fig, ax = plt.subplots(figsize=(8, 6.2))
    lim = np.nanmax(np.abs(V)) if np.isfinite(V).any() else 1.0
    # values are samples at the grid nodes: filled contours between them
    img = ax.contourf(xs, ys, np.ma.masked_invalid(V.T), levels=np.linspace(-lim, lim, 41),
                      cmap="RdBu_r")
    fig.colorbar(img, ax=ax, label=scan.objective.replace("_", " "),
                 ticks=matplotlib.ticker.MaxNLocator(9))
    if np.isfinite(V).sum() > 3 and np.nanmin(V) < 0 < np.nanmax(V):
        ax.contour(xs, ys, V.T, levels=[0.0], colors="k", linewidths=0.9, linestyles="--")
        ax.plot([], [], "k--", lw=0.9, label=f"{scan.objective.replace('_', ' ')} = 0")
    _regions(ax, xs, ys, T)
    failed = np.argwhere(~np.isfinite(V))
    if failed.size:
        ax.plot(xs[failed[:, 0]], ys[failed[:, 1]], "x", color="0.3", ms=5,
                label=f"no orbit ({len(failed)})")
    for sense, opt in optima.items():
        _mark(ax, opt, sense, xn, yn, (xs[0], periodic.get(xn)))
    ax.set_xlim(xs[0], xs[-1])
    ax.set_ylim(ys[0], ys[-1])
    if xn in periodic:
        ticks = np.linspace(xs[0], xs[0] + periodic[xn], 5)
        ax.set_xticks(ticks)
        if abs(xs[0]) < 1e-12 and abs(periodic[xn] - 2 * np.pi) < 1e-12:
            ax.set_xticklabels(["0", "π/2", "π", "3π/2", "2π"])
    ax.set_xlabel(_name(xn))
    ax.set_ylabel(_name(yn))
    ax.set_title(title, fontsize=10, pad=14)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize=8,
              frameon=False)
    tight_layout(fig)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def _closed(scan, period):
    """Axes and values, the first column repeated one period on for a periodic x axis."""
    xs, ys = (np.asarray(a, float) for a in scan.axes)
    V, T = np.asarray(scan.values, float), np.asarray(scan.types, dtype=object)
    if period:
        xs = np.append(xs, xs[0] + period)
        V, T = np.vstack([V, V[:1]]), np.vstack([T, T[:1]])
    return xs, ys, V, T


def _regions(ax, xs, ys, T) -> None:
    """Orbit-type boundaries midway between grid nodes of different type, and the type
    of every connected region of 3+ nodes at its centre."""
    from matplotlib.collections import LineCollection
    xm = np.concatenate([[xs[0]], 0.5 * (xs[1:] + xs[:-1]), [xs[-1]]])
    ym = np.concatenate([[ys[0]], 0.5 * (ys[1:] + ys[:-1]), [ys[-1]]])
    segs = [[(xm[i + 1], ym[j]), (xm[i + 1], ym[j + 1])]
            for i, j in zip(*np.nonzero(T[1:, :] != T[:-1, :]))]
    segs += [[(xm[i], ym[j + 1]), (xm[i + 1], ym[j + 1])]
             for i, j in zip(*np.nonzero(T[:, 1:] != T[:, :-1]))]
    ax.add_collection(LineCollection(segs, colors="0.2", linewidths=0.7))
    if segs:
        ax.plot([], [], "-", color="0.2", lw=0.7, label="orbit-type boundary (grid)")
    for kind in sorted({t for t in T.ravel() if t and t != "failed"}):
        lab, n = ndimage.label(T == kind)
        for j in range(1, n + 1):
            cells = np.argwhere(lab == j)
            if len(cells) >= 3:
                cx, cy = cells.mean(axis=0)
                x, y = np.interp(cx, np.arange(len(xs)), xs), np.interp(cy, np.arange(len(ys)), ys)
                ax.text(x, y, kind, ha="center", va="center", fontsize=9, color="0.1",
                        bbox={"boxstyle": "round,pad=0.15", "fc": "w", "ec": "none", "alpha": 0.6})


def _mark(ax, opt, sense: str, xn: str, yn: str, wrap) -> None:
    """The optimum (drawn at both ends of a periodic axis when it sits at one), its start
    and the other candidates compared."""
    marker, word = MARKS.get(sense, ("o", sense))
    x, y = opt.parameters[xn], opt.parameters[yn]
    xs = [x]
    lo, period = wrap
    if period and min(x - lo, lo + period - x) < 0.02 * period:
        xs.append(x - period if x - lo > period / 2 else x + period)
    for k, xk in enumerate(xs):
        ax.plot(xk, y, marker, color="gold", mec="k", ms=16, zorder=5, clip_on=False,
                label=None if k else
                f"{word} {opt.value:.6g} at {_name(xn)} = {x:.6g}, {_name(yn)} = {y:.6g} "
                f"({opt.orbit_type}{'' if opt.true_optimum else ', not confirmed'})")
    st = opt.start.get("parameters", {})
    if xn in st and yn in st:
        ax.plot(st[xn], st[yn], "o", mfc="none", mec="k", ms=7, zorder=4, clip_on=False)
    for c in opt.candidates:
        if c is not opt:
            ax.plot(c.parameters[xn], c.parameters[yn], "d", color="w", mec="k", ms=6, zorder=4,
                    clip_on=False)
