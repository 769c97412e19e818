"""Where the cells go: centres, normals and in-plane orientations over a model's surface, spread
evenly or grown as a lattice, limited to a region and finer inside another. Placement only: the
cells' solids are `design`'s business.
"""

from typing import NamedTuple

import numpy as np

from . import cells as cellgeom
from .sdf import SignedDistance


class Placed(NamedTuple):
    """One placed cell (a tuple, so `c, n, shape, size, u = placed` still reads it)."""

    centre: np.ndarray   # (3,) on the model's surface M, mm
    normal: np.ndarray   # (3,) unit, outwards
    shape: str           # cells.SHAPES
    size: float          # mm (diameter, side or width across corners)
    u: np.ndarray        # (3,) unit, normal to `normal`: the outline's x axis


LAYOUTS = ("spread", "grid")


class Group(NamedTuple):
    """The cells of one or more painted regions (the same settings): shape, size and gap (mm)."""

    regions: tuple       # the paint's region numbers (0: unpainted)
    shape: object        # cells.SHAPES or a cells.Outline
    size: float
    gap: float
    depth: float = None  # mm, at most the design's (None: the design's): the cell's bottom raised


def place_cells(mesh, shape, size, gap, region=None, fine=None, seed=0, depth=0.0, layout="spread", surface=None,
                painted=None):
    """Cell centres over the surface: [Placed], where `u` is the cell's in-plane orientation (the
    outline's x axis, a unit vector normal to `normal`).

    `region` and `fine` select part of the surface, each by a box {"box": [lo (3,), hi (3,)]} (mm)
    and/or a direction {"direction": (3,), "angle": degrees} that the surface must face. Cells lie
    only in `region` (default: everywhere); inside `fine` ({"size": mm, "shape": optional, plus a
    selection}) they take the finer size, and coarse cells keep clear of them.

    `layout` 'spread': an even, irregular spread (see `_spread`; with `depth` (mm) the cells' outer
    ends keep their distance too), each cell oriented by the world Z. 'grid': a lattice grown over
    the surface (see `lattice`) whose rows follow it, so squares form grids and hexagons tile.

    `surface` : sdf.SignedDistance of `mesh`, if the caller has one (it is built otherwise).

    `painted` : (paint.Painted, [Group]): painted regions, each group's cells of its own shape,
    size and gap, every cell wholly inside its group's regions (`paint.Painted.inside`); a region
    in no group gets none. Groups are placed finest first, and a later group's cells keep the
    larger of the two gaps from those already placed. (`fine` is not taken with it.)
    """
    if layout not in LAYOUTS:
        raise cellgeom.CellBoundsError("layout must be one of %s, not %r" % (", ".join(LAYOUTS), layout))
    surface = surface or SignedDistance(mesh)

    def cells_of(shp, sz, spec, offset, gp=gap, faces=None):
        if layout == "grid":
            from .lattice import grow

            c, n, u = grow(mesh, surface, shp, float(sz), gp, spec, seed + offset)
        else:
            c, n = _spread(mesh, surface, float(sz) + gp, seed + offset, depth=depth, faces=faces)
            u = np.array([_frame(x)[0] for x in n]).reshape(-1, 3)
        return c, n, u

    if painted is not None:
        return _painted(painted[0], painted[1], region, cells_of, mesh)
    coarse_c, coarse_n, coarse_u = cells_of(shape, size, region, 0)
    keep = _selects(region, coarse_c, coarse_n)
    out = []
    if fine:
        fshape = fine.get("shape", shape)
        fsize = float(fine["size"])
        both = None if layout != "grid" else _intersect(region, fine)
        fine_c, fine_n, fine_u = cells_of(fshape, fsize, both, 1)
        fkeep = _selects(region, fine_c, fine_n) & _selects(fine, fine_c, fine_n)
        fine_c, fine_n, fine_u = fine_c[fkeep], fine_n[fkeep], fine_u[fkeep]
        out += [Placed(c, n, fshape, fsize, u) for c, n, u in zip(fine_c, fine_n, fine_u)]
        keep &= ~_selects(fine, coarse_c, coarse_n)
        if len(fine_c):
            from scipy.spatial import cKDTree

            d, _ = cKDTree(fine_c).query(coarse_c, distance_upper_bound=(size + fsize) / 2.0 + gap)
            keep &= ~np.isfinite(d)
    out += [Placed(c, n, shape, float(size), u) for c, n, u in zip(coarse_c[keep], coarse_n[keep], coarse_u[keep])]
    return out


def radius(shape, size):
    """The radius (mm) of the circle about a cell's centre that holds its cross-section."""
    ring = np.asarray(cellgeom.outline(shape, float(size), (0.0, 0.0), segments=24).exterior.coords)
    return float(np.max(np.linalg.norm(ring, axis=1)))


def _painted(painted, groups, region, cells_of, mesh):
    """`place_cells` for painted regions (see there): [Placed]. Each group is spread over the
    triangles whose centre lies in its regions (an even spread of a small region costs little)."""
    from scipy.spatial import cKDTree

    out = []
    done_c, done_r, done_g = np.zeros((0, 3)), np.zeros(0), np.zeros(0)
    # one sampling of the painting for all (a finer one serves the coarser questions)
    spacing = min([0.5] + [g.size / 8.0 for g in groups])
    of_face = painted.region_at(mesh.triangles_center, spacing)
    for index, g in sorted(enumerate(groups), key=lambda ig: (ig[1].size, ig[0])):
        c, n, u = cells_of(g.shape, g.size, region, 2 + index, g.gap, np.isin(of_face, g.regions))
        if not len(c):
            continue
        r = radius(g.shape, g.size)
        keep = _selects(region, c, n) & painted.inside(c, n, g.regions, r, spacing=spacing)
        if len(done_c) and keep.any():
            tree = cKDTree(done_c)
            for i in np.nonzero(keep)[0]:
                near = tree.query_ball_point(c[i], r + done_r.max() + max(g.gap, done_g.max()))
                if near and np.any(np.linalg.norm(done_c[near] - c[i], axis=1)
                                   < r + done_r[near] + np.maximum(g.gap, done_g[near])):
                    keep[i] = False
        out += [Placed(ci, ni, g.shape, float(g.size), ui) for ci, ni, ui in zip(c[keep], n[keep], u[keep])]
        done_c = np.vstack([done_c, c[keep]])
        done_r = np.concatenate([done_r, np.full(int(keep.sum()), r)])
        done_g = np.concatenate([done_g, np.full(int(keep.sum()), float(g.gap))])
    return out


def _intersect(a, b):
    """A selection that holds where both `a` and `b` do (a spec for `lattice.grow`)."""
    return {"all": [x for x in (a, b) if x]}


def _selects(spec, points, normals):
    """Boolean mask of the points a region spec selects (all without a spec)."""
    mask = np.ones(len(points), dtype=bool)
    if not spec:
        return mask
    for part in spec.get("all", ()):
        mask &= _selects(part, points, normals)
    if spec.get("box") is not None:
        lo, hi = np.asarray(spec["box"], dtype=float).reshape(2, 3)
        mask &= np.all((points >= lo) & (points <= hi), axis=1)
    if spec.get("direction") is not None:
        d = np.asarray(spec["direction"], dtype=float)
        d = d / np.linalg.norm(d)
        mask &= normals @ d >= np.cos(np.radians(float(spec.get("angle", 60.0))))
    return mask


def _spread(mesh, surface, spacing, seed, iterations=16, depth=0.0, faces=None):
    """(n, 3) points about `spacing` apart over the surface (the `faces` asked, a boolean mask,
    if given), and the surface normals there.

    Poisson-disk selection from dense samples (`_poisson`), then rounds of repulsion between
    neighbours closer than `spacing`, each point put back on the surface at its closest point
    (an even spread close to the paper's isotropic remeshing). With `depth`, the cells' outer
    ends (`depth` out along the normals) must keep `spacing` apart too: in concave regions they
    converge, so cells there spread wider, and points that cannot are removed.
    """
    import trimesh
    from scipy.spatial import cKDTree

    weight = mesh.area_faces if faces is None else mesh.area_faces * faces
    if not weight.sum() > 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    dense, faces = trimesh.sample.sample_surface(mesh, int(weight.sum() / (spacing / 6.0) ** 2) + 1000, seed=seed,
                                                 face_weight=weight)
    chosen = _poisson(dense, 0.85 * spacing, np.random.default_rng(seed))
    pts = dense[chosen]
    nrm = mesh.face_normals[faces[chosen]]
    for round_ in range(iterations):
        feet = cKDTree(pts).query_pairs(spacing, output_type="ndarray")
        pairs = feet
        if depth > 0:
            ends = cKDTree(pts + depth * nrm).query_pairs(spacing, output_type="ndarray")
            pairs = np.unique(np.vstack([feet, ends]), axis=0) if len(ends) else feet
            if round_ == iterations // 2 and len(ends):
                # outer ends that repulsion has not separated by now have no room: remove one of each pair
                gap = np.linalg.norm((pts + depth * nrm)[ends[:, 0]] - (pts + depth * nrm)[ends[:, 1]], axis=1)
                worst = ends[gap < 0.8 * spacing]
                drop = _cover(worst, len(pts))
                if drop.any():
                    pts, nrm = pts[~drop], nrm[~drop]
                    continue
        if len(pairs) == 0:
            break
        d = pts[pairs[:, 0]] - pts[pairs[:, 1]]
        dist = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
        short = spacing - dist
        if depth > 0:
            e = (pts + depth * nrm)[pairs[:, 0]] - (pts + depth * nrm)[pairs[:, 1]]
            short = np.maximum(short, spacing - np.linalg.norm(e, axis=1))
        push = (d / dist[:, None]) * (np.maximum(short, 0.0) / 2.0)[:, None] * 0.7
        move = np.zeros_like(pts)
        np.add.at(move, pairs[:, 0], push)
        np.add.at(move, pairs[:, 1], -push)
        move -= np.einsum("ij,ij->i", move, nrm)[:, None] * nrm  # stay in the tangent plane
        pts, face = surface.closest(pts + move)
        nrm = surface.fn[face]
    return pts, nrm


def _cover(pairs, n):
    """Boolean mask of points to remove so that no pair in `pairs` (m, 2) keeps both (greedy:
    the point in most pairs first)."""
    drop = np.zeros(n, dtype=bool)
    pairs = [tuple(p) for p in pairs]
    while pairs:
        count = np.bincount(np.array(pairs).ravel(), minlength=n)
        k = int(np.argmax(count))
        drop[k] = True
        pairs = [p for p in pairs if k not in p]
    return drop


def _poisson(points, radius, rng):
    """Indices of a maximal-ish subset of `points` (n, 3) with no two closer than `radius`.

    Parallel dart throwing on a grid of cells radius/sqrt(3) wide (one point per cell at most):
    cells of one of the 27 (i, j, k) mod 3 classes are far enough apart to take a point each at
    once, checked only against the points already taken.
    """
    from scipy.spatial import cKDTree

    size = radius / np.sqrt(3.0)
    keys = np.floor(points / size).astype(np.int64)
    order = rng.permutation(len(points))
    taken = np.zeros(0, dtype=np.int64)
    for _ in range(2):  # a second round fills cells whose first candidate clashed
        for color in range(27):
            c = np.array([color // 9, (color // 3) % 3, color % 3])
            sel = order[np.all(np.mod(keys[order], 3) == c, axis=1)]
            if len(sel) == 0:
                continue
            if len(taken):
                d, _ = cKDTree(points[taken]).query(points[sel], distance_upper_bound=radius)
                sel = sel[~np.isfinite(d)]
            # one candidate per cell: the first in random order
            _, first = np.unique(keys[sel], axis=0, return_index=True)
            taken = np.concatenate([taken, sel[first]])
    return taken


def _frame(n):
    """Two unit vectors spanning the plane normal to `n`, oriented by the world Z (or X)."""
    ref = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(ref, n)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)
