"""Signed distance from a closed triangle mesh, for points in bulk (no Python loop per point).

The closest point comes from a bounding volume hierarchy in C (`_bvh`, exact) where it was built
at install; otherwise from a KD-tree over dense surface samples, each tagged with its triangle,
with the distance exact to the best candidate (closest point on a triangle, Ericson's regions,
in numpy). The sign follows the angle-weighted pseudonormal of the feature the closest point lies
on (face, edge or vertex), which is exact for closed meshes (Baerentzen and Aanaes). Positive
inside.
"""

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from functools import cached_property

import numpy as np

from .meshes import edge_keys

try:
    from . import _bvh  # compiled by setup.py where a C compiler is at hand (optional)
except ImportError:
    _bvh = None

#: Surface sample spacing (mm) of the candidate search and of the samples `shell` marks its
#: lattice with.
SAMPLE_SPACING = 0.5
#: Nearest samples whose triangles are tried per point (the search without `_bvh`).
CANDIDATES = 8
CHUNK = 12_500  # points per batch: k candidates each keep ~20 float arrays alive, per thread
#: Moves (mm) onto an offset small enough to be checked against the faces found before the move
#: (the search without `_bvh`; with it, a new query costs less than the check).
RECHECK = 0.02
#: Batches worked on at once: `_bvh` and numpy let go of the interpreter, so two batches run on
#: two cores.
THREADS = max(1, min(4, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1))


def _each(count, work, step=CHUNK):
    """work(lo, hi, workers) over [0, count) in batches of `step`, on THREADS threads; `workers`
    is what the batch may give the KD search (all cores when the batches run one at a time)."""
    # (at least one batch per thread, unless they would be tiny)
    step = max(1, min(step, max(-(-count // THREADS), 2000)))
    spans = [(lo, min(lo + step, count)) for lo in range(0, count, step)]
    if THREADS == 1 or len(spans) < 2:
        for lo, hi in spans:
            work(lo, hi, -1)
        return
    with ThreadPoolExecutor(THREADS) as pool:
        list(pool.map(lambda span: work(span[0], span[1], 1), spans))


class SignedDistance:
    """Signed distance to `mesh` (a closed, outward-wound trimesh.Trimesh), mm. Without `signs`,
    only unsigned distances (`unsigned`, `closest`): the pseudonormals are not built."""

    def __init__(self, mesh, spacing=SAMPLE_SPACING, signs=True):
        from scipy.spatial import cKDTree

        self.v = np.asarray(mesh.vertices, dtype=np.float64)
        self.f = np.asarray(mesh.faces, dtype=np.int64)
        tri = self.v[self.f]
        self.spacing = spacing
        # (without signs, only unsigned distances; with them, the pseudonormals are made on the
        # first signed query: an erasability check's search asks none on most models)
        self._signs, self.vn, self.en = signs, None, None
        self._signs_made = threading.Lock()  # (the shell's offsets query one search on threads)
        self._bvh = _bvh.build(np.ascontiguousarray(tri)) if _bvh is not None else None
        self.tree = None
        if self._bvh is None:
            self.tree = cKDTree(self.samples, balanced_tree=False, compact_nodes=False)

    @cached_property
    def _normals(self):
        """((m,) twice the faces' areas, (m, 3) their unit normals)."""
        tri = self.v[self.f]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = np.linalg.norm(cross, axis=1)
        return area, cross / np.maximum(area, 1e-300)[:, None]

    @property
    def area(self):
        """(m,) twice each face's area, mm^2."""
        return self._normals[0]

    @property
    def fn(self):
        """(m, 3) each face's unit normal (made when first asked: an unsigned search never does)."""
        return self._normals[1]

    @cached_property
    def packed(self):
        """(m, 12) per face, in one row for _closest: a corner, its two edges and their dot
        products (the closest points on given faces; made when first asked: a search by `_bvh`
        for unsigned distances never does)."""
        tri = self.v[self.f]
        ab, ac = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        dots = [np.einsum("ij,ij->i", u, w)[:, None] for u, w in ((ab, ab), (ab, ac), (ac, ac))]
        return np.hstack([tri[:, 0], ab, ac] + dots)

    @cached_property
    def packed32(self):
        """`packed` in float32, for ranking candidate faces (the search without `_bvh`)."""
        return self.packed.astype(np.float32)

    @cached_property
    def _sampled(self):
        """(points (s, 3), their faces (s,)): every face's centroid, plus random points on faces
        larger than 2 spacing^2 (one per spacing^2): small faces with two samples would crowd the
        k nearest with duplicates."""
        tri = self.v[self.f]
        rng = np.random.default_rng(0)
        count = np.floor(self.area / 2.0 / self.spacing ** 2).astype(np.int64)
        owner = np.repeat(np.arange(len(self.f)), count)
        r1, r2 = rng.random(len(owner)), rng.random(len(owner))
        flip = r1 + r2 > 1.0
        r1[flip], r2[flip] = 1.0 - r1[flip], 1.0 - r2[flip]
        t = tri[owner]
        pts = t[:, 0] + (t[:, 1] - t[:, 0]) * r1[:, None] + (t[:, 2] - t[:, 0]) * r2[:, None]
        return np.vstack([pts, tri.mean(axis=1)]), np.concatenate([owner, np.arange(len(self.f))])

    @property
    def samples(self):
        """(s, 3) points on the surface, about one per spacing^2 and one per face, mm."""
        return self._sampled[0]

    def _need_signs(self):
        """Make the pseudonormals that signed queries need, once (before the query's threads; a
        query on another thread waits until both kinds are made)."""
        with self._signs_made:
            if self.en is None:
                if not self._signs:
                    raise ValueError("this SignedDistance was made without signs")
                self._pseudonormals(self.v[self.f])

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
        _, inv = np.unique(edge_keys(self.f).ravel(), return_inverse=True)
        acc = np.zeros((inv.max() + 1, 3))
        np.add.at(acc, inv, np.repeat(self.fn, 3, axis=0))
        en = acc[inv]
        self.en = (en / np.maximum(np.linalg.norm(en, axis=1), 1e-300)[:, None]).reshape(nf, 3, 3)

    def __call__(self, points, k=CANDIDATES):
        """(n,) signed distances of (n, 3) points, mm (positive inside)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        dist = np.empty(len(points))
        self._need_signs()

        def work(lo, hi, workers):
            p = points[lo:hi]
            q, face, reg, d, _ = self._nearest(p, k, workers)
            side = np.einsum("ij,ij->i", p - q, self._normal(face, reg))
            dist[lo:hi] = np.where(side > 0, -1.0, 1.0) * d

        _each(len(points), work)
        return dist

    def unsigned(self, points, k=CANDIDATES):
        """(n,) distances of (n, 3) points to the surface, mm."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.empty(len(points))

        def work(lo, hi, workers):
            out[lo:hi] = self._nearest(points[lo:hi], k, workers)[3]

        _each(len(points), work)
        return out

    def distance_to_faces(self, points, faces):
        """(n,) unsigned distances of (n, 3) points to the nearest of their (n, c) candidate faces."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        faces = np.asarray(faces, dtype=np.int64).reshape(len(points), -1)
        out = np.empty(len(points))
        if self._bvh is not None:  # (in C: ten times numpy's time, which had the interpreter all along)
            _bvh.to_faces(self._bvh, points, np.ascontiguousarray(faces), out)
            return out

        def work(lo, hi, workers):
            out[lo:hi] = self._best(points[lo:hi], faces[lo:hi])[3]

        _each(len(points), work, step=max(1, CHUNK * CANDIDATES // faces.shape[1]))
        return out

    def closest(self, points, k=CANDIDATES):
        """(q (n, 3), face (n,) int): the closest surface point of each of (n, 3) points and its face."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        q, face = np.empty_like(points), np.empty(len(points), dtype=np.int64)

        def work(lo, hi, workers):
            q[lo:hi], face[lo:hi] = self._nearest(points[lo:hi], k, workers)[:2]

        _each(len(points), work)
        return q, face

    def project(self, points, level, k=CANDIDATES, directions=False, side=None):
        """(n, 3) points moved along the line from their closest surface point to where the signed
        distance is `level` (mm, positive inside): onto the exact offset surface at `level`.
        With `directions`, also the (n, 3) unit outward directions of those lines.

        A point moved away from the surface can pass the medial axis (beside a sharp edge, where
        the closest point changes), so it lands off the offset; those are projected again from
        where they landed, which moves them toward the surface and is exact. Without `_bvh`, a
        point moved by at most RECHECK (97 % of those on the bunny's offsets; 1 in 5000 of them
        passed it) is projected again against the faces its own search found, which saves a
        search; the rest, and those that moved again, search anew.

        `side` (+1 inside, -1 outside) says on which side of the surface all the points lie,
        where the caller knows it better than the closest face does (a face can point the wrong
        way where parts of a model overlap)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.empty_like(points)
        dirs = np.empty_like(points)
        self._need_signs()

        def work(lo, hi, workers):
            p = points[lo:hi]
            found = self._nearest(p, k, workers)
            out[lo:hi], dirs[lo:hi], away = self._project(p, level, side, *found)
            todo = np.nonzero(away)[0]
            if found[4] is not None:
                # moved a little: again from where they landed, against the same candidate faces
                # (those that move now passed the medial axis to one of them); moved farther (or
                # across the surface): a new search
                near = away & (np.linalg.norm(out[lo:hi] - p, axis=1) <= RECHECK)
                at = np.nonzero(near)[0]
                before = out[lo:hi][at]
                moved, dirs_moved, _ = self._project(before, level, side, *self._best(before, found[4][at]))
                shift = np.linalg.norm(moved - before, axis=1) > 1e-6
                out[lo + at[shift]], dirs[lo + at[shift]] = moved[shift], dirs_moved[shift]
                todo = np.concatenate([at[shift], np.nonzero(away & ~near)[0]])
            todo = todo + lo
            faces = found[1][todo - lo]  # (each point's face so far: where its new search starts)
            for _ in range(3):  # those that moved: search anew, until they stay
                if not len(todo):
                    break
                before = out[todo]
                again = self._nearest(before, k, workers, hints=faces)
                out[todo], dirs[todo], _ = self._project(before, level, side, *again)
                moved = np.linalg.norm(out[todo] - before, axis=1) > 1e-6
                todo, faces = todo[moved], again[1][moved]
            # still moving: no point of the offset is near (a part thinner than twice an inward
            # level), so the point stays where it was
            out[todo] = points[todo]

        _each(len(points), work)
        return (out, dirs) if directions else out

    def _project(self, p, level, side, q, face, reg, dist, _candidates=None):
        """(points moved onto the offset at `level`, their outward directions, (n,) bool: moved
        away from the surface) from _nearest's result for p (closest surface points q, faces,
        regions, distances)."""
        normal = self._normal(face, reg)
        r = p - q
        # outward direction: away from the surface for outside points, toward it for inside ones
        out_dir = np.where((dist > 1e-9)[:, None], r / np.maximum(dist, 1e-12)[:, None], normal)
        inside = np.einsum("ij,ij->i", r, normal) < 0 if side is None else np.full(len(p), side > 0)
        out_dir[inside & (dist > 1e-9)] *= -1.0
        # moved away from the surface (or across it): may have passed the medial axis
        away = (inside != (level > 0)) | (dist < abs(level))
        return q - out_dir * level, out_dir, away

    def _nearest(self, p, k, workers=-1, hints=None):
        """(closest points (n, 3), faces (n,), regions (n,), distances (n,), candidate faces (n, k))
        of points p (n, 3): the best of the faces of the k nearest surface samples; with `_bvh`,
        the closest of all faces (and None for the candidates), starting from `hints` ((n,)
        faces near the points, if known)."""
        if self._bvh is not None:
            p = np.ascontiguousarray(p, dtype=np.float64)
            q, face = np.empty_like(p), np.empty(len(p), dtype=np.int64)
            reg, d = np.empty(len(p), dtype=np.int8), np.empty(len(p))
            if hints is None:
                _bvh.closest(self._bvh, p, q, face, reg, d)
            else:
                _bvh.closest(self._bvh, p, q, face, reg, d, np.ascontiguousarray(hints, dtype=np.int64))
            return q, face, reg, d, None
        _, idx = self.tree.query(p, k=k, workers=workers)
        return self._best(p, self._sampled[1][idx.reshape(len(p), -1)])

    def _best(self, p, faces):
        """_nearest's result for points p (n, 3) among their candidate faces (n, c).

        The candidates are ranked by squared distances in float32 (half the memory traffic of
        the scattered gather; off by ~1e-4 mm, so only near-ties can swap), the closest point on
        the best one is then found in float64."""
        n, c = faces.shape
        g = self.packed32[faces.ravel()]
        rep = np.repeat(p.astype(np.float32), c, axis=0)
        d2 = _squared_distances(rep, g)
        d2[np.isnan(d2)] = np.inf  # a degenerate face's weights can be 0 / 0
        order = np.argmin(d2.reshape(n, c), axis=1)
        face = faces[np.arange(n), order]
        q, reg = self._on_faces(p, face)
        return q, face, reg, np.linalg.norm(p - q, axis=1), faces

    def _on_faces(self, p, faces):
        """closest_on_triangles of points p (n, 3) to faces (n,)."""
        g = self.packed[faces]  # one gather: the faces are scattered, so each costs a cache miss
        return _closest(p, g[:, 0:3], g[:, 3:6], g[:, 6:9], g[:, 9], g[:, 10], g[:, 11])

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
    ab, ac = b - a, c - a
    return _closest(p, a, ab, ac, np.einsum("ij,ij->i", ab, ab), np.einsum("ij,ij->i", ab, ac),
                    np.einsum("ij,ij->i", ac, ac))


def _squared_distances(p, g):
    """(n,) squared distances of points p (n, 3) to the triangles of packed rows g (n, 12) (a
    corner, its two edges, their dot products): _closest's regions, without forming the points."""
    a, ab, ac, e00, e01, e11 = g[:, 0:3], g[:, 3:6], g[:, 6:9], g[:, 9], g[:, 10], g[:, 11]
    ap = p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    pp = np.einsum("ij,ij->i", ap, ap)
    v, w = _weights(d1, d2, e00, e01, e11)[:2]
    # |ap - v ab - w ac|^2
    return pp - 2.0 * (v * d1 + w * d2) + v * v * e00 + 2.0 * v * w * e01 + w * w * e11


def _weights(d1, d2, e00, e01, e11, region=False):
    """Barycentric weights (v, w) of the closest point a + v ab + w ac, from d1 = ab.ap and
    d2 = ac.ap and the edges' dot products (all (n,)); with `region`, also its region code."""
    d3, d4 = d1 - e00, d2 - e01  # with p - b
    d5, d6 = d1 - e01, d2 - e11  # with p - c
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        e43, e56 = d4 - d3, d5 - d6
        conditions = [(d1 <= 0) & (d2 <= 0), (d3 >= 0) & (d4 <= d3), (d6 >= 0) & (d5 <= d6),
                      (vc <= 0) & (d1 >= 0) & (d3 <= 0), (vb <= 0) & (d2 >= 0) & (d6 <= 0),
                      (va <= 0) & (e43 >= 0) & (e56 >= 0)]
        denom = 1.0 / (va + vb + vc)
        t_bc = e43 / (e43 + e56)
        values = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (d1 / (d1 - d3), 0.0), (0.0, d2 / (d2 - d6)),
                  (1.0 - t_bc, t_bc)]
        # the first region that holds wins: applied from the last, each overriding (np.where
        # of one condition at a time is 3x faster than np.select)
        v, w = vb * denom, vc * denom
        for cond, (cv, cw) in zip(conditions[::-1], values[::-1]):
            v, w = np.where(cond, cv, v), np.where(cond, cw, w)
    if not region:
        return v, w, None
    return v, w, np.select(conditions, [4, 5, 6, 1, 3, 2], 0).astype(np.int8)


def _closest(p, a, ab, ac, e00, e01, e11):
    """closest_on_triangles from a corner, its edges ab, ac (n, 3) and their dot products
    ab.ab, ab.ac, ac.ac (n,) (per face, so a caller can keep them): Ericson's regions, with the
    six dot products with p reduced to two and the region's point as barycentric weights, so
    only two passes over (n, 3) arrays remain."""
    ap = p - a
    v, w, region = _weights(np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap), e00, e01, e11, True)
    return a + ab * v[:, None] + ac * w[:, None], region
