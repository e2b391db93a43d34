"""Figures of orbits (the paper's Figs. 2, 4 and 9)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..io import atomic_path  # noqa: E402

MODE_COLORS = {"stick": "tab:green", "forward": "tab:red", "backward": "tab:blue"}


def _color(mode: str, k: int) -> str:
    return MODE_COLORS.get(mode, f"C{k % 10}")


def plot_orbit(orbit, path, periods: int | None = None, title: str | None = None) -> None:
    """v(t) over one period, segments coloured by mode; x(t) over ``periods`` periods."""
    nrows = 2 if periods else 1
    fig, axes = plt.subplots(nrows, 1, figsize=(7, 3.2 * nrows), squeeze=False)
    draw_orbit(axes[:, 0], orbit, periods, title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def plot_orbit_grid(items: list, path, title: str) -> None:
    """Several orbits (orbit, periods, title) in a grid of panels."""
    n = len(items)
    cols = 2 if n > 1 else 1
    rows_per = 2 if any(p for _, p, _ in items) else 1
    nrow = (n + cols - 1) // cols
    fig, axes = plt.subplots(nrow * rows_per, cols, figsize=(7 * cols, 3.0 * nrow * rows_per),
                             squeeze=False)
    for k, (orbit, periods, t) in enumerate(items):
        r, c = divmod(k, cols)
        draw_orbit(axes[r * rows_per:(r + 1) * rows_per, c], orbit, periods, t)
    for k in range(n, nrow * cols):
        r, c = divmod(k, cols)
        for ax in axes[r * rows_per:(r + 1) * rows_per, c]:
            ax.axis("off")
    fig.suptitle(title, fontsize=12)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def draw_orbit(axes, orbit, periods=None, title=None) -> None:
    ax = axes[0]
    kv = 0  # velocity is the first state
    seen = set()
    for k, seg in enumerate(orbit.segments):
        t = np.linspace(seg.t_start, seg.t_end, max(3, int(300 * seg.duration / orbit.period)))
        v = np.array([seg.dense(ti)[kv] for ti in t])
        label = None if seg.mode in seen else seg.mode
        seen.add(seg.mode)
        ax.plot(t, v, color=_color(seg.mode, k), lw=2, label=label)
        mid = 0.5 * (seg.t_start + seg.t_end)
        ax.annotate(seg.triplet or "?", (mid, seg.dense(mid)[kv]), textcoords="offset points",
                    xytext=(0, 8), ha="center", fontsize=9)
    for t_sw in orbit.switch_times:
        ax.axvline(t_sw, color="0.8", lw=0.8, zorder=0)
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlim(0, orbit.period)
    ax.set_xticks(np.linspace(0, orbit.period, 5))
    ax.set_xticklabels(["0", "π/2", "π", "3π/2", "2π"])
    ax.set_xlabel("t")
    ax.set_ylabel("v = dx/dt")
    ax.legend(loc="best", fontsize=8)
    p = orbit.params
    head = title or ", ".join(f"{k} = {v:.4g}" for k, v in p.items())
    outs = ", ".join(f"{k} = {v:.6g}" for k, v in orbit.outputs.items())
    ax.set_title(f"{head}\n{orbit.orbit_type}: {{{', '.join(orbit.signature)}}}, {outs}",
                 fontsize=10)
    if periods:
        ax2 = axes[1]
        t = np.linspace(0, periods * orbit.period, 200 * periods)
        ax2.plot(t, orbit.displacement(t), color="k", lw=1.5)
        q = next(iter(orbit.system.quadratures))
        ax2.plot(t, orbit.mean(q) * t, color="0.5", ls="--", lw=1, label=f"mean rate of {q} × t")
        ax2.set_xlabel("t")
        ax2.set_ylabel("x")
        ax2.set_xlim(0, t[-1])
        ax2.legend(loc="best", fontsize=8)
        ax2.set_title(f"progression over {periods} periods", fontsize=10)
    elif len(axes) > 1:
        axes[1].axis("off")


def plot_plane(record: dict, out_dir, path) -> None:
    """The curves of a run in its parameter plane, labelled by branch name."""
    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    draw_plane(ax, record, out_dir)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def plot_panels(records: list, dirs: list, path, title: str) -> None:
    """Panels of a multi-panel figure side by side."""
    fig, axes = plt.subplots(1, len(records), figsize=(5.6 * len(records), 4.6), squeeze=False)
    for ax, rec, d in zip(axes[0], records, dirs):
        draw_plane(ax, rec, d)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def draw_plane(ax, record: dict, out_dir) -> None:
    import csv
    from pathlib import Path

    plane = record["plane"]
    xn, yn = plane["x"]["name"], plane["y"]["name"]
    if record.get("discovery"):
        _regions(ax, record["discovery"])
    for k, br in enumerate(record["branches"]):
        with open(Path(out_dir) / br["csv"]) as f:
            rows = list(csv.DictReader(f))
        x = np.array([float(r[xn]) for r in rows])
        y = np.array([float(r[yn]) for r in rows])
        color = f"C{k % 10}"
        cuts = np.where(np.abs(np.diff(x)) > 0.5 * (plane["x"]["max"] - plane["x"]["min"]))[0] + 1
        for idx in np.split(np.arange(len(x)), cuts):
            ax.plot(x[idx], y[idx], color=color, lw=1.8)
        sp = [r for r in rows if r["label"] and r["label"] != "EP"]
        for r in sp:
            ax.plot(float(r[xn]), float(r[yn]), "o", ms=3.5, color=color)
        m = len(x) // 2
        where = (br["label_at"]["x"], br["label_at"]["y"]) if br.get("label_at") else (x[m], y[m])
        ax.annotate(br["name"], where, textcoords="offset points", xytext=(4, 4),
                    color=color, fontsize=10, fontweight="bold")
    ax.set_xlim(plane["x"]["min"], plane["x"]["max"])
    ax.set_ylim(plane["y"]["min"], plane["y"]["max"])
    if xn == "phi":
        ax.set_xticks(np.linspace(0, 2 * np.pi, 5))
        ax.set_xticklabels(["0", "π/2", "π", "3π/2", "2π"])
    names = {"phi": "φ", "eps": "ε", "alpha": "α"}
    ax.set_xlabel(names.get(xn, xn))
    ax.set_ylabel(names.get(yn, yn))
    fixed = ", ".join(f"{names.get(k, k)} = {v:.4g}" for k, v in record["fixed"].items())
    ax.set_title(f"{record.get('title') or record['problem']} ({fixed})", fontsize=10)
    ax.grid(alpha=0.3)


REGION_COLORS = {"E1": "#fde0dd", "E2": "#deebf7", "E3": "#e5f5e0", "E4": "#fff7bc",
                 "E5": "#efedf5", "E6": "#f0f0f0",
                 "forward": "#fde0dd", "backward": "#deebf7", "zero": "#ffffff"}


def _regions(ax, d: dict) -> None:
    """Shade the verification grid by orbit type and name each connected region."""
    from matplotlib.colors import ListedColormap
    xs, ys, T = np.array(d["xs"]), np.array(d["ys"]), np.array(d["types"], dtype=object)
    kinds = sorted(set(T.ravel()))
    index = {k: i for i, k in enumerate(kinds)}
    img = np.vectorize(index.get)(T)
    cmap = ListedColormap([REGION_COLORS.get(k, "#ffffff") for k in kinds])
    dx, dy = xs[1] - xs[0], ys[1] - ys[0]
    ax.imshow(img, origin="lower", aspect="auto", cmap=cmap, vmin=-0.5, vmax=len(kinds) - 0.5,
              extent=(xs[0] - dx / 2, xs[-1] + dx / 2, ys[0] - dy / 2, ys[-1] + dy / 2),
              interpolation="nearest", zorder=0)
    for r in d["regions"]:
        if r["cells"] >= 4:
            label = {"forward": "forward\nv̄ > 0", "backward": "backward\nv̄ < 0"}.get(
                r["type"], r["type"].replace("other: ", "").replace("-", "\n"))
            ax.text(r["x"], r["y"], label,
                    ha="center", va="center", fontsize=11, color="0.25", zorder=1)


# ------------------------------------------------------------------ sweeps
AXIS_NAMES = {"phi": "φ", "eps": "ε", "alpha": "α"}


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
    label = {n: AXIS_NAMES.get(n, n) for n in (xn, yn, sw.parameter)}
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
        if period:
            _angle_ticks(a, cfg.plane.x.min, cfg.plane.x.max)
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
        f.tight_layout()
        with atomic_path(p) as tmp:
            f.savefig(tmp, dpi=110, format="png")
        plt.close(f)


def _angle_ticks(ax, lo: float, hi: float) -> None:
    """Multiples of pi/2 as ticks, where the axis shows at least three of them."""
    k = np.arange(np.ceil(lo / (np.pi / 2) - 1e-9), np.floor(hi / (np.pi / 2) + 1e-9) + 1)
    if len(k) < 3:
        return
    names = {0: "0", 1: "π/2", 2: "π", 3: "3π/2", 4: "2π"}
    ax.set_xticks(k * np.pi / 2)
    ax.set_xticklabels([names.get(int(i), f"{int(i)}π/2") for i in k])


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
