"""Where and how much to inject into one cell, for the layers a slicer really printed.

The paper's rule: from the top down, the highest layer whose opening (the cell's cross-section in
that layer) has a largest inscribed circle wider than the needle's outer diameter; give up once
less than `min_fill` of the cell's volume lies below. The point is the circle's centre at the
layer top; the volume is the cell's volume below the layer top.

The opening of a layer is taken at the layer's slicing plane (its middle), which is where Cura
cut the outline it printed. `injection_window` lists every layer below the paper's that would do
as well (the opening still wide enough, enough volume below), for plans with fewer stops.

The answers are those of looking at every layer (tests/test_injection.py), at a fraction of the
cost: the volume below comes from the cell's triangles in closed form (`Surfaces`, many cells and
heights in one pass), and cheap upper bounds on an opening (its widths, its area, its convex hull)
rule out most sections before a circle is searched in one.
"""

from dataclasses import dataclass

import numpy as np
from shapely.ops import polylabel

from .meshes import cut_points, section_polygons, split_corners

#: Tolerance of the inscribed-circle search, mm.
CIRCLE_TOLERANCE = 0.01


@dataclass(frozen=True)
class Injection:
    layer: int          # index into the `layers` sequence given to `find_injection`
    x: float            # mm, print frame
    y: float
    z: float            # layer top, mm
    volume: float       # µl (= mm³) below the layer top
    opening: float      # diameter of the largest inscribed circle, mm
    fill: float         # volume / cell volume


@dataclass(frozen=True)
class NotInjectable:
    reason: str


def printed_layers(z0, z1, layer_height):
    """(n, 2) float: (top, thickness) mm of the layers a slicer prints from `z0` up past `z1`."""
    tops = z0 + np.arange(1, int((z1 - z0) / layer_height) + 2) * layer_height
    return np.column_stack([tops, np.full(len(tops), layer_height)])


def injectable(cell, layers, needle_od, min_fill=0.8):
    """True if `find_injection` finds a layer for `cell`, else the reason (str) it does not."""
    found = find_injection(cell, layers, needle_od, min_fill)
    return True if isinstance(found, Injection) else found.reason


def find_injection(cell, layers, needle_od, min_fill=0.8):
    """Plan one cell.

    Parameters
    ----------
    cell : manifold3d.Manifold
      The cell cavity in the print frame, mm.
    layers : (n, 2) float
      Layer tops and thicknesses in mm, in print order (ascending tops).
    needle_od : float
      Needle outer diameter, mm.
    min_fill : float
      Least share of the cell's volume that must lie below the opening.

    Returns
    -------
    Injection or NotInjectable
    """
    return find_injections([cell], layers, needle_od, min_fill)[0]


def find_injections(cells, layers, needle_od, min_fill=0.8):
    """`find_injection` for each of `cells` ([manifold3d.Manifold]): [Injection or NotInjectable].

    The search goes top down to the first opening wider than the needle. Every cell's first
    `SEARCH_RUN` layers are bounded together (`Surfaces`: one pass over all their triangles), the
    sections whose bound could hold the needle are searched for a circle, and the volume below
    (which only shrinks going down) is taken at each opening found, for all cells at once. A cell
    found deeper, or lacking the volume there, goes on alone (`_search_on`).
    """
    layers = np.asarray(layers, dtype=np.float64).reshape(-1, 2)
    mids = layers[:, 0] - layers[:, 1] / 2.0
    results = [None] * len(cells)
    searched = []  # (index, cell, total, top, order)
    for n, cell in enumerate(cells):
        total = cell.volume()
        if total <= 0:
            results[n] = NotInjectable("the cell has no volume")
            continue
        bbox = cell.bounding_box()
        candidates = np.nonzero((mids > bbox[2]) & (mids < bbox[5]))[0]
        if len(candidates) == 0:
            results[n] = NotInjectable("no printed layer cuts the cell (%.2f..%.2f mm)" % (bbox[2], bbox[5]))
            continue
        searched.append((n, cell, total, bbox[5], candidates[np.argsort(-layers[candidates, 0], kind="stable")]))
    for start in range(0, len(searched), BATCH_CELLS):
        batch = searched[start:start + BATCH_CELLS]
        surfaces = Surfaces([b[1] for b in batch], [b[3] for b in batch], [b[2] for b in batch])
        first = np.full((len(batch), SEARCH_RUN), np.nan)
        for row, (_, _, _, _, order) in enumerate(batch):
            first[row, :min(len(order), SEARCH_RUN)] = mids[order[:SEARCH_RUN]]
        bounds = surfaces.opening_bound(first, needle_od)
        found = []  # (row, layer index, centre, diameter)
        for row, (n, cell, total, _, order) in enumerate(batch):
            for k in np.nonzero(bounds[row] > needle_od)[0]:
                centre, diameter = _inscribed(section_polygons(cell, mids[order[k]]), needle_od)
                if diameter > needle_od:
                    found.append((row, order[k], centre, diameter))
                    break
            else:
                results[n] = _search_on(cell, total, surfaces.one(row), layers, order, SEARCH_RUN, needle_od,
                                        min_fill)
        if not found:
            continue
        tops = np.full((len(batch), 1), np.nan)
        for row, i, _, _ in found:
            tops[row, 0] = layers[i, 0]
        volumes = surfaces.below(tops)[:, 0]
        for row, i, centre, diameter in found:
            n, cell, total, _, order = batch[row]
            volume = float(volumes[row])
            if volume < min_fill * total:
                results[n] = _not_injectable(cell, total, surfaces.one(row), layers, order, needle_od, min_fill)
            else:
                results[n] = _injection(layers, i, centre, diameter, volume, total)
    return results


#: Layers whose opening bounds are taken at once in the search down a cell.
SEARCH_RUN = 24
#: Cells bounded together (their triangles times SEARCH_RUN planes are in memory at once).
BATCH_CELLS = 50


def _search_on(cell, total, surface, layers, order, run, needle_od, min_fill):
    """`find_injection` for a cell whose first `run` layers of `order` (top down) have no opening
    wide enough: the next runs, each ended by a look at the volume below to stop early."""
    mids = layers[:, 0] - layers[:, 1] / 2.0
    threshold = min_fill * total
    while run < len(order) and surface.below(layers[order[run - 1], 0]) >= threshold:
        ks = np.arange(run, min(run + SEARCH_RUN, len(order)))
        for k in ks[surface.opening_bound(mids[order[ks]], needle_od) > needle_od]:
            centre, diameter = _inscribed(section_polygons(cell, mids[order[k]]), needle_od)
            if diameter > needle_od:
                i = order[k]
                volume = surface.below(layers[i, 0])
                if volume < threshold:
                    break
                return _injection(layers, i, centre, diameter, volume, total)
        else:
            run += SEARCH_RUN
            continue
        break
    return _not_injectable(cell, total, surface, layers, order, needle_od, min_fill)


def _injection(layers, i, centre, diameter, volume, total):
    """The Injection after layer `i` of `layers` at the opening (centre, diameter) with `volume`
    of the cell's `total` below."""
    return Injection(layer=int(i), x=centre[0], y=centre[1], z=float(layers[i, 0]), volume=volume, opening=diameter,
                     fill=volume / total)


def _not_injectable(cell, total, surface, layers, order, needle_od, min_fill):
    """The reason for a cell without an opening wider than the needle while `min_fill` of it lies
    below: the widest opening over the layers with enough below (the first `enough` of `order`),
    sections taken by falling bound until no bound beats the widest."""
    mids = layers[:, 0] - layers[:, 1] / 2.0
    volume = surface.below(layers[order, 0])
    ok = volume >= min_fill * total
    enough = len(order) if ok.all() else int(np.argmin(ok))
    bound = surface.opening_bound(mids[order[:enough]])
    widest = 0.0
    for k in np.argsort(-bound, kind="stable"):
        if bound[k] <= widest:
            break
        widest = max(widest, _inscribed(section_polygons(cell, mids[order[k]]), widest)[1])
    return NotInjectable("no opening is wider than the needle (%.2f mm) while %d %% of the cell lies below; "
                         "the widest is %.2f mm" % (needle_od, round(min_fill * 100), widest))


def injection_window(cell, layers, needle_od, min_fill=0.8, highest=None):
    """Every layer `cell` can be injected after, from the paper's (highest) down: [Injection], the
    contiguous run of layers below the paper's whose opening stays wider than the needle while at
    least `min_fill` of the volume lies below. NotInjectable when the paper's rule finds none.

    `highest`: `find_injection`'s answer for these arguments, if the caller has it.
    """
    return injection_windows([cell], layers, needle_od, min_fill, None if highest is None else [highest])[0]


def injection_windows(cells, layers, needle_od, min_fill=0.8, highest=None):
    """`injection_window` for each of `cells`: [[Injection] or NotInjectable]; the volumes and
    opening bounds of all their windows' layers are taken in one pass per `BATCH_CELLS` cells.

    `highest`: `find_injections`' answers for these arguments, if the caller has them.
    """
    layers = np.asarray(layers, dtype=np.float64).reshape(-1, 2)
    mids = layers[:, 0] - layers[:, 1] / 2.0
    found = highest if highest is not None else find_injections(cells, layers, needle_od, min_fill)
    windows = [f if not isinstance(f, Injection) else [f] for f in found]
    # the layers under each paper's layer, going down (layers are in print order), above the cell's bottom
    open_ = []
    for n, (cell, f) in enumerate(zip(cells, found)):
        if isinstance(f, Injection):
            below = np.arange(f.layer - 1, -1, -1)
            low = np.nonzero(mids[below] <= cell.bounding_box()[2])[0]
            below = below[:low[0]] if len(low) else below
            if len(below):
                open_.append((n, cell, cell.volume(), below))
    for start in range(0, len(open_), BATCH_CELLS):
        batch = open_[start:start + BATCH_CELLS]
        tops = np.full((len(batch), max(len(b[3]) for b in batch)), np.nan)
        heights = tops.copy()
        for row, (_, _, _, below) in enumerate(batch):
            tops[row, :len(below)], heights[row, :len(below)] = layers[below, 0], mids[below]
        surfaces = Surfaces([b[1] for b in batch], [b[1].bounding_box()[5] for b in batch], [b[2] for b in batch])
        volumes, bounds = surfaces.below(tops), surfaces.opening_bound(heights, needle_od)
        for row, (n, cell, total, below) in enumerate(batch):
            for k, i in enumerate(below):
                if bounds[row, k] <= needle_od or volumes[row, k] < min_fill * total:
                    break
                centre, diameter = _inscribed(section_polygons(cell, mids[i]), needle_od)
                if diameter <= needle_od:
                    break
                windows[n].append(_injection(layers, i, centre, diameter, float(volumes[row, k]), total))
    return windows


#: Directions (radians) of the widths that bound an opening: no circle inside a section is wider
#: than the section's extent along any direction.
_WIDTH_ANGLES = np.linspace(0.0, np.pi, 12, endpoint=False)
#: Bounds are widened by this (mm) so that rounding never skips an opening the search would take.
_BOUND_SLACK = 1e-6


class Surfaces:
    """Closed cells' triangles, for quantities at many heights at once: the exact volume below a
    plane and an upper bound on the widest circle inside a cross-section.

    The volume below z = t is the divergence theorem for the field (0, 0, z - t), which vanishes on
    the cut: the sum over the triangles' parts below the plane of (signed area in XY) x (centroid
    z - t). A section's bound is the least of its widths over `_WIDTH_ANGLES` and the diameter of
    the circle of its area.

    `solids`: [manifold3d.Manifold]; `tops` and `totals`: their tops (mm) and volumes (mm³), all of
    a solid being below at and above its top. Heights are given per solid: (solids, k) arrays,
    NaN where a solid has fewer.
    """

    def __init__(self, solids, tops, totals):
        tris = []
        for solid in solids:
            mesh = solid.to_mesh64()
            verts = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
            tris.append(verts[np.asarray(mesh.tri_verts, dtype=np.int64)])
        self.tri = np.concatenate(tris) if tris else np.zeros((0, 3, 3))      # (F, 3, 3)
        self.owner = np.repeat(np.arange(len(tris)), [len(t) for t in tris])  # (F,) solid of each
        a, b, c = self.tri[:, 0], self.tri[:, 1], self.tri[:, 2]
        self.area = 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
        self.zbar = self.tri[:, :, 2].mean(axis=1)
        self.moment = self.area * self.zbar
        self.top = np.asarray(tops, dtype=np.float64)
        self.total = np.asarray(totals, dtype=np.float64)

    def one(self, row):
        """The same quantities for solid `row` alone, at heights (k,)."""
        return _One(self, row)

    def _cut(self, planes):
        """Where the planes z = planes (solids, k) cut their solid's triangles: (flat index
        (m,) = column x solids + solid, ascending; the plane's height (m,); the cut's ends on the edges a-b and a-c, a the
        corner alone on its side, (m, 3) each; a below the plane (m,) bool; the triangle's XY area
        x (centroid z - plane) (m,)), and the whole triangles below each plane: (sum of signed XY
        area, of area x centroid z), (solids, k) each."""
        planes = np.asarray(planes, dtype=np.float64)
        solids, k = planes.shape
        under = self.tri[:, :, 2][:, :, None] <= planes[self.owner][:, None, :]  # (F, 3, k); NaN: never
        count = under.sum(axis=1, dtype=np.int8)                                   # (F, k)
        col, f = np.nonzero(((count == 1) | (count == 2)).T)
        t = planes[self.owner[f], col]
        a, b, c, a_under = split_corners(self.tri[f], under[f, :, col])
        pab, pac = cut_points(a, b, c, t)
        fcol, ff = np.nonzero((count == 3).T)
        key = fcol * solids + self.owner[ff]
        whole = [np.bincount(key, weights=w[ff], minlength=solids * k).reshape(k, solids).T
                 for w in (self.area, self.moment)]
        return col * solids + self.owner[f], t, a, pab, pac, a_under, self.area[f] * (self.zbar[f] - t), whole

    def below(self, tops):
        """(solids, k) float: mm³ of each solid below its heights `tops` (solids, k) mm."""
        tops = np.asarray(tops, dtype=np.float64)
        solids, k = tops.shape
        flat, t, a, pab, pac, a_under, triangle, (area, moment) = self._cut(tops)
        # the corner triangle (a, pab, pac) keeps the triangle's orientation; with a above the
        # plane the part below is the whole triangle less it
        corner_area = 0.5 * ((pab[:, 0] - a[:, 0]) * (pac[:, 1] - a[:, 1]) - (pab[:, 1] - a[:, 1]) * (pac[:, 0] - a[:, 0]))
        corner = corner_area * ((a[:, 2] + pab[:, 2] + pac[:, 2]) / 3.0 - t)
        part = np.where(a_under, corner, triangle - corner)
        cut = np.bincount(flat, weights=part, minlength=solids * k).reshape(k, solids).T
        volume = moment - area * tops + cut
        return np.where(tops < self.top[:, None], volume, self.total[:, None])

    def opening_bound(self, heights, floor=0.0):
        """(solids, k) float: an upper bound (mm) on the diameter of any circle inside each
        solid's section at its heights `heights` (solids, k) mm. Where the circle of the section's
        area is no wider than `floor` (mm), that is the bound (the widths are not taken)."""
        heights = np.asarray(heights, dtype=np.float64)
        solids, k = heights.shape
        flat, _, _, pab, pac, a_under, _, _ = self._cut(heights)
        out = np.zeros(solids * k)
        if len(flat):
            # a section's rim runs pac -> pab where the corner is below (the cap over the part
            # below faces up), pab -> pac where it is above; rims are closed, so their starts are
            # all their points
            start = np.where(a_under[:, None], pac[:, :2], pab[:, :2])
            end = np.where(a_under[:, None], pab[:, :2], pac[:, :2])
            area = 0.5 * np.bincount(flat, weights=start[:, 0] * end[:, 1] - end[:, 0] * start[:, 1],
                                     minlength=solids * k)
            out = 2.0 * np.sqrt(np.maximum(area, 0.0) / np.pi)
            wide = out[flat] > floor
            flat, start = flat[wide], start[wide]
            if len(flat):
                first = np.r_[0, np.nonzero(np.diff(flat))[0] + 1]
                width = np.full(len(first), np.inf)
                for angle in _WIDTH_ANGLES:  # a loop of vector operations: no temporary (m, directions)
                    proj = start[:, 0] * np.cos(angle) + start[:, 1] * np.sin(angle)
                    np.minimum(width, np.maximum.reduceat(proj, first) - np.minimum.reduceat(proj, first), out=width)
                at = flat[first]
                out[at] = np.minimum(out[at], width)
        return out.reshape(k, solids).T + _BOUND_SLACK


class _One:
    """`Surfaces` for one of its solids, at heights (k,)."""

    def __init__(self, surfaces, row):
        keep = surfaces.owner == row
        self._s = Surfaces.__new__(Surfaces)
        for name in ("tri", "area", "zbar", "moment"):
            setattr(self._s, name, getattr(surfaces, name)[keep])
        self._s.owner = np.zeros(int(keep.sum()), dtype=np.int64)
        self._s.top, self._s.total = surfaces.top[row:row + 1], surfaces.total[row:row + 1]

    def below(self, tops):
        """mm³ below the height(s) `tops` mm: a float for a float, (k,) for (k,)."""
        out = self._s.below(np.atleast_1d(np.asarray(tops, dtype=np.float64))[None, :])[0]
        return float(out[0]) if np.ndim(tops) == 0 else out

    def opening_bound(self, heights, floor=0.0):
        return self._s.opening_bound(np.asarray(heights, dtype=np.float64)[None, :], floor)[0]


def _inscribed(area, beat=None):
    """Centre (x, y) and diameter of the largest circle inside the shapely `area`.

    With `beat` (mm), parts whose convex hull holds no circle wider than `beat` are not searched
    (a convex region of area A and perimeter P holds none wider than 4 A / P, and the hull holds
    the part's): ((0, 0), 0) when no part is left."""
    if area.is_empty:
        return (0.0, 0.0), 0.0
    best = ((0.0, 0.0), 0.0)
    for poly in getattr(area, "geoms", [area]):
        if poly.is_empty or poly.area <= 0:
            continue
        if beat is not None:
            hull = poly.convex_hull
            if 4.0 * hull.area <= (beat - _BOUND_SLACK) * hull.length:
                continue
        centre, radius = inscribed_circle(poly, CIRCLE_TOLERANCE)
        if 2.0 * radius > best[1]:
            best = (centre, 2.0 * radius)
    return best


def inscribed_circle(poly, tolerance):
    """Centre (x, y) and radius (mm) of the largest circle inside the shapely Polygon `poly`,
    within `tolerance` (mm).

    shapely.ops.polylabel is GEOS' maximum inscribed circle from shapely 2.1 on and its own
    search before; shapely.maximum_inscribed_circle only exists from 2.1, which needs Python 3.10
    (OctoPi 1.0 has 3.9)."""
    centre = polylabel(poly, tolerance)
    return (centre.x, centre.y), poly.boundary.distance(centre)
