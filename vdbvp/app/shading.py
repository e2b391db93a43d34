"""Regions of a parameter plane as areas bounded by the computed curves and the box.

The curves are drawn thick on a fine raster of the box; the rest of the box falls
into connected components, each bounded by curves and box faces (a periodic x axis
joins its two faces). A component takes its orbit type from the classified points
inside it (the verification grid of a discover run, or samples): where those points
disagree, a curve is missing there and the component is split between them by
nearest point within it, so shading never crosses a computed curve and never hides a
classified point. A component with no classified point is left unshaded and counted.
The figure draws each type as filled contours of this raster: polygons.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class Box:
    """The plane's box; ``periodic_x``: the faces x0 and x1 are the same line."""

    x0: float
    x1: float
    y0: float
    y1: float
    periodic_x: bool = False

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0


@dataclass(frozen=True)
class Seed:
    """A classified point of the plane."""

    x: float
    y: float
    kind: str


@dataclass
class RegionMap:
    """Types on a raster of the box: ``image[j, i]`` indexes ``kinds`` (-1: unshaded)
    at pixel centre (xc[i], yc[j]); ``component`` numbers the curve-bounded areas
    (0 on the drawn curves)."""

    box: Box
    kinds: list
    image: np.ndarray
    component: np.ndarray
    n_components: int
    unseeded: int              # components without a classified point (unshaded)
    seeds_on_curves: int       # classified points that fall on a drawn curve (not used)
    mixed: int = 0             # components split between types: a curve is missing there

    def centres(self) -> tuple:
        ny, nx = self.image.shape
        b = self.box
        return (b.x0 + (np.arange(nx) + 0.5) * b.width / nx,
                b.y0 + (np.arange(ny) + 0.5) * b.height / ny)

    def kind_at(self, x: float, y: float) -> str | None:
        """The shaded type at (x, y), None where unshaded."""
        j, i = _pixel(self.box, self.image.shape, x, y)
        k = self.image[j, i]
        return self.kinds[k] if k >= 0 else None

    def patches(self) -> list:
        """Connected areas of one type: [(kind, mask)], the largest first."""
        out = []
        for k, kind in enumerate(self.kinds):
            mask = self.image == k
            rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
            if not len(rows):
                continue
            # labelled on its bounding box (the same numbering: raster order is kept);
            # it joins across the x faces only if it reaches both
            r = slice(rows[0], rows[-1] + 1)
            c = slice(cols[0], cols[-1] + 1)
            wraps = self.box.periodic_x and cols[0] == 0 and cols[-1] == mask.shape[1] - 1
            lab, n = _label(mask[r, c], wraps)
            for m in range(1, n + 1):
                full = np.zeros_like(mask)
                full[r, c] = lab == m
                out.append((kind, full))
        return sorted(out, key=lambda p: -p[1].sum())


def split_polyline(x, y, box: Box) -> list:
    """A curve's points as pieces to draw: cut where it wraps across a periodic x
    face, with the crossing point added on both faces (so no gap opens at the face)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) == 0:
        return []
    if not box.periodic_x:
        return [(x, y)]
    pieces = []
    xs, ys = [x[0]], [y[0]]
    for k in range(1, len(x)):
        dx = x[k] - x[k - 1]
        if abs(dx) > 0.5 * box.width:              # wrapped between k-1 and k
            shift = -box.width if dx > 0 else box.width
            xe = box.x1 if shift > 0 else box.x0    # face the curve leaves through
            f = (xe - x[k - 1]) / (x[k] + shift - x[k - 1])
            ye = y[k - 1] + f * (y[k] - y[k - 1])
            xs.append(xe), ys.append(ye)
            pieces.append((np.array(xs), np.array(ys)))
            xs, ys = [box.x0 if shift > 0 else box.x1], [ye]
        xs.append(x[k]), ys.append(y[k])
    pieces.append((np.array(xs), np.array(ys)))
    return pieces


def region_map(pieces: list, box: Box, seeds: list, shape=(600, 960),
               wall: int = 1) -> RegionMap:
    """Classify the raster of ``box`` into curve-bounded, typed areas.

    ``pieces``: polylines [(x, y)] already split by :func:`split_polyline`;
    ``seeds``: classified points (a "?" kind is not a type and is ignored);
    ``wall``: half-width in pixels of the drawn curves (closes gaps below it; one
    pixel already makes a curve a 4-connected barrier, and the band stays narrower
    than the curve's drawn line, which covers it)."""
    walls = rasterise(pieces, box, shape, wall)
    comp, n = _label(~walls, box.periodic_x)
    walls, comp, n = _drop_slivers(walls, comp, n, (2 * wall + 1) ** 2)
    kinds = sorted({s.kind for s in seeds if s.kind != "?"})
    index = {k: i for i, k in enumerate(kinds)}
    by_comp: dict = {}
    on_curves = 0
    for s in seeds:
        if s.kind == "?":
            continue
        c = comp[_pixel(box, shape, s.x, s.y)]
        if c == 0:
            on_curves += 1
            continue
        by_comp.setdefault(int(c), []).append(s)
    image = np.full(shape, -1, dtype=int)
    for c, group in by_comp.items():
        _fill_component(image, comp == c, group, index, box)
    _fill_walls(image, walls)
    mixed = sum(1 for g in by_comp.values() if len({s.kind for s in g}) > 1)
    return RegionMap(box, kinds, image, comp, n, n - len(by_comp), on_curves, mixed)


def near_curves(rmap: RegionMap, margin: int = 3) -> np.ndarray:
    """Pixels within ``margin`` pixels of a drawn curve (where a change of type is
    the curve's; elsewhere no computed curve explains it)."""
    return ndimage.binary_dilation(rmap.component == 0, iterations=margin)


def rasterise(pieces: list, box: Box, shape: tuple, wall: int) -> np.ndarray:
    """Pixels within ``wall`` pixels of a curve."""
    ny, nx = shape
    mask = np.zeros(shape, dtype=bool)
    for x, y in pieces:
        u = (np.asarray(x) - box.x0) / box.width * nx - 0.5
        v = (np.asarray(y) - box.y0) / box.height * ny - 0.5
        if len(u) == 1:
            pu, pv = u, v
        else:
            du, dv = np.diff(u), np.diff(v)
            n = np.maximum(1, np.ceil(2 * np.maximum(abs(du), abs(dv)))).astype(int)
            seg = np.repeat(np.arange(len(n)), n)
            frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
            pu = np.append(u[seg] + frac * du[seg], u[-1])
            pv = np.append(v[seg] + frac * dv[seg], v[-1])
        i = np.clip(np.rint(pu).astype(int), 0, nx - 1)
        j = np.clip(np.rint(pv).astype(int), 0, ny - 1)
        mask[j, i] = True
    r = np.arange(-wall, wall + 1)
    disk = (r[:, None] ** 2 + r[None, :] ** 2) <= wall * wall + wall
    if box.periodic_x:       # the drawn width wraps across the face
        padded = np.pad(mask, ((0, 0), (wall, wall)), mode="wrap")
        return ndimage.binary_dilation(padded, structure=disk)[:, wall:-wall]
    return ndimage.binary_dilation(mask, structure=disk)


def sample_points(pieces: list, box: Box, per_component: int = 3, shape=(200, 320),
                  min_pixels: int = 30) -> list:
    """Points deep inside each curve-bounded component (for runs without a grid):
    [(x, y)], up to ``per_component`` each, spread apart. Components smaller than
    ``min_pixels`` get none (they stay unshaded and are counted)."""
    walls = rasterise(pieces, box, shape, 1)
    comp, n = _label(~walls, box.periodic_x)
    ny, nx = shape
    pts = []
    for c in range(1, n + 1):
        mask = comp == c
        if mask.sum() < min_pixels:
            continue
        depth = ndimage.distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1]
        for _ in range(per_component):
            j, i = np.unravel_index(np.argmax(depth), shape)
            if depth[j, i] < 2:
                break
            pts.append((box.x0 + (i + 0.5) * box.width / nx,
                        box.y0 + (j + 0.5) * box.height / ny))
            jj, ii = np.ogrid[:ny, :nx]
            depth[(jj - j) ** 2 + (ii - i) ** 2 <= (1.5 * depth[j, i]) ** 2] = 0
    return pts


def _pixel(box: Box, shape: tuple, x: float, y: float) -> tuple:
    ny, nx = shape
    i = int(np.clip(np.floor((x - box.x0) / box.width * nx), 0, nx - 1))
    j = int(np.clip(np.floor((y - box.y0) / box.height * ny), 0, ny - 1))
    return j, i


def _label(mask: np.ndarray, periodic_x: bool) -> tuple:
    """Connected components (4-neighbours: a diagonal curve blocks), joined across
    the x faces when x is periodic; labels 1..n, 0 outside ``mask``."""
    lab, n = ndimage.label(mask)
    if not periodic_x or n == 0:
        return lab, n
    parent = np.arange(n + 1)

    def root(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a
    faces = np.stack([lab[:, 0], lab[:, -1]], axis=1)
    for a, b in np.unique(faces[(faces > 0).all(axis=1)], axis=0):
        ra, rb = root(a), root(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    roots = np.array([root(a) for a in range(n + 1)])
    if (roots == np.arange(n + 1)).all():
        return lab, n                # nothing joined
    uniq, dense = np.unique(roots, return_inverse=True)   # 0 stays 0 (it is its own root)
    return dense.reshape(-1)[lab], len(uniq) - 1


def _drop_slivers(walls, comp, n: int, min_pixels: int) -> tuple:
    """Components smaller than a curve's drawn width are not areas a reader can see:
    they become part of the curves (and take their neighbours' shading)."""
    sizes = np.bincount(comp.ravel(), minlength=n + 1)
    small = np.flatnonzero(sizes < min_pixels)
    small = small[small > 0]
    if not len(small):
        return walls, comp, n
    walls = walls | np.isin(comp, small)
    keep = np.ones(n + 1, dtype=bool)
    keep[small] = False
    keep[0] = True
    renumber = np.cumsum(keep) - 1
    renumber[~keep] = 0
    return walls, renumber[comp], int(keep.sum() - 1)


def _fill_component(image, mask, group: list, index: dict, box: Box) -> None:
    kinds = {s.kind for s in group}
    if len(kinds) == 1:
        image[mask] = index[group[0].kind]
        return
    # A missing curve: split the component between its points by geodesic nearness
    # (growing inside the component, so no type reaches around a curve's end), on a
    # raster four times coarser (the growth takes one pass per pixel of distance)
    f = 4
    coarse = mask[::f, ::f]
    lab = np.zeros(coarse.shape, dtype=int)
    for s in group:
        j, i = _pixel(box, image.shape, s.x, s.y)
        lab[j // f, i // f] = index[s.kind] + 1
    lab[~coarse] = 0
    cross = ndimage.generate_binary_structure(2, 1)
    wrap = "wrap" if box.periodic_x else "constant"
    while True:
        pad = np.pad(np.pad(lab, ((1, 1), (0, 0))), ((0, 0), (1, 1)), mode=wrap)
        grown = ndimage.grey_dilation(pad, footprint=cross)[1:-1, 1:-1]
        new = coarse & (lab == 0) & (grown > 0)
        if not new.any():
            break
        lab[new] = grown[new]
    fine = np.repeat(np.repeat(lab, f, axis=0), f, axis=1)[: mask.shape[0], : mask.shape[1]]
    fine = np.where(mask, fine, 0)
    gaps = mask & (fine == 0)                  # fine pixels whose coarse cell was not inside
    if gaps.any() and (fine > 0).any():
        _, (jj, ii) = ndimage.distance_transform_edt(fine == 0, return_indices=True)
        fine[gaps] = fine[jj[gaps], ii[gaps]]
    image[mask] = fine[mask] - 1


def _fill_walls(image, walls) -> None:
    """The drawn curves' pixels take the type of the nearest shaded pixel, so the
    shading meets the curve's centre line instead of stopping short of it (and a
    wedge where two curves' widths merge is shaded too)."""
    unset = image < 0
    if not unset.any() or unset.all():
        return
    jj, ii = ndimage.distance_transform_edt(unset, return_distances=False, return_indices=True)
    image[walls] = image[jj[walls], ii[walls]]
