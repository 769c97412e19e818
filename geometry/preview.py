"""A fast preview of cell placement, without offsets or booleans, for a live UI.

The same even spread of cell centres over the surface that `design` uses, and each cell's outline
in the tangent plane at its centre, lifted a little off the surface so it draws above it.
"""

import numpy as np

from . import cells as cellgeom
from .placement import place_cells

#: Lift of the outlines off the surface, mm.
LIFT = 0.05


#: Status names, in the order the editor's legend shows them.
STATUSES = ("ok", "adjusted", "not_injectable", "too_close")


def preview(mesh, shape="hexagon", size=4.0, gap=1.0, min_wall=cellgeom.MIN_WALL, seed=0, segments=24,
            region=None, fine=None, depth=4.0, needle_od=None, layout="spread", surface=None, painted=None):
    """Cell outlines for `mesh` (trimesh.Trimesh, mm); `region`, `fine`, `layout`, `surface` and
    `painted` as in `placement.place_cells` (a live UI keeps `surface` with its model: building it is half the time).

    Returns
    -------
    dict
      'centres' (n, 3) and 'normals' (n, 3) float; 'outlines': n arrays (k, 3) float, mm; 'sizes'
      (n,) float and 'shapes' (n,) str; 'status' (n,) str, what `design` is expected to do with each
      cell (see `predict`); 'tops' (n,) float, the height of each cell's top, mm; 'volumes' (n,)
      float, each kept cell's volume on a flat surface, mm³ (0 for cells expected to be dropped).
    """
    placed = place_cells(mesh, shape, size, gap, region=region, fine=fine, seed=seed, depth=depth, layout=layout,
                         surface=surface, painted=painted)
    centres = np.array([p[0] for p in placed]).reshape(-1, 3)
    normals = np.array([p[1] for p in placed]).reshape(-1, 3)
    sizes = np.array([p[3] for p in placed], dtype=float)
    shapes = [p[2] for p in placed]
    outlines = []
    for c, n, shp, sz, u in placed:
        ring = np.asarray(cellgeom.outline(shp, sz, (0.0, 0.0), segments=segments).exterior.coords)[:-1]
        v = np.cross(n, u)
        outlines.append(c + n * LIFT + ring[:, :1] * u + ring[:, 1:2] * v)
    status, scale = predict(centres, shapes, sizes, min_wall, needle_od)
    # a cell reaches from M out to M' (depth along its normal) and half its size across
    tops = centres[:, 2] + np.maximum(normals[:, 2], 0.0) * depth + sizes / 2.0 * np.sqrt(
        np.clip(1.0 - normals[:, 2] ** 2, 0.0, 1.0))
    volumes = np.array([_volume(shp, sz * k, depth) for shp, sz, k in zip(shapes, sizes, scale)])
    shallow = [g for g in (painted[1] if painted else ()) if g.depth is not None and g.depth < depth]
    if shallow and len(centres):  # a region's own depth: its cells' bottoms raised (design._shallower)
        region = painted[0].region_at(centres)
        for g in shallow:
            mine = np.isin(region, g.regions)
            volumes[mine] = [_volume(shapes[i], sizes[i] * scale[i], g.depth) for i in np.nonzero(mine)[0]]
    return {"centres": centres, "normals": normals, "outlines": outlines, "sizes": sizes, "shapes": shapes,
            "status": status, "tops": tops, "volumes": volumes}


def predict(centres, shapes, sizes, min_wall=cellgeom.MIN_WALL, needle_od=None):
    """What `design` will likely do with each cell, from the distances between cell centres.

    The cell policy of `design` (`spacing.resolve`) on distances between centres: a cell closer to
    an earlier one than their half widths plus `min_wall` takes the next step ('adjusted') or is
    dropped ('too_close'); a shrunk cell whose opening no longer clears the needle ('not_injectable').
    Returns (status list, scale (n,) float: 1, a shrink step, or 0 when dropped).
    """
    from .spacing import resolve

    n = len(centres)
    status = ["ok"] * n
    scale = np.ones(n)
    if n < 2:
        return status, scale
    from scipy.spatial import cKDTree

    # half width: between the inscribed and the circumscribed radius (neighbours turn freely)
    half = np.array([(cellgeom.opening(shp, sz) + sz) / 4.0 for shp, sz in zip(shapes, sizes)])
    tree = cKDTree(centres)
    reach = 2.0 * half.max() + min_wall

    def attempt(i, step):
        # distances between centres on M: tapering the outer end (size factor 1) changes none of them
        near = [j for j in tree.query_ball_point(centres[i], reach) if j < i and scale[j] > 0]
        d = np.linalg.norm(centres[near] - centres[i], axis=1)
        fits = bool(np.all(d >= half[near] * scale[near] + half[i] * step[0] + min_wall))
        scale[i] = step[0] if fits else 0.0  # decided before the next cell is tried
        return fits

    for i, step in enumerate(resolve(n, attempt)):
        if step is None:
            scale[i] = 0.0
            status[i] = "too_close"
        elif scale[i] < 1.0:
            od = needle_od or 0.0
            status[i] = "not_injectable" if cellgeom.opening(shapes[i], sizes[i] * scale[i]) <= od else "adjusted"
    return status, scale


def _volume(shape, size, depth):
    """Volume of a cell on a flat surface, mm³: the cross-section tapering from full size at M'
    to `design.TAPER` at M (the frustum `design._hull` makes)."""
    from .design import TAPER

    if size <= 0:
        return 0.0
    area = cellgeom.outline(shape, size, segments=48).area
    # scale runs linearly from TAPER at 0.5 mm inside M to 1 at 0.5 mm outside M'
    length = depth + 1.0
    a, b = 0.5 / length, (depth + 0.5) / length
    k = lambda t: TAPER + (1.0 - TAPER) * t
    # integral of k(t)^2 over [a, b], times the length
    integral = ((k(b) ** 3 - k(a) ** 3) / (3.0 * (1.0 - TAPER)))
    return float(area * integral * length)
