"""A fast preview of cell placement, without offsets or booleans, for a live UI.

The same even spread of cell centres over the surface that `design` uses, and each cell's outline
in the tangent plane at its centre, lifted a little off the surface so it draws above it.
"""

import numpy as np

from . import cells as cellgeom
from .design import _frame, _spread

#: Lift of the outlines off the surface, mm.
LIFT = 0.05


def preview(mesh, shape="hexagon", size=4.0, gap=1.0, min_wall=cellgeom.MIN_WALL, seed=0, segments=24):
    """Cell outlines for `mesh` (trimesh.Trimesh, mm).

    Returns
    -------
    dict
      'centres' (n, 3) and 'normals' (n, 3) float; 'outlines' (n, k, 3) float, mm; 'status' (n,)
      str: 'ok', or 'tight' where a neighbour is closer than the cell size plus the minimum wall
      (`design` will shrink or drop such cells).
    """
    centres, normals = _spread(mesh, float(size) + float(gap), seed)
    ring = np.asarray(cellgeom.outline(shape, size, (0.0, 0.0), segments=segments).exterior.coords)[:-1]
    outlines = np.empty((len(centres), len(ring), 3))
    for i, (c, n) in enumerate(zip(centres, normals)):
        u, v = _frame(n)
        outlines[i] = c + n * LIFT + ring[:, :1] * u + ring[:, 1:2] * v
    status = np.full(len(centres), "ok", dtype=object)
    if len(centres) > 1:
        from scipy.spatial import cKDTree

        d, _ = cKDTree(centres).query(centres, k=2)
        status[d[:, 1] < cellgeom.opening(shape, size) + min_wall] = "tight"
    return {"centres": centres, "normals": normals, "outlines": outlines, "status": status.tolist()}
