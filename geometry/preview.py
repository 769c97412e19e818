"""A fast preview of cell placement, without offsets or booleans, for a live UI.

The same even spread of cell centres over the surface that `design` uses, and each cell's outline
in the tangent plane at its centre, lifted a little off the surface so it draws above it.
"""

import numpy as np

from . import cells as cellgeom
from .design import _frame, place_cells

#: Lift of the outlines off the surface, mm.
LIFT = 0.05


def preview(mesh, shape="hexagon", size=4.0, gap=1.0, min_wall=cellgeom.MIN_WALL, seed=0, segments=24,
            region=None, fine=None):
    """Cell outlines for `mesh` (trimesh.Trimesh, mm); `region` and `fine` as in `design.place_cells`.

    Returns
    -------
    dict
      'centres' (n, 3) and 'normals' (n, 3) float; 'outlines': n arrays (k, 3) float, mm; 'sizes'
      (n,) float and 'shapes' (n,) str; 'status' (n,) str: 'ok', or 'tight' where a neighbour is
      closer than the two cells' half sizes plus the minimum wall (`design` will shrink or drop them).
    """
    placed = place_cells(mesh, shape, size, gap, region=region, fine=fine, seed=seed)
    centres = np.array([c for c, _, _, _ in placed]).reshape(-1, 3)
    normals = np.array([n for _, n, _, _ in placed]).reshape(-1, 3)
    sizes = np.array([sz for _, _, _, sz in placed], dtype=float)
    shapes = [shp for _, _, shp, _ in placed]
    outlines = []
    for c, n, shp, sz in placed:
        ring = np.asarray(cellgeom.outline(shp, sz, (0.0, 0.0), segments=segments).exterior.coords)[:-1]
        u, v = _frame(n)
        outlines.append(c + n * LIFT + ring[:, :1] * u + ring[:, 1:2] * v)
    status = np.full(len(placed), "ok", dtype=object)
    if len(placed) > 1:
        from scipy.spatial import cKDTree

        d, j = cKDTree(centres).query(centres, k=2)
        need = np.array([cellgeom.opening(shp, sz) for shp, sz in zip(shapes, sizes)])
        status[d[:, 1] < (need + need[j[:, 1]]) / 2.0 + min_wall] = "tight"
    return {"centres": centres, "normals": normals, "outlines": outlines, "sizes": sizes, "shapes": shapes,
            "status": status.tolist()}
