"""A lattice of cell centres grown over a surface (`placement`'s 'grid' layout).

Squares step `size + gap` along two perpendicular directions, hexagons and circles along six
directions 60° apart (hexagons by their width across flats plus `gap`, so neighbours face flat to
flat). Each new centre is the surface point closest to the step taken in the tangent plane of its
parent, and inherits the parent's orientation turned into its own tangent plane (parallel
transport): on developable surfaces (a cup, a strap) the rows stay straight. Steps that leave the
selection, fold over an edge or come closer than 0.85 steps to a centre are refused; a new seed
starts wherever the lattice has not come within 1.5 steps. In a selected region the first lattice
is fitted: moved to take one more row or column where there is room, then centred so that its
margins match.
"""

from collections import deque
from typing import NamedTuple

import numpy as np

from . import cells as cellgeom
from .placement import _frame, _selects

#: Centres closer than this many steps are refused.
CLOSEST = 0.85
#: Surface points within this many steps of a centre are covered (a lattice's edge, not ground to seed).
COVERED = 1.5


class Steps(NamedTuple):
    """A lattice's steps: their length (mm), their (di, dj) lattice offsets and their directions in
    a cell's (u, v) frame ((k, 2) unit vectors)."""
    length: float
    keys: list
    offsets: np.ndarray


def steps(shape, size, gap):
    """The `Steps` of a lattice of `shape` cells of `size` mm, `gap` mm apart."""
    if shape == "square":
        length = size + gap
        dirs = [((1, 0), 0.0), ((0, 1), 90.0), ((-1, 0), 180.0), ((0, -1), 270.0)]
    else:
        length = (cellgeom.opening(shape, size) if shape == "hexagon" else size) + gap
        dirs = [((1, 0), 0.0), ((0, 1), 60.0), ((-1, 1), 120.0), ((-1, 0), 180.0), ((0, -1), 240.0),
                ((1, -1), 300.0)]
    rad = np.radians([a for _, a in dirs])
    return Steps(length, [k for k, _ in dirs], np.column_stack([np.cos(rad), np.sin(rad)]))


class Cubes:
    """Centres filed by the step-sized cube they lie in, for the test 'closer than CLOSEST steps'."""

    def __init__(self, step):
        self.step = step
        self.filed = {}

    def add(self, q):
        self.filed.setdefault(tuple(np.floor(q / self.step).astype(int)), []).append(q)

    def crowds(self, q, other):
        """Does a centre of these or of `other` (Cubes) lie closer than CLOSEST steps to `q`?"""
        key = np.floor(q / self.step).astype(int)
        limit = (CLOSEST * self.step) ** 2
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    cube = (key[0] + dx, key[1] + dy, key[2] + dz)
                    for o in self.filed.get(cube, []) + other.filed.get(cube, []):
                        if np.dot(o - q, o - q) < limit:
                            return True
        return False


class Patch:
    """One lattice grown from a seed: centres, normals, frames u (lists of (3,)) and lattice
    positions xy (lists of (2,), mm)."""

    def __init__(self, p0, n0, u0):
        self.c, self.n, self.u, self.xy = [p0], [n0], [u0], [np.zeros(2)]

    def __len__(self):
        return len(self.c)


def grow_patch(surface, lattice, spec, seed, taken):
    """The `Patch` grown breadth first from `seed` (point, normal, u) over `surface` (sdf) within
    `spec`, keeping clear of the centres `taken` (Cubes)."""
    step = lattice.length
    patch = Patch(*seed)
    mine = Cubes(step)
    mine.add(seed[0])
    queue = deque([((0, 0), 0)])
    seen = {(0, 0)}
    while queue:
        (i, j), k = queue.popleft()
        p, n, u = patch.c[k], patch.n[k], patch.u[k]
        v = np.cross(n, u)
        qs, fs = surface.closest(p + step * (lattice.offsets[:, :1] * u + lattice.offsets[:, 1:] * v))
        for (di, dj), off, q, f in zip(lattice.keys, lattice.offsets, qs, fs):
            key = (i + di, j + dj)
            if key in seen:
                continue
            seen.add(key)
            nq = surface.fn[f]
            if np.dot(nq, n) < 0.5 or not _selects(spec, q[None, :], nq[None, :])[0] or mine.crowds(q, taken):
                continue
            uq = u - np.dot(u, nq) * nq  # the parent's frame carried into this tangent plane
            norm = np.linalg.norm(uq)
            if norm < 1e-6:
                continue
            patch.c.append(q)
            patch.n.append(nq)
            patch.u.append(uq / norm)
            patch.xy.append(patch.xy[k] + step * off)
            mine.add(q)
            queue.append((key, len(patch) - 1))
    return patch


def margins(patch, points, step):
    """(low, high) room ((2,), mm) between the patch and the edge of the selected surface `points`
    ((k, 3)) along u and v."""
    from scipy.spatial import cKDTree

    c = np.array(patch.c)
    d, k = cKDTree(c).query(points, distance_upper_bound=COVERED * step)
    ok = np.isfinite(d)
    if not ok.any():
        return np.zeros(2), np.zeros(2)
    pts, k = points[ok], k[ok]
    rel = pts - c[k]
    u = np.array(patch.u)[k]
    v = np.cross(np.array(patch.n)[k], u)
    xy = np.array(patch.xy)[k] + np.column_stack([np.einsum("ij,ij->i", rel, u), np.einsum("ij,ij->i", rel, v)])
    lattice = np.array(patch.xy)
    return lattice.min(axis=0) - xy.min(axis=0), xy.max(axis=0) - lattice.max(axis=0)


def moved(surface, seed, shift):
    """The seed (point, normal, u) moved by `shift` ((2,), mm along u and v) and put back on the surface."""
    p0, n0, u0 = seed
    q, f = surface.closest((p0 + shift[0] * u0 + shift[1] * np.cross(n0, u0))[None, :])
    nq = surface.fn[f[0]]
    uq = u0 - np.dot(u0, nq) * nq
    return q[0], nq, uq / max(np.linalg.norm(uq), 1e-12)


def fitted(surface, lattice, spec, seed, taken, points):
    """The first patch of a selected region fitted to it: slid to one edge if another row or column
    would fit that way, then centred so that its margins match."""
    step = lattice.length
    patch = grow_patch(surface, lattice, spec, seed, taken)
    low, high = margins(patch, points, step)
    if np.any(low + high >= step):
        seed = moved(surface, seed, np.where(low + high >= step, -low + 0.02 * step, 0.0))
        patch = grow_patch(surface, lattice, spec, seed, taken)
        low, high = margins(patch, points, step)
    shift = np.clip((high - low) / 2.0, -step / 2.0, step / 2.0)
    if np.any(np.abs(shift) > 0.02 * step):
        candidate = grow_patch(surface, lattice, spec, moved(surface, seed, shift), taken)
        if len(candidate) >= len(patch):
            patch = candidate
    return patch


def grow(mesh, surface, shape, size, gap, spec, seed, max_seeds=64):
    """Cells of `shape` and `size` (mm) `gap` apart grown as lattices over `mesh` (trimesh, mm;
    `surface` its sdf.SignedDistance) within the selection `spec`, from up to `max_seeds` seeds.

    Returns centres (n, 3), normals (n, 3), orientations u (n, 3).
    """
    import trimesh
    from scipy.spatial import cKDTree

    lattice = steps(shape, size, gap)
    step = lattice.length
    dense, faces = trimesh.sample.sample_surface(mesh, int(mesh.area / (step / 3.0) ** 2) + 500, seed=seed)
    dense_n = mesh.face_normals[faces]
    todo = _selects(spec, dense, dense_n)  # the surface not yet covered
    centres, normals, frames = [], [], []
    taken = Cubes(step)
    for round_ in range(max_seeds):
        if not todo.any():
            break
        idx = np.nonzero(todo)[0]
        # the first seed: the selected point nearest the selection's centroid; later ones: the
        # first point not yet covered
        pick = idx[np.argmin(np.linalg.norm(dense[idx] - dense[idx].mean(axis=0), axis=1))] if not centres else idx[0]
        seed_ = (dense[pick], dense_n[pick], _frame(dense_n[pick])[0])
        if spec and round_ == 0:
            patch = fitted(surface, lattice, spec, seed_, taken, dense[todo])
        else:
            patch = grow_patch(surface, lattice, spec, seed_, taken)
        if len(patch) == 1 and any(np.dot(o - patch.c[0], o - patch.c[0]) < (CLOSEST * step) ** 2
                                   for o in centres):
            todo[pick] = False
            continue
        for q, nq, uq in zip(patch.c, patch.n, patch.u):
            centres.append(q)
            normals.append(nq)
            frames.append(uq)
            taken.add(q)
        d, _ = cKDTree(np.array(centres)).query(dense[todo], distance_upper_bound=COVERED * step)
        todo[np.nonzero(todo)[0][np.isfinite(d)]] = False
        todo[pick] = False
    if not centres:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3))
    return np.array(centres), np.array(normals), np.array(frames)
