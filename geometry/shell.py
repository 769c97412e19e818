"""The paper's shell: offsets of the model surface M by signed-distance level sets.

M' = M offset outward by the cell depth (the cells lie between M and M'); the printed wall spans
from M offset inward by the screen to M' offset outward by the screen, and the inside is hollow.
Offsets come from one signed-distance grid and manifold3d's level set, so they stay valid in
concave and high-curvature regions where moving vertices along normals self-intersects.
"""

import array
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .meshes import _require_manifold, to_trimesh
from .sdf import SignedDistance


#: Surface points measured for the deviation and screen figures (a fixed random subset).
SAMPLES = 40000


@dataclass
class Shell:
    wall: object            # manifold3d.Manifold: the printed wall, from M - screen to M' + screen
    outer: object           # manifold3d.Manifold: M', M offset by the cell depth
    deviation: dict         # {"wall", "outer"}: |distance - requested| over surface samples, mm;
                            # "screens": {"outer", "inner"}: the thinnest screen found, mm
    grid: float             # grid spacing, mm


class _Grid:
    """Signed distance on manifold's body-centred cubic sampling of a box (doubled indices)."""

    def __init__(self, sd, lo, counts, h, band, inner_band=None):
        self.lo = np.asarray(lo, dtype=np.float64)
        self.h = float(h)
        self.counts = np.asarray(counts)
        self.size = 2 * self.counts + 3           # doubled index -1 .. 2n+1, stored shifted by +1
        values = np.full(tuple(self.size), np.nan, dtype=np.float32)
        for parity in (0, 1):
            # parity 0: corners i = 0..n (doubled 2i); parity 1: centres i = -1..n (doubled 2i+1)
            axes = [np.arange(0, 2 * n + 1, 2) if parity == 0 else np.arange(-1, 2 * n + 2, 2) for n in self.counts]
            shape = tuple(len(a) for a in axes)
            coords = [self.lo[k] + axes[k] * self.h / 2.0 for k in range(3)]
            pts = np.stack(np.meshgrid(*coords, indexing="ij"), axis=-1).reshape(-1, 3)
            vals = _band_sdf(sd, pts, shape, band, inner_band)
            ix = np.ix_(axes[0] + 1, axes[1] + 1, axes[2] + 1)
            values[ix] = vals.reshape(shape)
        values[np.isnan(values)] = -band  # never sampled by manifold
        self.values = values

    def function(self, values):
        """A scalar callback for manifold's level set that looks `values` (shaped like
        self.values) up at (x, y, z): manifold only asks at its own grid points."""
        flat = array.array("f", np.ascontiguousarray(values, dtype=np.float32).ravel().tobytes())
        sy, sz = int(self.size[1]), int(self.size[2])
        syz = sy * sz
        s = 2.0 / self.h
        # +1 shifts doubled index -1 to 0; +0.5 rounds (every coordinate is within 1e-9 of a node)
        ox, oy, oz = (float(v) * s - 1.5 for v in self.lo)

        def f(x, y, z):
            return flat[int(x * s - ox) * syz + int(y * s - oy) * sz + int(z * s - oz)]

        return f

    def bounds(self, box=None):
        """The level set's box: the whole grid, or the grid nodes covering `box` ((2, 3) mm) plus
        two nodes (a smaller box means fewer calls of the Python callback)."""
        lo_i, hi_i = np.zeros(3, dtype=int), self.counts.copy()
        if box is not None:
            lo_i = np.clip(np.floor((np.asarray(box[0]) - self.lo) / self.h).astype(int) - 2, 0, self.counts)
            hi_i = np.clip(np.ceil((np.asarray(box[1]) - self.lo) / self.h).astype(int) + 2, 0, self.counts)
        lo = self.lo + lo_i * self.h
        hi = lo + (hi_i - lo_i + 1e-6) * self.h  # manifold: spacing = extent / floor(extent / edge)
        return [*lo, *hi]


def _band_sdf(sd, pts, shape, band, inner_band=None):
    """Signed distance within `band` of the surface outside and `inner_band` inside (default: the
    same); elsewhere only the sign, as +-band.

    Which points are near comes from a Euclidean distance transform of the grid nodes that hold
    surface samples (cheap, within a node of the truth). The points beyond the narrower band form
    connected regions that lie wholly inside or outside the model (the band separates them); one
    exact query per region gives its sign, and only outside regions get exact distances out to
    `band` (the offsets inside the model go no deeper than `inner_band`).
    """
    inner_band = band if inner_band is None else min(inner_band, band)
    origin = pts[0]
    h = float(np.max(np.abs(pts[1] - pts[0])))  # the last axis varies fastest: its step is the spacing
    marks = np.zeros(shape, dtype=bool)
    idx = np.round((sd.tree.data - origin) / h).astype(np.int64)
    ok = np.all((idx >= 0) & (idx < np.array(shape)), axis=1)
    marks[tuple(idx[ok].T)] = True
    approx = (ndimage.distance_transform_edt(~marks) * h).ravel()
    core = approx <= inner_band + 1.5 * h
    out = np.empty(len(pts), dtype=np.float64)
    out[core] = sd(pts[core])
    labels, count = ndimage.label(~core.reshape(shape))
    if count:
        flat = labels.ravel()
        first = np.full(count + 1, -1, dtype=np.int64)
        order = np.nonzero(flat)[0]
        first[flat[order[::-1]]] = order[::-1]  # first index of each label
        signs = np.sign(sd(pts[first[1:]], k=16))
        rest = ~core
        point_sign = signs[flat[rest] - 1]
        out[rest] = point_sign * band
        exact = np.nonzero(rest)[0][(point_sign < 0) & (approx[rest] <= band + 1.5 * h)]
        if len(exact):
            out[exact] = sd(pts[exact])
    return out


def make_shell(mesh, depth, screen, grid=1.0, tolerance=-1, snap=True, surface=None):
    """Build the shell of a closed mesh (trimesh.Trimesh, mm).

    Parameters
    ----------
    depth : float
      Cell depth H_cell, mm: M' = M offset outward by `depth`.
    screen : float
      Screen thickness H_os, mm, on both sides of the cells.
    grid : float
      Spacing of the signed-distance grid, mm: the offsets' resolution (how fine a detail they
      follow); time and triangle count grow as it shrinks.
    snap : bool
      Move the offsets' vertices onto the exact offset surfaces.
    surface : sdf.SignedDistance of `mesh`, if the caller has one (it is built otherwise).
    """
    m3 = _require_manifold()
    sd = surface or SignedDistance(mesh)
    pad = depth + screen + 2 * grid
    lo = mesh.bounds[0] - pad
    counts = np.ceil((mesh.bounds[1] + pad - lo) / grid).astype(int)
    g = _Grid(sd, lo, counts, grid, band=depth + screen + 2 * grid, inner_band=screen + 2 * grid)
    v = g.values
    # three offsets, each cleaned of spurious voids and crumbs (a model whose surface passes through
    # itself, a horn buried in a head, has inner walls that flip the distance's sign near them), then
    # each vertex moved onto the exact offset surface: the level set alone is off by up to a third
    # of the grid in creases, which would thin the screens there
    def offset(level):
        # an offset reaches at most |level| beyond the model's box (inward ones stay inside it)
        box = mesh.bounds + np.array([[-1.0], [1.0]]) * max(-level, 0.0)
        solid = _clean(m3.Manifold.level_set(g.function(v - level), g.bounds(box), grid, 0.0, tolerance))
        return solid.warp_batch(lambda x: sd.project(x, level)) if snap else solid

    outer = offset(-depth)
    outer_screen = offset(-(depth + screen))
    inner = offset(screen)
    wall = outer_screen - inner
    for name, solid in (("outer offset", outer), ("wall", wall)):
        if solid.status() != m3.Error.NoError or solid.is_empty():
            raise ValueError("the %s did not come out as a closed solid (%s)" % (name, solid.status().name))
    dev = {"outer": _deviation(sd, outer, [-depth]), "wall": _deviation(sd, wall, [-(depth + screen), screen])}
    # the screens as printed: outer screen surface to M' (over the cells), inner surface to M
    outer_sd = SignedDistance(to_trimesh(outer))
    # (nanmin: degenerate faces of a broken model give NaN normals, not distances)
    dev["screens"] = {"outer": float(np.nanmin(np.abs(outer_sd(_samples(outer_screen))))),
                      "inner": float(np.nanmin(np.abs(sd(_samples(inner)))))}
    return Shell(wall=wall, outer=outer, deviation=dev, grid=grid)


def _clean(solid, crumb=0.01):
    """Keep the solid parts of `solid` (volume above `crumb` of the largest); drop voids."""
    m3 = _require_manifold()
    parts = [p for p in solid.decompose() if p.volume() > 0]
    if not parts:
        return solid
    largest = max(p.volume() for p in parts)
    keep = [p for p in parts if p.volume() >= crumb * largest]
    return m3.Manifold.batch_boolean(keep, m3.OpType.Add) if len(keep) > 1 else keep[0]


def _samples(solid, count=SAMPLES):
    """Up to `count` points of the solid's surface, mm: vertices and triangle centroids (where a
    flat face cuts the corner of a curved offset), a fixed random subset of them."""
    mesh = solid.to_mesh()
    verts = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    tris = np.asarray(mesh.tri_verts, dtype=np.int64)
    pts = np.vstack([verts, verts[tris].mean(axis=1)])
    if len(pts) > count:
        pts = pts[np.random.default_rng(0).choice(len(pts), count, replace=False)]
    return pts


def _deviation(sd, solid, levels):
    """Worst, 99th percentile and mean |distance - nearest requested level| over `_samples`."""
    d = sd(_samples(solid))
    err = np.min(np.abs(d[:, None] - np.asarray(levels)[None, :]), axis=1)
    return {"max": float(err.max()), "p99": float(np.quantile(err, 0.99)), "mean": float(err.mean())}


def as_trimesh(solid):
    return to_trimesh(solid)
