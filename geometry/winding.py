"""Winding numbers of a closed triangle mesh at the nodes of a regular grid, by vertical rays.

Inside and outside from the closest triangle's normal (sdf.SignedDistance) is exact for a mesh
that does not pass through itself; a scan of a model assembled from overlapping parts (a horn
pushed into a head) has regions inside two surfaces, where the closest triangle can face the
wrong way. The winding number counts how many times the surface wraps a point: a ray from the
point straight up leaves the solid through faces whose outward normal points up (+1) and enters
through faces that point down (-1). It is 1 inside, 0 outside, and 2 where parts overlap.
"""

import numpy as np


def grid_winding(vertices, faces, x, y, z):
    """(len(x), len(y), len(z)) int32 winding numbers at the nodes of the grid x * y * z.

    vertices (n, 3) float, mm; faces (m, 3) int, wound outward; x, y, z ascending, evenly spaced
    1-d coordinates, mm. A ray through a mesh edge or vertex could be counted twice: the columns
    whose crossings do not cancel over the whole ray (which they must for a closed mesh) are
    flagged in the second return value, (len(x), len(y)) bool, and hold no reliable numbers.
    """
    tri, nz_sign = _slanted(vertices, faces)
    x, y, z = (np.asarray(a, dtype=np.float64) for a in (x, y, z))
    hx = x[1] - x[0] if len(x) > 1 else 1.0
    hy = y[1] - y[0] if len(y) > 1 else 1.0
    # the columns under each face's box
    i0 = np.clip(np.ceil((tri[:, :, 0].min(axis=1) - x[0]) / hx), 0, len(x)).astype(np.int64)
    i1 = np.clip(np.floor((tri[:, :, 0].max(axis=1) - x[0]) / hx), -1, len(x) - 1).astype(np.int64)
    j0 = np.clip(np.ceil((tri[:, :, 1].min(axis=1) - y[0]) / hy), 0, len(y)).astype(np.int64)
    j1 = np.clip(np.floor((tri[:, :, 1].max(axis=1) - y[0]) / hy), -1, len(y) - 1).astype(np.int64)
    ni, nj = np.maximum(i1 - i0 + 1, 0), np.maximum(j1 - j0 + 1, 0)
    count = ni * nj
    owner = np.repeat(np.arange(len(tri)), count)
    start = np.cumsum(count) - count
    k = np.arange(count.sum()) - np.repeat(start, count)
    ci = i0[owner] + k // np.maximum(nj[owner], 1)
    cj = j0[owner] + k % np.maximum(nj[owner], 1)
    hit, zc = _vertical_hits(tri[owner], x[ci], y[cj])
    zc = zc[hit]
    sign = nz_sign[owner[hit]]
    column = ci[hit] * len(y) + cj[hit]
    # a crossing at height zc counts for the nodes of its column below it (z < zc): +sign on a
    # run of nodes from the column's first, as a difference at its two ends summed up the column
    # (no sort of the crossings, and no per-node array wider than the winding itself)
    nz = len(z)
    hz = z[1] - z[0] if nz > 1 else 1.0
    below = np.clip(np.ceil((zc - z[0]) / hz), 0, nz).astype(np.int64)
    below += (below < nz) & (z[np.minimum(below, nz - 1)] < zc)  # (rounding: z[below] must not be < zc)
    below -= (below > 0) & (z[np.maximum(below - 1, 0)] >= zc)
    start = column * (nz + 1)
    runs = np.bincount(np.concatenate([start, start + below]), weights=np.concatenate([sign, -sign]),
                       minlength=len(x) * len(y) * (nz + 1)).astype(np.int32).reshape(-1, nz + 1)
    np.cumsum(runs, axis=1, out=runs)
    winding = runs[:, :nz].reshape(len(x), len(y), nz)
    # (a closed mesh's crossings cancel over each whole column; those that do not are unsure)
    unsure = np.bincount(column, weights=sign, minlength=len(x) * len(y)) != 0
    return winding, unsure.reshape(len(x), len(y))


def point_winding(vertices, faces, points, chunk=2_000_000):
    """(n,) int winding numbers of (n, 3) points (see `grid_winding`), each by its own ray: every
    face is tried against every point, in chunks of `chunk` pairs, so it is meant for a few
    hundred points (cell feet), not a grid."""
    tri, nz_sign = _slanted(vertices, faces)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(points), dtype=np.int64)
    step = max(1, chunk // max(len(tri), 1))
    for lo in range(0, len(points), step):
        p = points[lo:lo + step]
        hit, z = _vertical_hits(tri[None], p[:, None, 0], p[:, None, 1])   # (k, m)
        out[lo:lo + step] = ((hit & (z > p[:, None, 2])) * nz_sign[None]).sum(axis=1)
    return out


def _slanted(vertices, faces):
    """The faces (m, 3, 3) a vertical ray can cross (vertical faces cross none) and the sign of
    their normals' z: +1 where a ray going up leaves the solid, -1 where it enters."""
    v = np.asarray(vertices, dtype=np.float64)
    tri = v[np.asarray(faces, dtype=np.int64)]
    nz_sign = np.sign(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 2])
    keep = nz_sign != 0
    return tri[keep], nz_sign[keep]


def _vertical_hits(tri, px, py):
    """Whether the vertical lines through (px, py) meet the faces tri (..., 3, 3), and at which z:
    barycentric coordinates in the faces' projections onto the xy plane, broadcast together."""
    a = tri[..., 0, :]
    e1, e2 = tri[..., 1, :] - a, tri[..., 2, :] - a
    det = e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0]
    dx, dy = px - a[..., 0], py - a[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        b1 = (dx * e2[..., 1] - dy * e2[..., 0]) / det
        b2 = (e1[..., 0] * dy - e1[..., 1] * dx) / det
    hit = (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1)
    return hit, a[..., 2] + b1 * e1[..., 2] + b2 * e2[..., 2]
