"""Figures: polygon shading, label placement, special point legend, vector output,
orbit panels. Plane figures are drawn from small synthetic run folders whose true
regions are known in closed form (the expected types never come from the code under
test); orbit figures use real simulated VDS orbits."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.text import Text

from vdbvp.app import plot
from vdbvp.app.labels import densify
from vdbvp.app.shading import Box, rasterise, sample_points, split_polyline
from vdbvp.errors import VdbvpError

TWO_PI = 2 * math.pi
Y0, Y1 = 0.001, 0.999
XC = TWO_PI - 0.5              # the second vertical curve


def upper(x):                  # curve cs1: wraps across the periodic face phi = 2pi
    return 0.5 + 0.2 * np.sin(x)


def truth(x, y) -> str:
    """The regions the synthetic curves bound; E4 crosses the face phi = 0 = 2pi."""
    if y > upper(x):
        return "E3"
    return "E6" if math.pi < x < XC else "E4"


def special(kind, x, y, terminal=False):
    return {"type": kind, "terminal": terminal, "phi": float(x % TWO_PI), "eps": float(y)}


def curves(extra: int = 0) -> dict:
    xa = np.linspace(1.0, 1.0 + TWO_PI, 160)
    yb = np.linspace(Y0, upper(math.pi), 40)
    yc = np.linspace(Y0, upper(XC), 40)
    out = {"cs1": (xa, upper(xa)), "ad1": (np.full_like(yb, math.pi), yb),
           "ad2": (np.full_like(yc, XC), yc)}
    for k in range(extra):     # close parallel curves: their names cannot sit between them
        x = np.linspace(0.4, 2.6, 60)
        out[f"zz{k}"] = (x, 0.08 + 0.025 * k + 0.0 * x)
    return out


def write_run(tmp_path, specials=None, extra=0, grid=(32, 20), problem="syn") -> dict:
    """A run folder as the runner writes it: run.json (with the verification grid of
    types, from :func:`truth`) and one CSV per curve."""
    branches = []
    for name, (x, y) in curves(extra).items():
        lines = ["eps,alpha,phi,mean_velocity,label,step"]
        lines += [f"{float(b)!r},0.456,{float(a % TWO_PI)!r},0.0,,{k}"
                  for k, (a, b) in enumerate(zip(x, y))]
        (tmp_path / f"{name}.csv").write_text("\n".join(lines) + "\n")
        branches.append({"name": name, "csv": f"{name}.csv",
                         "special_points": (specials or {}).get(name, [])})
    nx, ny = grid
    xs = (np.arange(nx) + 0.5) * TWO_PI / nx
    ys = Y0 + (np.arange(ny) + 0.5) * (Y1 - Y0) / ny
    rec = {"problem": problem, "title": "synthetic", "system": "vds", "fixed": {"alpha": 0.456},
           "plane": {"x": {"name": "phi", "min": 0.0, "max": TWO_PI},
                     "y": {"name": "eps", "min": Y0, "max": Y1}},
           "branches": branches,
           "discovery": {"xs": xs.tolist(), "ys": ys.tolist(),
                         "types": [[truth(x, y) for x in xs] for y in ys]}}
    (tmp_path / "run.json").write_text(json.dumps(rec))
    return rec


CURVE_POINTS = np.vstack([densify(np.column_stack([cx / TWO_PI, (cy - Y0) / (Y1 - Y0)]), 1e-3)
                          for cx, cy in curves().values()])      # in box units


def distance_to_curves(x, y) -> np.ndarray:
    """Distance of points to the curves in box units (x over 2pi, y over the eps
    range), measured across the periodic face."""
    q = np.column_stack([np.atleast_1d(x) / TWO_PI, (np.atleast_1d(y) - Y0) / (Y1 - Y0)])
    from scipy.spatial import cKDTree
    tree = cKDTree(np.vstack([CURVE_POINTS + [s, 0] for s in (-1, 0, 1)]))
    return tree.query(q)[0]


def kinds_containing(art, x, y) -> list:
    """For each point, the region types whose drawn polygons contain it."""
    q = np.column_stack([np.atleast_1d(x), np.atleast_1d(y)])
    inside = {kind: np.any([p.contains_points(q) for p in cs.get_paths()], axis=0)
              for kind, cs in art.shading.items()}
    return [[k for k in inside if inside[k][i]] for i in range(len(q))]


@pytest.fixture(scope="module")
def drawing(tmp_path_factory):
    folder = tmp_path_factory.mktemp("run")
    rec = write_run(folder)
    d = plot.plane_figure(rec, folder)
    yield rec, d
    plt.close(d.fig)


def test_every_grid_point_lies_in_a_polygon_of_its_own_type(drawing):
    rec, d = drawing
    art = d.arts[0]
    g = rec["discovery"]
    X, Y = np.meshgrid(g["xs"], g["ys"])
    types = np.array(g["types"]).ravel()
    off = distance_to_curves(X.ravel(), Y.ravel()) > 0.01     # on a curve: either side
    found = kinds_containing(art, X.ravel()[off], Y.ravel()[off])
    assert found == [[t] for t in types[off]]
    assert off.sum() > 0.9 * 32 * 20


def test_shading_follows_the_curves_between_grid_points(drawing):
    """Away from the curves by 1.5% of the box, the shading is the true region even
    where a grid cell straddles a curve (what block shading got wrong)."""
    _, d = drawing
    art = d.arts[0]
    X, Y = np.meshgrid(np.linspace(0.01, TWO_PI - 0.01, 150), np.linspace(Y0 + 0.01, Y1 - 0.01, 90))
    x, y = X.ravel(), Y.ravel()
    off = distance_to_curves(x, y) > 0.015
    found = kinds_containing(art, x[off], y[off])
    wrong = [(a, b, f) for a, b, f in zip(x[off], y[off], found) if f != [truth(a, b)]]
    assert not wrong and off.sum() > 0.8 * len(x)


def test_a_region_across_the_periodic_face_is_one_region_with_one_name(drawing):
    _, d = drawing
    art = d.arts[0]
    names = sorted(p.text for p in art.region_labels)
    assert names == ["E3", "E4", "E6"]
    assert d.arts[0].regions.unseeded == 0


def test_a_missing_curve_is_drawn_as_such_and_no_type_reaches_around_a_curve(tmp_path):
    """Without ad2, E4 and E6 meet where no curve was computed: the shading splits
    there (within a grid cell of the true line, drawn and named in the legend), and
    nowhere else does a type cross a computed curve."""
    rec = write_run(tmp_path)
    rec["branches"] = [b for b in rec["branches"] if b["name"] != "ad2"]
    d = plot.plane_figure(rec, tmp_path)
    art = d.arts[0]
    assert art.regions.mixed == 1
    assert "type change on no computed curve" in [t.get_text()
                                                  for t in art.ax.get_legend().get_texts()]
    X, Y = np.meshgrid(np.linspace(0.01, TWO_PI - 0.01, 150), np.linspace(0.02, 0.98, 90))
    x, y = X.ravel(), Y.ravel()
    off = distance_to_curves(x, y) > 0.015
    found = kinds_containing(art, x[off], y[off])
    wrong = [(a, b) for a, b, f in zip(x[off], y[off], found) if f != [truth(a, b)]]
    assert wrong and all(abs(a - XC) < TWO_PI / 32 for a, _ in wrong)
    plt.close(d.fig)


def test_names_overlap_neither_each_other_nor_curves(tmp_path):
    rec = write_run(tmp_path, extra=4)
    d = plot.plane_figure(rec, tmp_path)
    art = d.arts[0]
    d.fig.canvas.draw()                       # a real render: the boxes it drew
    renderer = d.fig.canvas.get_renderer()
    placed = art.region_labels + art.curve_labels
    assert len(art.curve_labels) == 7
    boxes = [Text.get_window_extent(p.artist, renderer) for p in placed]   # without leaders
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            assert not boxes[i].overlaps(boxes[j]), (placed[i].text, placed[j].text)
    ax = art.ax
    pts = np.vstack([densify(ax.transData.transform(np.column_stack(p)), 1.0)
                     for c in art.curves for p in c.pieces])
    for p, b in zip(placed, boxes):
        inside = ((pts[:, 0] > b.x0) & (pts[:, 0] < b.x1)
                  & (pts[:, 1] > b.y0) & (pts[:, 1] < b.y1))
        assert not inside.any(), f"{p.text} lies on a curve"
    assert d.crowded == []
    plt.close(d.fig)


def test_every_special_point_kind_has_a_legend_entry_and_its_own_marker(tmp_path):
    kinds = ["CS", "AS", "GS", "SS", "C2", "FP", "SV", "UZ", "MX"]
    x = np.linspace(1.2, 6.0, len(kinds))
    sp = {"cs1": [special(k, xi, upper(xi)) for k, xi in zip(kinds, x)],
          "ad1": [special("EP", math.pi, Y0, terminal=False),      # a start: not drawn
                  special("EP", math.pi, upper(math.pi), terminal=True)],
          "ad2": [special("EP", XC, Y0, terminal=True)]}
    rec = write_run(tmp_path, specials=sp)
    rec["discovery"]["types"][3][5] = "?"             # a failed simulation on the grid
    d = plot.plane_figure(rec, tmp_path)
    ax = d.arts[0].ax
    legend = ax.get_legend()
    entries = {t.get_text().split()[0] for t in legend.get_texts()}
    assert set(kinds) | {"EP"} <= entries
    assert "grid point not classified" in [t.get_text() for t in legend.get_texts()]
    styles = [(h.get_marker(), h.get_markerfacecolor())
              for h, t in zip(legend.legend_handles, legend.get_texts())
              if t.get_text().split()[0] in set(kinds) | {"EP"}]
    assert len(styles) == len(set(styles)) == len(kinds) + 1
    ep = [a for a in ax.lines if a.get_gid() == "special-EP"]
    assert len(ep) == 1 and len(ep[0].get_xdata()) == 2     # only the terminal ones
    plt.close(d.fig)


def test_a_run_without_a_grid_is_shaded_from_its_samples_as_drift(tmp_path):
    """A seeded zero-drift run (Fig. 8) has region samples instead of a grid; its
    regions are forward and backward drift."""
    rec = write_run(tmp_path)
    del rec["discovery"]
    drift = {"E3": "forward", "E4": "backward", "E6": "forward"}
    box = Box(0.0, TWO_PI, Y0, Y1, periodic_x=True)
    pieces = [p for x, y in curves().values() for p in split_polyline(x % TWO_PI, y, box)]
    rec["region_samples"] = [{"x": x, "y": y, "type": drift[truth(x, y)]}
                             for x, y in sample_points(pieces, box)]
    d = plot.plane_figure(rec, tmp_path)
    art = d.arts[0]
    # the two forward areas meet along cs1 (no change there): one area, one name
    assert sorted(p.text for p in art.region_labels) == ["backward drift", "forward drift"]
    X, Y = np.meshgrid(np.linspace(0.01, TWO_PI - 0.01, 60), np.linspace(0.02, 0.98, 40))
    x, y = X.ravel(), Y.ravel()
    off = distance_to_curves(x, y) > 0.015
    assert kinds_containing(art, x[off], y[off]) == [[drift[truth(a, b)]]
                                                     for a, b in zip(x[off], y[off])]
    plt.close(d.fig)


def test_pdf_and_svg_beside_png(tmp_path):
    rec = write_run(tmp_path)
    res = plot.plot_plane(rec, tmp_path, tmp_path / "syn.png", ("png", "pdf", "svg"))
    assert [p.name for p in res.files] == ["syn.png", "syn.pdf", "syn.svg"]
    assert (tmp_path / "syn.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "syn.pdf").read_bytes()[:5] == b"%PDF-"
    root = ET.parse(tmp_path / "syn.svg").getroot()
    assert root.tag.endswith("svg") and len(list(root.iter())) > 100
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]   # no temp files


def test_a_figure_name_must_have_a_known_suffix(tmp_path):
    with pytest.raises(VdbvpError, match=r"x\.jpg.*png, pdf, svg"):
        plot.figure_paths(tmp_path / "x.jpg")
    assert plot.figure_paths(tmp_path / "x.png", ("png", "svg"))[1].name == "x.svg"


def test_split_at_the_periodic_face_adds_the_crossing_on_both_faces():
    box = Box(0.0, TWO_PI, 0.0, 1.0, periodic_x=True)
    x = np.linspace(5.0, 8.0, 31)          # y = x / 10 unwrapped; crosses 2pi once
    pieces = split_polyline(x % TWO_PI, x / 10, box)
    assert len(pieces) == 2
    (xa, ya), (xb, yb) = pieces
    assert xa[-1] == TWO_PI and xb[0] == 0.0
    assert ya[-1] == pytest.approx(TWO_PI / 10) and yb[0] == pytest.approx(TWO_PI / 10)


def test_samples_for_runs_without_a_grid_lie_inside_every_region():
    box = Box(0.0, TWO_PI, Y0, Y1, periodic_x=True)
    pieces = [p for x, y in curves().values() for p in split_polyline(x % TWO_PI, y, box)]
    pts = sample_points(pieces, box)
    assert {truth(x, y) for x, y in pts} == {"E3", "E4", "E6"}
    assert min(distance_to_curves(*np.array(pts).T)) > 0.02
    walls = rasterise(pieces, box, (200, 320), 1)
    assert walls.any() and not walls.all()


# ------------------------------------------------------------------ orbits
@pytest.fixture(scope="module")
def fig9_orbits():
    from vdbvp.core.simulate import periodic_orbit
    from vdbvp.systems import VDS
    a = periodic_orbit(VDS, {"eps": 0.5, "alpha": 0.456, "phi": math.pi / 2})
    c = periodic_orbit(VDS, {"eps": 0.4271, "alpha": 0.456, "phi": 1.1121})   # Fig. 9(c)
    return a, c


def test_orbit_panels_share_axes_and_every_segment_is_visible(fig9_orbits):
    a, c = fig9_orbits
    shortest = min(s.duration for s in c.segments)
    assert shortest < 0.005                    # the Fig. 9(c) stick this test is about
    fig = plot.orbit_grid_figure([(a, 5, "(a)"), (c, 5, "(c)")], "test")
    axes = fig.axes
    v_axes, x_axes = [axes[0], axes[1]], [axes[2], axes[3]]
    renderer = fig.canvas.get_renderer()
    for group in (v_axes, x_axes):
        ticks = [[t.get_text() for t in ax.get_xticklabels()] for ax in group]
        assert ticks[0] == ticks[1] and all("π" in t for t in ticks[0][1:])
        assert group[0].get_xlim() == group[1].get_xlim()
        assert group[0].get_ylim() == group[1].get_ylim()
    for ax, orbit in zip(v_axes, (a, c)):
        for seg in orbit.segments:
            mid = 0.5 * (seg.t_start + seg.t_end)
            drawn = [ln.get_window_extent(renderer) for ln in ax.lines
                     if len(ln.get_xdata()) and min(ln.get_xdata()) <= mid <= max(ln.get_xdata())
                     and ln.get_color() != "k" and ln.get_linestyle() != "--"]
            assert max(b.width for b in drawn) >= 4.0, (seg.triplet, seg.duration)
    plt.close(fig)


def test_segment_names_stay_inside_their_panels(fig9_orbits):
    a, c = fig9_orbits
    fig = plot.orbit_grid_figure([(a, None, "(a)"), (c, None, "(c)")], "test")
    renderer = fig.canvas.get_renderer()
    for ax, orbit in zip(fig.axes, (a, c)):
        area = ax.get_window_extent(renderer)
        title = ax.title.get_window_extent(renderer)
        texts = [t for t in ax.texts]
        assert len(texts) == len(orbit.segments)
        boxes = [t.get_window_extent(renderer) for t in texts]
        for i, b in enumerate(boxes):
            assert area.x0 <= b.x0 and b.x1 <= area.x1 and area.y0 <= b.y0 and b.y1 <= area.y1
            assert not b.overlaps(title)
            assert not any(b.overlaps(o) for o in boxes[i + 1:])
    plt.close(fig)


def test_cli_orbit_plot_writes_svg(tmp_path):
    from vdbvp.app.cli import main
    out = tmp_path / "orbit.svg"
    assert main(["orbit", "--eps", "0.5", "--alpha", "0.456", "--phi", "pi/2",
                 "--plot", str(out), "--periods", "2"]) == 0
    assert ET.parse(out).getroot().tag.endswith("svg")


def test_cli_run_writes_the_vector_figures_beside_the_png(tmp_path):
    from vdbvp.app.cli import main
    f = tmp_path / "one.yaml"
    f.write_text("problem: one\norbits:\n  - {name: a, eps: 0.5, alpha: 0.456, phi: pi/2}\n")
    assert main(["run", str(f), "--out", str(tmp_path / "out"), "--quiet",
                 "--format", "pdf"]) == 0
    files = {p.name for p in (tmp_path / "out").iterdir()}
    assert {"a.png", "a.pdf", "one.png", "one.pdf"} <= files and not {"a.svg", "one.svg"} & files
    rec = json.loads((tmp_path / "out" / "run.json").read_text())
    assert rec["figures"] == ["one.png", "one.pdf"]
    assert (tmp_path / "out" / "one.pdf").read_bytes()[:5] == b"%PDF-"
