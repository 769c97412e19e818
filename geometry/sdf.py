"""Signed distance from a closed triangle mesh, for points in bulk (numpy, no Python loop per point).

Candidates come from a KD-tree over dense surface samples, each tagged with its triangle; the
distance is exact to the best candidate (closest point on a triangle, Ericson's regions) and the
sign follows the angle-weighted pseudonormal of the feature the closest point lies on (face, edge
or vertex), which is exact for closed meshes (Baerentzen and Aanaes). Positive inside.
"""

import numpy as np

#: Surface sample spacing of the candidate search, mm.
SAMPLE_SPACING = 0.5
#: Nearest samples whose triangles are tried per point.
CANDIDATES = 8
CHUNK = 25_000  # points per batch: k candidates each keep ~20 float arrays alive


class SignedDistance:
    """Signed distance to `mesh` (a closed, outward-wound trimesh.Trimesh), mm."""

    def __init__(self, mesh, spacing=SAMPLE_SPACING):
        from scipy.spatial import cKDTree

        self.v = np.asarray(mesh.vertices, dtype=np.float64)
        self.f = np.asarray(mesh.faces, dtype=np.int64)
        tri = self.v[self.f]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = np.linalg.norm(cross, axis=1)
        self.fn = cross / np.maximum(area, 1e-300)[:, None]
        self._pseudonormals(tri)
        # samples: triangle corners' centroid plus random points, about one per spacing^2
        rng = np.random.default_rng(0)
        count = np.maximum(1, np.ceil(area / 2.0 / spacing ** 2)).astype(np.int64)
        owner = np.repeat(np.arange(len(self.f)), count)
        r1, r2 = rng.random(len(owner)), rng.random(len(owner))
        flip = r1 + r2 > 1.0
        r1[flip], r2[flip] = 1.0 - r1[flip], 1.0 - r2[flip]
        t = tri[owner]
        pts = t[:, 0] + (t[:, 1] - t[:, 0]) * r1[:, None] + (t[:, 2] - t[:, 0]) * r2[:, None]
        pts = np.vstack([pts, tri.mean(axis=1)])
        self.owner = np.concatenate([owner, np.arange(len(self.f))])
        self.tree = cKDTree(pts, balanced_tree=False, compact_nodes=False)

    def _pseudonormals(self, tri):
        nf = len(self.f)
        # vertex pseudonormals: angle-weighted face normals
        vn = np.zeros_like(self.v)
        for k in range(3):
            a = tri[:, k]
            e1 = tri[:, (k + 1) % 3] - a
            e2 = tri[:, (k + 2) % 3] - a
            cos = np.einsum("ij,ij->i", e1, e2) / np.maximum(np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1),
                                                             1e-300)
            ang = np.arccos(np.clip(cos, -1.0, 1.0))
            np.add.at(vn, self.f[:, k], self.fn * ang[:, None])
        self.vn = vn / np.maximum(np.linalg.norm(vn, axis=1), 1e-300)[:, None]
        # edge pseudonormals: sum of the two faces' normals, per (face, edge k) with edge k = (k, k+1)
        edges = np.stack([self.f, np.roll(self.f, -1, axis=1)], axis=2).reshape(-1, 2)
        key = np.sort(edges, axis=1)
        # one int64 per edge: a 1-d unique is ~30x faster than unique rows
        _, inv = np.unique(key[:, 0] * np.int64(len(self.v)) + key[:, 1], return_inverse=True)
        acc = np.zeros((inv.max() + 1, 3))
        np.add.at(acc, inv, np.repeat(self.fn, 3, axis=0))
        en = acc[inv]
        self.en = (en / np.maximum(np.linalg.norm(en, axis=1), 1e-300)[:, None]).reshape(nf, 3, 3)

    def __call__(self, points, k=CANDIDATES):
        """(n,) signed distances of (n, 3) points, mm (positive inside)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.empty(len(points))
        for lo in range(0, len(points), CHUNK):
            out[lo:lo + CHUNK] = self._chunk(points[lo:lo + CHUNK], k)
        return out

    def closest(self, points, k=CANDIDATES):
        """(q (n, 3), face (n,) int): the closest surface point of each of (n, 3) points and its face."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        q, face, _, _ = self._nearest(points, k)
        return q, face

    def project(self, points, level, k=CANDIDATES):
        """(n, 3) points moved along the line from their closest surface point to where the signed
        distance is `level` (mm, positive inside): onto the exact offset surface at `level`."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.empty_like(points)
        for lo in range(0, len(points), CHUNK):
            p = points[lo:lo + CHUNK]
            q, face, reg, dist = self._nearest(p, k)
            normal = self._normal(face, reg)
            r = p - q
            # outward direction: away from the surface for outside points, toward it for inside ones
            out_dir = np.where((dist > 1e-9)[:, None], r / np.maximum(dist, 1e-12)[:, None], normal)
            inside = np.einsum("ij,ij->i", r, normal) < 0
            out_dir[inside & (dist > 1e-9)] *= -1.0
            out[lo:lo + CHUNK] = q - out_dir * level
        return out

    def _nearest(self, p, k):
        _, idx = self.tree.query(p, k=k, workers=-1)  # every core: the KD search is most of the time
        idx = idx.reshape(len(p), -1)
        faces = self.owner[idx]                                     # (n, k)
        q, region = closest_on_triangles(np.repeat(p, faces.shape[1], axis=0), *self._corners(faces.ravel()))
        d = np.linalg.norm(np.repeat(p, faces.shape[1], axis=0) - q, axis=1).reshape(len(p), -1)
        best = np.argmin(d, axis=1)
        rows = np.arange(len(p))
        face = faces[rows, best]
        reg = region.reshape(len(p), -1)[rows, best]
        qb = q.reshape(len(p), -1, 3)[rows, best]
        return qb, face, reg, d[rows, best]

    def _chunk(self, p, k):
        qb, face, reg, dist = self._nearest(p, k)
        normal = self._normal(face, reg)
        side = np.einsum("ij,ij->i", p - qb, normal)
        return np.where(side > 0, -1.0, 1.0) * dist

    def _corners(self, faces):
        t = self.v[self.f[faces]]
        return t[:, 0], t[:, 1], t[:, 2]

    def _normal(self, face, region):
        n = self.fn[face].copy()
        for r, (kind, k) in REGIONS.items():
            m = region == r
            if not np.any(m):
                continue
            if kind == "vertex":
                n[m] = self.vn[self.f[face[m], k]]
            elif kind == "edge":
                n[m] = self.en[face[m], k]
        return n


# region codes of closest_on_triangles: 0 face; edges AB, BC, CA; vertices A, B, C
REGIONS = {1: ("edge", 0), 2: ("edge", 1), 3: ("edge", 2), 4: ("vertex", 0), 5: ("vertex", 1), 6: ("vertex", 2)}


def closest_on_triangles(p, a, b, c):
    """Closest points on triangles (a, b, c) to points p, all (n, 3); and the region code (n,) int."""
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    q = np.empty_like(p)
    region = np.zeros(len(p), dtype=np.int8)
    done = np.zeros(len(p), dtype=bool)

    def put(mask, value, code):
        mask = mask & ~done
        q[mask] = value[mask] if value.ndim == 2 else value
        region[mask] = code
        done[mask] = True

    with np.errstate(divide="ignore", invalid="ignore"):
        put((d1 <= 0) & (d2 <= 0), a, 4)
        put((d3 >= 0) & (d4 <= d3), b, 5)
        put((d6 >= 0) & (d5 <= d6), c, 6)
        v = d1 / (d1 - d3)
        put((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * v[:, None], 1)
        w = d2 / (d2 - d6)
        put((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * w[:, None], 3)
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        put((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), b + (c - b) * w[:, None], 2)
        denom = 1.0 / (va + vb + vc)
        v = vb * denom
        w = vc * denom
        put(np.ones(len(p), dtype=bool), a + ab * v[:, None] + ac * w[:, None], 0)
    return q, region
