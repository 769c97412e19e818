"""The geometry of a magnet's reach: how far a print comes towards a viewer looking along a
direction (a height field for "down"), where a ray leaves it, and each cell's outer surface point
and axis. The drawing (`octoprint_magnetophoretic.engine.draw`) plans with these.

Units: mm; positions in the frame of the triangles given (the print's or the design's).
"""

import math
from dataclasses import dataclass

import numpy as np

from . import picture

#: The extent fields' grid, mm per cell.
GRID = 0.5


@dataclass
class Field2D:
    """The print's extent along one direction: for each (u, v) grid cell the largest `value` of the
    print's surface there (for "down": its height), -inf where there is none. Conservative: each
    (small) triangle's highest value over every grid cell its footprint touches."""

    lo: np.ndarray      # (2,) u, v of grid cell (0, 0)'s corner
    values: np.ndarray  # (nu, nv) float

    def max_near(self, uv, radius):
        """The largest value within `radius` of (u, v) (a square window), -inf for none."""
        i0, j0 = np.floor((np.asarray(uv) - radius - self.lo) / GRID).astype(int)
        i1, j1 = np.floor((np.asarray(uv) + radius - self.lo) / GRID).astype(int)
        nu, nv = self.values.shape
        i0, j0, i1, j1 = max(i0, 0), max(j0, 0), min(i1, nu - 1), min(j1, nv - 1)
        if i0 > i1 or j0 > j1:
            return -math.inf
        return float(self.values[i0:i1 + 1, j0:j1 + 1].max())


def extent_field(triangles, direction):
    """Field2D of (m, 3, 3) print-frame triangles seen along `direction` (value: -p·d, how far the
    print comes towards a viewer looking that way; for "down" its height). Each triangle is
    sampled at the grid points inside it and along its edges (walls seen edge-on), then every
    grid cell takes the largest value of its neighbours too, so the field errs on the high side."""
    from scipy.ndimage import maximum_filter

    d, u, v = picture.view_axes(direction)
    tri = np.asarray(triangles, dtype=float).reshape(-1, 3, 3)
    uv = np.stack([tri @ u, tri @ v], axis=-1)                # (m, 3, 2)
    w = tri @ -d                                              # (m, 3)
    lo = uv.reshape(-1, 2).min(axis=0) - 2 * GRID
    hi = uv.reshape(-1, 2).max(axis=0) + 2 * GRID
    shape = tuple(np.ceil((hi - lo) / GRID).astype(int) + 1)
    grid = np.full(shape, -np.inf)
    # edges: points every half grid cell, each the value interpolated along the edge
    for a, b in ((0, 1), (1, 2), (2, 0)):
        length = np.linalg.norm(uv[:, b] - uv[:, a], axis=1)
        n = np.maximum(1, np.ceil(length / (GRID / 2)).astype(int))
        idx = np.repeat(np.arange(len(tri)), n + 1)
        t = (np.arange(len(idx)) - np.repeat(np.cumsum(n + 1) - (n + 1), n + 1)) / np.repeat(n, n + 1)
        p = uv[idx, a] + (uv[idx, b] - uv[idx, a]) * t[:, None]
        val = w[idx, a] + (w[idx, b] - w[idx, a]) * t
        ij = np.floor((p - lo) / GRID).astype(int)
        np.maximum.at(grid, (ij[:, 0], ij[:, 1]), val)
    # insides: the grid points in each triangle's box, barycentric
    i0 = np.floor((uv.min(axis=1) - lo) / GRID).astype(int)
    i1 = np.floor((uv.max(axis=1) - lo) / GRID).astype(int)
    counts = (i1[:, 0] - i0[:, 0] + 1) * (i1[:, 1] - i0[:, 1] + 1)
    for chunk in np.array_split(np.arange(len(tri)), max(1, int(counts.sum() // 2_000_000) + 1)):
        c = counts[chunk]
        idx = np.repeat(chunk, c)
        k = np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c)
        width = (i1[idx, 1] - i0[idx, 1] + 1)
        gi, gj = i0[idx, 0] + k // width, i0[idx, 1] + k % width
        pu, pv = lo[0] + (gi + 0.5) * GRID, lo[1] + (gj + 0.5) * GRID
        (x0, y0), (x1, y1), (x2, y2) = (uv[idx, 0].T, uv[idx, 1].T, uv[idx, 2].T)
        den = (y1 - y2) * (x0 - x2) + (x2 - x1) * (y0 - y2)
        safe = np.where(np.abs(den) > 1e-12, den, 1.0)
        l0 = ((y1 - y2) * (pu - x2) + (x2 - x1) * (pv - y2)) / safe
        l1 = ((y2 - y0) * (pu - x2) + (x0 - x2) * (pv - y2)) / safe
        l2 = 1.0 - l0 - l1
        inside = (np.abs(den) > 1e-12) & (l0 >= -1e-9) & (l1 >= -1e-9) & (l2 >= -1e-9)
        val = l0 * w[idx, 0] + l1 * w[idx, 1] + l2 * w[idx, 2]
        np.maximum.at(grid, (gi[inside], gj[inside]), val[inside])
    return Field2D(lo, maximum_filter(grid, size=3, mode="constant", cval=-np.inf))


def ray_distances(origin, direction, triangles):
    """(k,) sorted distances t > 0 at which the ray origin + t * direction crosses `triangles`
    ((m, 3, 3); Möller–Trumbore over all of them)."""
    v0, e1, e2 = triangles[:, 0], triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = origin - v0
    a = np.einsum("ij,ij->i", tv, p) * inv
    q = np.cross(tv, e1)
    b = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (a >= -1e-9) & (b >= -1e-9) & (a + b <= 1 + 1e-9) & (t > 1e-6)
    t = np.sort(t[hit])
    # a ray through an edge or a vertex meets each triangle there: one crossing
    return t[np.concatenate([[True], np.diff(t) > 1e-6])] if len(t) else t


def cell_axes(design):
    """(n, 3) unit outward axis of each cell (design.cells order); +Z for a cell without one."""
    axes = np.array([c["axis"] if c.get("axis") is not None else (0.0, 0.0, 1.0) for c in design.cells], dtype=float)
    return axes / np.maximum(np.linalg.norm(axes, axis=1), 1e-12)[:, None]


def surface_points(design, offset):
    """(n, 3) the outer surface point of each cell (design.cells order) in the print frame: where a
    ray from the cell's centre along its axis leaves the body (its second crossing: the cavity's
    ceiling, then the screen's outside); the centre pushed out by depth/2 + screen if it misses."""
    from scipy.spatial import cKDTree

    tri = np.asarray(design.body_triangles(), dtype=float).reshape(-1, 3, 3)
    centres = np.array([c["centre"] for c in design.cells], dtype=float)
    axes = cell_axes(design)
    p = design.parameters or {}
    depth, screen = float(p.get("depth", 3.0)), float(p.get("screen", 0.6))
    out = centres + axes * (depth / 2.0 + screen)
    reach = depth + 2 * screen + 2.0
    centroid = tri.mean(axis=1)
    size = np.linalg.norm(tri - centroid[:, None, :], axis=2).max(axis=1) if len(tri) else np.zeros(0)
    # small triangles found near each cell by their centres; the few large ones always tried
    small = size <= 2.0
    big = tri[~small]
    tri_small = tri[small]
    tree = cKDTree(centroid[small]) if small.any() else None
    for i in range(len(centres)):
        near = tri_small[tree.query_ball_point(centres[i], reach + 2.0)] if tree is not None else tri_small
        t = ray_distances(centres[i], axes[i], np.concatenate([near, big]) if len(big) else near)
        t = t[t < reach]
        if len(t) >= 2:
            out[i] = centres[i] + axes[i] * t[1]
    return out + np.asarray(offset, dtype=float)
