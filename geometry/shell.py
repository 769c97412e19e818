"""The paper's shell: offsets of the model surface M by signed-distance level sets.

M' = M offset outward by the cell depth (the cells lie between M and M'); the printed wall spans
from M offset inward by the screen to M' offset outward by the screen, and the inside is hollow.
Offsets are level sets of one signed-distance lattice (sides from winding numbers, so overlapping
parts count as their union), with their vertices moved onto the exact offsets and faces split where
they stray; so they stay valid in concave and high-curvature regions where moving vertices along
normals self-intersects.
"""

import gc
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .levelset import level_set
from .meshes import _require_manifold, edge_keys, face_parts, to_manifold, to_trimesh
from .sdf import THREADS, SignedDistance
from .winding import grid_winding


#: Faces of each offset measured for the deviation and screen figures: as many drawn at random
#: as bent most.
MEASURED = 10000
#: The lattice's spacing, in `grid`s: a cubic lattice 0.8 grid apart has about the nodes of a
#: body-centred one `grid` apart (what the offsets were sampled on before), and follows as fine
#: a detail.
SPACING = 0.8
#: Largest sag (mm) of an offset's edge across a crease before it is split.
CREASE_SAG = 0.025
#: Shift of the lattice from the model's box, in spacings (see make_shell).
LATTICE_SHIFT = 0.3183


@dataclass
class Shell:
    wall: object            # manifold3d.Manifold: the printed wall, from M - screen to M' + screen
    outer: object           # manifold3d.Manifold: M', M offset by the cell depth
    deviation: dict         # {"wall", "outer"}: |distance - requested| over surface samples, mm;
                            # "screens": {"outer", "inner"}: the thinnest screen found, mm
    grid: float             # grid spacing, mm
    overlap: int = 0        # lattice nodes inside two parts of the model at once (its surface
                            # passes through itself); 0 for a clean model


class _Grid:
    """Signed distance on a cubic lattice over a box: nodes lo + i h (i = 0..counts)."""

    def __init__(self, sd, lo, counts, h, band, inner_band=None):
        self.lo = np.asarray(lo, dtype=np.float64)
        self.h = float(h)
        self.counts = np.asarray(counts)
        axes = [self.lo[k] + np.arange(n + 1) * self.h for k, n in enumerate(self.counts)]
        # (overlap: lattice nodes inside more than one part of a self-overlapping model)
        self.values, self.overlap = banded_distance(sd, axes, band, inner_band)

    def level_set(self, level, box=None):
        """(vertices (k, 3), faces (m, 3)) of the closed surface where the distance is `level`
        (mm, positive inside), from the lattice nodes covering `box` ((2, 3) mm) plus two."""
        lo_i, hi_i = np.zeros(3, dtype=int), self.counts.copy()
        if box is not None:
            lo_i = np.clip(np.floor((np.asarray(box[0]) - self.lo) / self.h).astype(int) - 2, 0, self.counts)
            hi_i = np.clip(np.ceil((np.asarray(box[1]) - self.lo) / self.h).astype(int) + 2, 0, self.counts)
        values = self.values[tuple(slice(l, u + 1) for l, u in zip(lo_i, hi_i))]
        return level_set(values, self.lo + lo_i * self.h, self.h, level)


def banded_distance(sd, axes, band, inner_band=None):
    """The signed distance (mm, positive inside, float32) at the nodes of the lattice with
    coordinates `axes` (three (k,) arrays, equal steps), exact within `band` of the surface outside
    and `inner_band` inside (default: the same), +-band beyond; and how many nodes lie inside two
    parts of the model at once (its surface passes through itself). Sides from winding numbers.
    `sd`: the model's SignedDistance."""
    shape, pts, inside, overlap = _sides(sd, axes)
    return _band_sdf(sd, pts, shape, inside, band, inner_band).reshape(shape).astype(np.float32), overlap


def deeper_than(sd, axes, depth):
    """(shape) bool: the nodes of the lattice with coordinates `axes` that lie inside the model
    more than `depth` mm from its surface. Exact distances only where the cheap estimate
    (`_approx_distance`) cannot tell, within a node and a half of `depth`."""
    shape, pts, inside, _ = _sides(sd, axes)
    h = pts.h
    approx = _approx_distance(sd, pts.origin, h, shape)
    out = inside & (approx > depth)
    unsure = np.flatnonzero(inside & (np.abs(approx - depth) <= 1.5 * h))
    out[unsure] = sd.unsigned(pts[unsure]) > depth
    return out.reshape(shape)


class Nodes:
    """The coordinates (mm) of a lattice's nodes (the lattice on `axes`, in C order), computed for
    the nodes asked: `nodes[mask or flat indices]` -> (k, 3). (A full array of them was 8-13 MB per
    lattice, and three times that while it was made.)"""

    def __init__(self, axes):
        self.axes = [np.asarray(a, dtype=np.float64) for a in axes]
        self.shape = tuple(len(a) for a in self.axes)
        self.origin = np.array([a[0] for a in self.axes])
        self.h = float(self.axes[2][1] - self.axes[2][0])

    def __len__(self):
        return int(np.prod(self.shape))

    def __getitem__(self, which):
        which = np.asarray(which)
        idx = np.flatnonzero(which) if which.dtype == bool else which.reshape(-1)
        i, j, k = np.unravel_index(idx, self.shape)
        return np.column_stack([self.axes[0][i], self.axes[1][j], self.axes[2][k]])


def _sides(sd, axes):
    """(shape, `Nodes`, (n,) inside, nodes inside two parts) of the lattice on `axes`."""
    pts = Nodes(axes)
    shape = pts.shape
    winding, unsure = grid_winding(sd.v, sd.f, *axes)
    overlap = int(np.count_nonzero((winding > 1) & ~unsure[:, :, None]))
    inside = (winding > 0).ravel()
    unsure = np.broadcast_to(unsure[:, :, None], shape).ravel()
    if unsure.any():  # a ray through an edge: these columns take the closest face's side
        inside[unsure] = sd(pts[unsure]) > 0
    return shape, pts, inside, overlap


def _approx_distance(sd, origin, h, shape):
    """(n,) about how far (mm) each lattice node (spacing `h`, first node `origin`) lies from the
    surface: a Euclidean distance transform of the nodes that hold surface samples (within a node
    of the truth)."""
    marks = np.zeros(shape, dtype=bool)
    idx = np.round((sd.samples - origin) / h).astype(np.int64)
    ok = np.all((idx >= 0) & (idx < np.array(shape)), axis=1)
    marks[tuple(idx[ok].T)] = True
    return (ndimage.distance_transform_edt(~marks) * h).ravel()


def _band_sdf(sd, pts, shape, inside, band, inner_band=None):
    """Signed distance at the lattice's nodes (`pts`: its `Nodes`) within `band` of the surface
    outside and `inner_band` inside (default: the same); elsewhere only the side, as +-band. The side of each point is `inside` ((n,) bool, from
    winding numbers: right where parts of the model overlap), the distance the exact one.

    Which points are near comes from `_approx_distance`. Near points get exact distances from the
    closest-point search; farther outside ones, out to `band`, exact distances to the closest faces
    of the nearest near points (the offsets inside the model go no deeper than `inner_band`).
    """
    inner_band = band if inner_band is None else min(inner_band, band)
    h = pts.h
    approx = _approx_distance(sd, pts.origin, h, shape)
    core = approx <= inner_band + 1.5 * h
    side = np.where(inside, 1.0, -1.0)
    out = side * band
    near_pts = pts[core]
    q, core_face = sd.closest(near_pts)
    out[core] = side[core] * np.linalg.norm(near_pts - q, axis=1)
    exact = np.nonzero(~core & ~inside & (approx <= band + 1.5 * h))[0]
    if len(exact):
        # farther out, the closest triangle is one of those closest to the nearest core nodes
        # of the point and of its six neighbours: exact distances without a search, which is
        # slowest far from the surface
        face_of = np.full(len(pts), -1, dtype=np.int64)
        face_of[core] = core_face
        near = ndimage.distance_transform_edt(~core.reshape(shape), return_distances=False, return_indices=True)
        near = np.ravel_multi_index(tuple(near.reshape(3, -1)), shape)
        cell = np.array(np.unravel_index(exact, shape)).T
        cands = [face_of[near[exact]]]
        for axis in range(3):
            for step in (-1, 1):
                nb = cell.copy()
                nb[:, axis] = np.clip(nb[:, axis] + step, 0, shape[axis] - 1)
                cands.append(face_of[near[np.ravel_multi_index(tuple(nb.T), shape)]])
        out[exact] = -sd.distance_to_faces(pts[exact], np.column_stack(cands))
    return out


def make_shell(mesh, depth, screen, grid=1.0, surface=None, cells=None):
    """Build the shell of a closed mesh (trimesh.Trimesh, mm).

    Parameters
    ----------
    depth : float
      Cell depth H_cell, mm: M' = M offset outward by `depth`.
    screen : float
      Screen thickness H_os, mm, on both sides of the cells.
    grid : float
      The offsets' resolution, mm (how fine a detail they follow; the signed-distance lattice is
      `SPACING` grid apart); time and triangle count grow as it shrinks.
    surface : sdf.SignedDistance of `mesh`, if the caller has one (it is built otherwise).
    cells : ((k, 3) points, radius) in mm, where the cells' outer ends will be, if known: M' only
      bounds cells (it is not printed elsewhere), so it is refined, and the outer screen measured,
      only within `radius` of them.
    """
    m3 = _require_manifold()
    # a trimesh mesh is a reference cycle (it and its ray, nearest and permutate helpers): one the
    # caller dropped keeps its cached arrays (about 40 MB for the bunny's) until the cycle collector
    # happens to run; collected here, before the design's highest memory, not maybe after it
    gc.collect()
    sd = surface or SignedDistance(mesh)
    # a lattice node exactly on an offset (a flat face on the model's box, at a round offset)
    # would leave a dent that folds when the vertices go onto the offset: the lattice is shifted
    # off round multiples of the spacing
    h = SPACING * grid
    pad = depth + screen + (2 + LATTICE_SHIFT) * h
    lo = mesh.bounds[0] - pad
    counts = np.ceil((mesh.bounds[1] + pad - lo) / h).astype(int)
    g = _Grid(sd, lo, counts, h, band=depth + screen + 2 * h, inner_band=screen + 2 * h)
    near = None
    if cells is not None:
        from scipy.spatial import cKDTree

        tree, radius = cKDTree(np.asarray(cells[0], dtype=np.float64).reshape(-1, 3)), float(cells[1])
        near = lambda x: np.isfinite(tree.query(x, distance_upper_bound=radius)[0])  # noqa: E731
    # the screens thin where a flat face strays from its offset toward the screen's other side:
    # M' bulging out (over concave regions of the model), the outer screen's surface dipping in
    # (over convex ones), the inner offset bulging toward M (in concave corners). Each is split
    # where it strays more than CREASE_SAG, so the outer screen keeps screen - 2 CREASE_SAG
    # over the cells (0.55 of 0.6 mm), the inner one screen - CREASE_SAG, where the splits reach.
    # on threads: the closest-point search and numpy let go of the interpreter, so one offset's
    # projections run while another's mesh is made (on two cores the shell 0.3 s sooner)
    with ThreadPoolExecutor(min(3, THREADS)) as pool:
        jobs = [pool.submit(_offset, mesh, sd, g, -depth, where=near, surface=True),
                pool.submit(_offset, mesh, sd, g, -(depth + screen), where=near, stray=-1, surface=True),
                pool.submit(_offset, mesh, sd, g, screen)]
        outer, outer_screen = jobs[0].result(), jobs[1].result()
        # the outer screen's thinnest, measured while the inner offset is made: each surface's
        # points against the other (over the cells only), one after the other (memory)
        thinnest = pool.submit(lambda: [_nearest_to(pts if near is None else pts[near(pts)], to.surface)
                                        for pts, to in ((outer_screen.points, outer), (outer.points, outer_screen))])
        inner = jobs[2].result()
        thinnest = thinnest.result()
        outer.surface = outer_screen.surface = None
    _check(m3, "outer offset", outer.solid)
    dev = _deviation(depth, screen, outer, outer_screen, inner, thinnest)
    wall = _check(m3, "wall", outer_screen.solid - inner.solid)
    del outer_screen, inner
    return Shell(wall=wall, outer=outer.solid, deviation=dev, grid=grid, overlap=g.overlap)


def _check(m3, name, solid):
    if solid.status() != m3.Error.NoError or solid.is_empty():
        raise ValueError("the %s did not come out as a closed solid (%s)" % (name, solid.status().name))
    return solid


@dataclass
class _Offset:
    """An offset as `_offset` makes it: the solid, and where it was measured."""
    solid: object           # manifold3d.Manifold
    points: np.ndarray      # (n, 3) mm, where it is measured (see `_measured`)
    drawn: np.ndarray       # (n,) bool: the point was drawn at random (else: where it bends most)
    distance: np.ndarray    # (n,) mm, the points' unsigned distances to the model
    surface: tuple          # (verts (k, 3), faces (m, 3)) of the solid's surface, where asked for


def _offset(mesh, sd, g, level, where=None, stray=1, surface=False):
    """The offset of `mesh` at `level` (mm, negative outwards) from the lattice `g`, as an `_Offset`.

    Each vertex is moved onto the exact offset surface (the lattice's linear interpolation is off
    by up to a third of the spacing in creases, which would thin the screens there), then the
    solid is cleaned of voids and crumbs (where parts of a model overlap, the inner offset also
    keeps its distance to the buried faces). `where`: a mask of points, the only ones refined;
    `stray`: which way a face may not stray (`refine_creases`); `surface`: keep the surface's
    arrays (to measure against).
    """
    # an offset reaches at most |level| beyond the model's box (inward ones stay inside it)
    box = mesh.bounds + np.array([[-1.0], [1.0]]) * max(-level, 0.0)
    verts, faces = g.level_set(level, box)
    if not len(faces):
        if level > 0:
            raise ValueError("the model is too thin for its screens: nothing of it lies %.2f mm inside its "
                             "surface" % level)
        raise ValueError("the offset by %.2f mm is empty" % -level)
    # an offset farther than a lattice step lies wholly on its side of the model; nearer
    # ones take each point's side from its closest face
    side = np.sign(level) if abs(level) > g.h else None

    def project(points):
        return sd.project(points, level, directions=True, side=side)

    def height(points):
        if side is None:
            # near the model, how far the point lies from where it projects (a closest face's
            # side is not the union's where parts overlap: a buried face's would count as
            # straying, and the splits pulled the cow's inner offset toward its buried faces)
            on, out = project(points)
            return np.einsum("ij,ij->i", points - on, out)
        # (one search a point: the projection's second, for points moved away from the surface,
        # only places them, and the centroids tested are not placed)
        return level - side * sd.unsigned(points)

    verts, dirs = project(verts)
    verts, faces, dirs = refine_creases(verts, faces, dirs, project, height, where=where, stray=stray)
    points, drawn = _measured(verts, faces, dirs)
    try:
        solid, kept = _clean(verts, faces)
    except ValueError as exc:
        raise ValueError("the offset by %.2f mm: %s" % (-level, exc)) from None
    # (measured here, on the offset's thread: the unsigned search lets go of the interpreter)
    return _Offset(solid, points, drawn, sd.unsigned(points), kept if surface else None)


def _nearest_to(points, surface):
    """The least distance (mm) of (n, 3) points to the surface (verts, faces), or None for no points."""
    if not len(points):
        return None
    from types import SimpleNamespace

    search = SignedDistance(SimpleNamespace(vertices=surface[0], faces=surface[1]), signs=False)
    # (nanmin: a broken model's degenerate faces)
    return float(np.nanmin(search.unsigned(points)))


def _deviation(depth, screen, outer, outer_screen, inner, thinnest):
    """How far the shell's surfaces stray from their offsets and how thin its screens come out.

    The wall is the outer screen's surface and the inner offset's: each measured once, for its
    deviation and its screen (outer screen surface to M' over the cells, inner surface to M),
    unsigned (where parts of a model overlap, a closest face can point the wrong way, and the
    offsets' sides are known anyway). `outer`, `outer_screen`, `inner` are `_Offset`s; `thinnest`
    the outer screen's least thickness measured from each side (None: no points over the cells).
    """
    wall_err = np.concatenate([_off(outer_screen.distance, depth + screen), _off(inner.distance, screen)])
    dev = {"outer": _summary(_off(outer.distance, depth), outer.drawn),
           "wall": _summary(wall_err, np.concatenate([outer_screen.drawn, inner.drawn]))}
    # the outer screen is thinnest where M' bulges out or the outer screen's surface dips in
    dev["screens"] = {"outer": float(min([t for t in thinnest if t is not None], default=screen)),
                      "inner": float(np.nanmin(inner.distance))}
    return dev


def refine_creases(verts, faces, dirs, project, height, tol=CREASE_SAG, rounds=3, where=None, stray=1):
    """Split the faces of an offset surface that stray from it, with new vertices on it.

    Where an offset bends sharply (outward, over a concave region of the model; inward, around a
    concave edge), a flat face between vertices on the exact offset strays from it (an edge of
    length L whose ends' offset directions differ by theta sags about L / 2 tan(theta / 4)), and
    that sag thins a screen where the face strays outward (along the offset's direction, away
    from the model for outward offsets, toward it for inward ones). Faces with an edge sagging
    over half of `tol` (mm), whichever way the edge bends (on a saddle, a face across a convex
    bend can still stray outward: the rocker arm's inner screen thinned to 0.547 mm where only
    concave bends were looked at), get their centroid projected; where it lies more than `tol`
    outward of the offset (inward, for `stray` -1: the outer screen's surface thins it by dipping
    toward the model), the face's edges are halved at their projected midpoints, up to `rounds`
    times.
    Neighbours split 1-to-2 or 3 so the surface stays closed.

    verts (n, 3), faces (m, 3), dirs (n, 3) unit offset directions; `project` maps (k, 3) points
    to (points on the offset, their directions); `height` maps (k, 3) points to (k,) how far (mm)
    they lie outward of the offset; `where`, if given, maps (k, 3) points to a (k,)
    bool mask of where to refine. Returns (verts, faces, dirs).
    """
    todo = np.arange(len(faces))  # faces to look at: all, then those that came of a split
    for _ in range(rounds):
        nv = len(verts)
        maybe = todo[_face_sag(verts, faces[todo], dirs) > tol / 2.0]
        centroids = verts[faces[maybe]].mean(axis=1)
        if where is not None and len(maybe):
            keep = where(centroids)
            maybe, centroids = maybe[keep], centroids[keep]
        if not len(maybe):
            break
        far = stray * height(centroids) > tol  # strays the way it may not
        if not far.any():
            break
        # the edges of the straying faces are halved, in every face that has one of them
        keys = edge_keys(faces)
        split = np.unique(keys[maybe[far]])
        new_verts, new_dirs = project((verts[split >> 32] + verts[split & 0xFFFFFFFF]) / 2.0)
        at = np.minimum(np.searchsorted(split, keys), len(split) - 1)
        mids = np.where(split[at] == keys, nv + at, -1)
        verts, dirs = np.vstack([verts, new_verts]), np.vstack([dirs, new_dirs])
        kept = int(np.count_nonzero((mids < 0).all(axis=1)))
        faces = _split_faces(faces, mids)
        todo = np.arange(kept, len(faces))  # _split_faces puts the unsplit faces first
    return verts, faces, dirs


def _sag(verts, dirs, a, b):
    """(k,) how far (mm) the edges (a, b) stray from an offset surface through their ends, if it
    were a circular arc (a creased or saddle-shaped offset strays more), from the unit offset
    directions `dirs` at the ends: an edge of length L whose directions differ by theta sags
    L / 2 tan(theta / 4)."""
    theta = np.arccos(np.clip(np.einsum("ij,ij->i", dirs[a], dirs[b]), -1.0, 1.0))
    return np.linalg.norm(verts[a] - verts[b], axis=1) / 2.0 * np.tan(theta / 4.0)


def _face_sag(verts, faces, dirs):
    """(m,) the largest `_sag` of each face's three edges (faces (m, 3))."""
    return np.max([_sag(verts, dirs, faces[:, k], faces[:, (k + 1) % 3]) for k in range(3)], axis=0)


def _split_faces(faces, mids):
    """Faces (m, 3) with the midpoints (m, 3) of their edges (k, k + 1), -1 where not split:
    each split face becomes 2, 3 or 4 faces of the same winding."""
    cut = mids >= 0
    count = cut.sum(axis=1)
    # rotate each face so its split edges come first: one split -> edge 0; two -> edges 0, 1
    turn = np.zeros(len(faces), dtype=np.int64)
    turn[count == 1] = np.argmax(cut[count == 1], axis=1)
    two = count == 2
    turn[two] = (np.argmin(cut[two], axis=1) + 1) % 3  # the edge after the unsplit one
    order = (np.arange(3)[None, :] + turn[:, None]) % 3
    v = np.take_along_axis(faces, order, axis=1)
    m = np.take_along_axis(mids, order, axis=1)
    out = [faces[count == 0]]
    one = count == 1
    out += [np.column_stack([v[one, 0], m[one, 0], v[one, 2]]), np.column_stack([m[one, 0], v[one, 1], v[one, 2]])]
    out += [np.column_stack([m[two, 0], v[two, 1], m[two, 1]]), np.column_stack([v[two, 0], m[two, 0], m[two, 1]]),
            np.column_stack([v[two, 0], m[two, 1], v[two, 2]])]
    three = count == 3
    out += [np.column_stack([v[three, 0], m[three, 0], m[three, 2]]),
            np.column_stack([m[three, 0], v[three, 1], m[three, 1]]),
            np.column_stack([m[three, 2], m[three, 1], v[three, 2]]),
            np.column_stack([m[three, 0], m[three, 1], m[three, 2]])]
    return np.vstack(out)


def _clean(verts, faces, crumb=0.01):
    """The closed surface (verts (n, 3), faces (m, 3)) as a Manifold of its solid parts (volume
    above `crumb` of the largest), its voids dropped, and the (verts, faces) of what was kept. The
    parts are found on the arrays, so a clean offset (one part, the usual case) becomes a Manifold
    once."""
    _, face_label, volume = face_parts(verts, faces)
    solid = volume > 0
    if solid.any():
        keep = solid & (volume >= crumb * volume[solid].max())
        if not keep[np.unique(face_label)].all():
            used, faces = np.unique(faces[keep[face_label]], return_inverse=True)
            verts, faces = verts[used], faces.reshape(-1, 3)
    return to_manifold((verts, faces)), (verts, faces)


def _measured(verts, faces, dirs, count=MEASURED):
    """(points (n, 3), (n,) bool: drawn at random) where an offset surface (verts (v, 3), faces
    (f, 3), unit offset directions (v, 3)) is measured: the centroids of `count` faces drawn at
    random (for the typical error) and of the `count` faces whose edges bend most (for the worst:
    the vertices lie on the offset, a flat face strays most where it bends; on the bunny these
    find the worst of all faces where 40 000 random ones miss it)."""
    bend = _face_sag(verts, faces, dirs)
    drawn = np.random.default_rng(0).permutation(len(faces))[:count]
    bent = np.argsort(-bend, kind="stable")[:count]
    bent = bent[~np.isin(bent, drawn)]
    pick = np.concatenate([drawn, bent])
    return verts[faces[pick]].mean(axis=1), np.arange(len(pick)) < len(drawn)


def _off(d, distance):
    """How far (mm) points at distances `d` (signed or not) are from the offset at `distance`."""
    return np.abs(np.abs(d) - distance)


def _summary(err, drawn):
    """Worst of (n,) errors (mm), and the 99th percentile and mean of those `drawn` at random."""
    return {"max": float(err.max()), "p99": float(np.quantile(err[drawn], 0.99)), "mean": float(err[drawn].mean())}


def as_trimesh(solid):
    return to_trimesh(solid)
