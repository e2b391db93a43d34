"""The bifurcation diagram of one-parameter families: each output against the parameter.

Read from the run's CSVs (so a resumed run draws the families it kept): one
column of panels per family, one panel per named output, the L2 norm and the
largest Floquet multiplier (with the unit circle's |mu| = 1).
Stable parts are solid, unstable ones dashed, unknown ones (the multipliers
failed) dotted; colours are the pieces' signatures; special points are
marked and labelled, with their kinds in the legend.
"""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from ..core.results import PointKind  # noqa: E402
from ..io import atomic_path  # noqa: E402
from .plot import tight_layout  # noqa: E402

STYLES = {"true": "-", "false": "--", "": ":"}
STYLE_NAMES = {"true": "stable", "false": "unstable", "": "stability unknown"}
MARKERS = {"FP": "s", "PD": "D", "NS": "h", "ST": "*", "BP": "P", "CS": "o", "SS": "o",
           "AS": "^", "GS": "v", "SV": "x", "TG": "<", "UZ": "d", "MX": "X"}
SKIP = {"EP"}                  # ends are obvious in a line plot


def read_family_csv(path) -> list:
    """Rows with numbers as floats; ``stable`` and the texts as written."""
    text = {"label", "signature", "stable"}
    with open(path, newline="") as f:
        return [{k: (v if k in text else float(v) if v != "" else np.nan) for k, v in r.items()}
                for r in csv.DictReader(f)]


def plot_families(record: dict, out_dir, path, title: str = "") -> None:
    """One column per family of ``record`` (run.json); rows: outputs, norm, multiplier."""
    fams = record["families"]
    ys = list(record.get("outputs", [])) + ["l2_norm", "max_multiplier"]
    fig, axes = plt.subplots(len(ys), len(fams), figsize=(7.5 * len(fams), 3.4 * len(ys)),
                             squeeze=False, sharex="col")
    for j, fam in enumerate(fams):
        rows = read_family_csv(Path(out_dir) / fam["csv"])
        for i, y in enumerate(ys):
            draw_family(axes[i, j], rows, fam["parameter"], y, legend=(i == 0))
        axes[0, j].set_title(fam["name"] + _failures_note(fam), fontsize=10)
        axes[-1, j].set_xlabel(fam["parameter"])
    if title:
        fig.suptitle(title, fontsize=12)
    tight_layout(fig)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def _failures_note(fam: dict) -> str:
    n = len(fam.get("failures", []))
    return f"  ({n} failure{'s' * (n > 1)}: see run.json)" if n else ""


def draw_family(ax, rows: list, x: str, y: str, legend: bool = True) -> None:
    """One output against the parameter; pieces coloured by signature."""
    colors = {}
    for piece in _pieces(rows):
        sig = piece[0]["signature"]
        color = colors.setdefault(sig, f"C{len(colors) % 10}")
        for part in _runs_of(piece):
            ax.plot([r[x] for r in part], [r[y] for r in part], STYLES[part[-1]["stable"]],
                    color=color, lw=1.6)
    kinds = _mark_specials(ax, rows, x, y)
    if y == "max_multiplier":          # the stability boundary |mu| = 1
        ax.axhline(1.0, color="0.5", lw=0.8, ls="-.")
        ax.set_ylabel("max |Floquet multiplier|")
        if np.nanmax([r[y] for r in rows] + [0.0]) > 10:
            ax.set_yscale("symlog", linthresh=1.0)   # linear up to 1, then decades
            ax.set_ylim(bottom=0.0)
        else:                          # a little room below: stick orbits sit at 0
            ax.set_ylim(bottom=-0.03 * ax.get_ylim()[1])
    else:
        ax.set_ylabel(y)
    ax.grid(alpha=0.3)
    if legend:
        handles = [Line2D([], [], color=c, lw=2, label="{" + s.replace(" ", ", ") + "}")
                   for s, c in colors.items()]
        seen = {r["stable"] for r in rows}
        handles += [Line2D([], [], color="k", ls=STYLES[k], label=STYLE_NAMES[k])
                    for k in STYLES if k in seen]
        handles += [Line2D([], [], color="k", marker=MARKERS.get(k, "o"), ls="", mfc="none",
                           label=f"{k}: {_short(k)}") for k in kinds]
        ax.legend(handles=handles, fontsize=7, loc="best", framealpha=0.85)


def _pieces(rows: list) -> list:
    out = []
    for r in rows:
        if not out or out[-1][-1]["piece"] != r["piece"]:
            out.append([])
        out[-1].append(r)
    return out


def _runs_of(piece: list) -> list:
    """Consecutive rows of one stability; neighbouring runs share their end point."""
    runs = [[piece[0]]]
    for a, b in zip(piece, piece[1:]):
        if b["stable"] != a["stable"] and len(runs[-1]) > 1:
            runs.append([a])
        runs[-1].append(b)
    return runs


def _mark_specials(ax, rows: list, x: str, y: str) -> list:
    """Markers at the labelled rows; one text per place (a switch is labelled on both
    pieces, a fold and a change of stability often coincide): 'FP, ST'."""
    kinds, places = [], {}
    for r in rows:
        lab = r["label"]
        if not lab or lab in SKIP or not np.isfinite(r[y]):
            continue
        ax.plot(r[x], r[y], MARKERS.get(lab, "o"), color="k", ms=6, mfc="none")
        labs = places.setdefault(_place(ax, r[x], r[y]), (r[x], r[y], []))[2]
        if lab not in labs:
            labs.append(lab)
        if lab not in kinds:
            kinds.append(lab)
    for px, py, labs in places.values():
        ax.annotate(", ".join(labs), (px, py), textcoords="offset points", xytext=(4, 5),
                    fontsize=8)
    return kinds


def _place(ax, x: float, y: float) -> tuple:
    """Points closer than about 1% of the data range share a label."""
    return (round(x / _span(ax, "x"), 2), round(y / _span(ax, "y"), 2))


def _span(ax, which: str) -> float:
    lo, hi = (ax.dataLim.intervalx if which == "x" else ax.dataLim.intervaly)
    return (hi - lo) or 1.0


def _short(label: str) -> str:
    text = PointKind[label].value if label in PointKind.__members__ else label
    return text.split(":")[0]
