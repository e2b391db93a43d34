"""Text labels placed off the curves and off each other.

Positions are searched in display pixels (where overlap is what a reader sees) and
the text is then anchored in data coordinates, so the layout holds at any dpi and
in vector output. A label is "crowded" when no candidate is free; it is then put
where it collides least and reported, never dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib.transforms import Bbox

PAD = 2.0            # pixels kept free around a label


@dataclass
class Placed:
    """A label drawn: its artist, its box in display pixels, and whether it is free."""

    text: str
    artist: object
    bbox: Bbox
    clean: bool


class Crowd:
    """What labels in one axes must avoid: curve pixels, markers and placed labels."""

    def __init__(self, ax, renderer):
        self.ax, self.renderer = ax, renderer
        self.area = ax.get_window_extent(renderer)
        self.points = np.empty((0, 2))
        self.boxes: list = []

    def add_curves(self, pieces: list, spacing: float = 2.0) -> None:
        """Sample each polyline every ``spacing`` pixels (steps can be long)."""
        for x, y in pieces:
            self.points = np.vstack([self.points, densify(self.to_px(x, y), spacing)])

    def add_markers(self, x, y, radius: float) -> None:
        """Markers of ``radius`` pixels at data points: their centre and corners."""
        c = self.to_px(x, y)
        ring = np.array([[0, 0], [1, 1], [1, -1], [-1, 1], [-1, -1]]) * radius
        self.points = np.vstack([self.points] + [c + r for r in ring])

    def to_px(self, x, y) -> np.ndarray:
        xy = np.column_stack([np.atleast_1d(x), np.atleast_1d(y)]).astype(float)
        return self.ax.transData.transform(xy)

    def clamp(self, centre, w: float, h: float) -> np.ndarray:
        """The centre moved so that a w x h box lies inside the axes (near a face a
        label slides along it instead of being given up)."""
        a = self.area
        cx = min(max(centre[0], a.x0 + w / 2 + PAD), a.x1 - w / 2 - PAD)
        cy = min(max(centre[1], a.y0 + h / 2 + PAD), a.y1 - h / 2 - PAD)
        return np.array([cx, cy])

    def cost(self, bbox: Bbox, leader=None) -> float:
        """0 when ``bbox`` is free; 1 per curve pixel, 1000 per label it touches;
        infinite when it leaves the axes. ``leader`` (anchor, centre): a leader line
        also costs 1 per curve pixel it passes, away from its anchor."""
        a = self.area
        if bbox.x0 < a.x0 or bbox.x1 > a.x1 or bbox.y0 < a.y0 or bbox.y1 > a.y1:
            return np.inf
        P = self.points
        inside = ((P[:, 0] >= bbox.x0 - PAD) & (P[:, 0] <= bbox.x1 + PAD)
                  & (P[:, 1] >= bbox.y0 - PAD) & (P[:, 1] <= bbox.y1 + PAD))
        hits = sum(1 for b in self.boxes if _overlap(b, bbox, PAD))
        crossed = 0
        if leader is not None and len(P):
            A, C = np.asarray(leader[0], float), np.asarray(leader[1], float)
            d = C - A
            f = np.clip(((P - A) @ d) / max(d @ d, 1e-12), 0, 1)
            near = np.hypot(*(A + f[:, None] * d - P).T) < 1.5
            crossed = int((near & (np.hypot(*(P - A).T) > 3 * PAD)).sum())
        return float(inside.sum()) + 1000.0 * hits + crossed


def densify(P: np.ndarray, spacing: float) -> np.ndarray:
    """Points along a display polyline at most ``spacing`` apart."""
    if len(P) < 2:
        return P
    d = np.diff(P, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(d[:, 0], d[:, 1]) / spacing)).astype(int)
    seg = np.repeat(np.arange(len(n)), n)
    frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    return np.vstack([P[seg] + frac[:, None] * d[seg], P[-1:]])


def place(crowd: Crowd, text: str, candidates, leader_from: float = np.inf,
          **style) -> Placed:
    """Draw ``text`` at the first free candidate, else at the least crowded one.

    ``candidates(w, h)``, given the label's size, yields (centre, anchor) pairs in
    display pixels, anchor None or the point the label names (see
    :func:`along_curve`, :func:`around`); a centre is slid inside the axes; a leader
    line is drawn when the label sits more than ``leader_from`` pixels from its anchor."""
    ax = crowd.ax
    art = ax.text(0, 0, text, ha="center", va="center", **style)
    ext = art.get_window_extent(crowd.renderer)
    w, h = ext.width, ext.height
    best = None
    for centre, anchor in candidates(w, h):
        centre = crowd.clamp(centre, w, h)
        box = Bbox.from_bounds(centre[0] - w / 2, centre[1] - h / 2, w, h)
        far = anchor is not None and np.hypot(*np.subtract(centre, anchor)) > leader_from
        c = crowd.cost(box, (anchor, centre) if far else None)
        if best is None or c < best[0]:
            best = (c, centre, anchor, box)
        if c == 0:
            break
    if best is None or not np.isfinite(best[0]):
        centre = crowd.area.x0 + w / 2, crowd.area.y1 - h / 2   # a corner: still drawn
        best = (np.inf, centre, None, Bbox.from_bounds(centre[0] - w / 2,
                                                        centre[1] - h / 2, w, h))
    cost, centre, anchor, box = best
    inv = ax.transData.inverted()
    art.set_position(inv.transform(centre))
    if anchor is not None and np.hypot(*(np.subtract(centre, anchor))) > leader_from:
        art.remove()
        color = style.get("color", "k")
        art = ax.annotate(text, inv.transform(anchor), xytext=inv.transform(centre),
                          textcoords="data", ha="center", va="center",
                          arrowprops=dict(arrowstyle="-", lw=0.7, color=color,
                                          shrinkA=0, shrinkB=1), **style)
    crowd.boxes.append(box)
    return Placed(text, art, box, cost == 0)


def along_curve(P: np.ndarray, gaps_px, prefer: float = 0.5, fractions: int = 15):
    """Candidates beside a display polyline ``P``: at arclength fractions nearest
    ``prefer`` first, on either side, then beyond its two ends, at each gap
    (nearest gap first)."""
    d = np.diff(P, axis=0)
    ds = np.hypot(d[:, 0], d[:, 1])
    s = np.concatenate([[0], np.cumsum(ds)])
    fr = np.linspace(0.06, 0.94, fractions)
    fr = fr[np.argsort(abs(fr - prefer), kind="stable")]

    def gen(w, h):
        if s[-1] <= 0:
            for gap in gaps_px:
                yield P[0] + [0, gap + h / 2], P[0]
            return
        for gap in gaps_px:
            for f in fr:
                k = min(np.searchsorted(s, f * s[-1]) - 1, len(ds) - 1)
                k = max(k, 0)
                t = d[k] / ds[k] if ds[k] > 0 else np.array([1.0, 0.0])
                p = P[k] + t * (f * s[-1] - s[k])
                n = np.array([-t[1], t[0]])
                half = 0.5 * (abs(n[0]) * w + abs(n[1]) * h)
                for side in (1, -1):
                    yield p + side * n * (gap + half), p
            for end, k in ((P[0], 0), (P[-1], len(ds) - 1)):
                t = d[k] / ds[k] if ds[k] > 0 else np.array([1.0, 0.0])
                t = -t if k == 0 else t
                half = 0.5 * (abs(t[0]) * w + abs(t[1]) * h)
                yield end + t * (gap + half), end
    return gen


def around(points_px, gaps_px=(0,)):
    """Candidates centred on given display points (e.g. deep inside a region), in
    order, then shifted by each gap in eight directions."""
    dirs = [(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (-1, 1), (1, -1), (-1, -1)]

    def gen(w, h):
        for gap in gaps_px:
            for p in points_px:
                if gap == 0:
                    yield np.asarray(p, float), None
                    continue
                for dx, dy in dirs:
                    yield np.asarray(p, float) + [dx * (gap + w / 2), dy * (gap + h / 2)], None
    return gen


def _overlap(a: Bbox, b: Bbox, pad: float) -> bool:
    return (a.x0 - pad < b.x1 and b.x0 - pad < a.x1
            and a.y0 - pad < b.y1 and b.y0 - pad < a.y1)
