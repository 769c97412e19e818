"""Closed surfaces where a sampled field crosses a level: marching cubes in bulk (numpy).

The field is sampled on a cubic lattice, nodes at lo + i h. Each cube is cut by polygons with one
vertex per cut lattice edge, so neighbouring cubes share their vertices. A cube face whose
diagonal corners are inside and its other two outside (the ambiguous case) is cut the same way
from both cubes that share it, each inside corner cut off on its own, so the polygons close up
across every face; and each polygon is fanned into triangles from a vertex whose chords cross the
cube's inside, never along a face (where a neighbour's triangle could use the same pair of
vertices). The result is a closed, consistently wound 2-manifold (the lattice's border counts as
outside).

Marching tetrahedra on a body-centred lattice (manifold3d's own level set) cut each cube into
twelve tetrahedra, about three times the triangles, two thirds of which a simplification then
took out again (on the bunny's offsets that was most of the shell's time); manifold3d's level set
also asks a Python callback for every node.
"""

import numpy as np

#: A cube's corners: bit k of the corner's number is its offset along axis k.
CORNERS = np.array([[c & 1, c >> 1 & 1, c >> 2 & 1] for c in range(8)])
#: A cube's twelve edges, as (corner, corner) whose numbers differ in one bit.
EDGES = tuple((a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1)
_EDGE_NO = {e: k for k, e in enumerate(EDGES)}


def _edge(a, b):
    return _EDGE_NO[(min(a, b), max(a, b))]


def _faces():
    """The cube's six faces, each its four corners counter-clockwise seen from outside."""
    faces = []
    for axis in range(3):
        u, v = [k for k in range(3) if k != axis]
        for side in (0, 1):
            ring = []
            for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                corner = np.zeros(3, dtype=int)
                corner[axis], corner[u], corner[v] = side, du, dv
                ring.append(int(corner @ (1, 2, 4)))
            # (u, v) turns about +axis when u comes before v (cyclically): outward on side 1
            if ((v - u) % 3 == 1) != (side == 1):
                ring = ring[::-1]
            faces.append(ring)
    return faces


FACES = _faces()
_FACE_EDGES = [{_edge(ring[i], ring[(i + 1) % 4]) for i in range(4)} for ring in FACES]


def _on_one_face(a, b):
    return any(a in edges and b in edges for edges in _FACE_EDGES)


def _loops(code):
    """The closed loops (lists of local edge numbers) that cut a cube whose corners inside are the
    set bits of `code`: on each face, a segment from the edge where the boundary (walked counter-
    clockwise from outside) leaves a run of inside corners to the edge where it entered that run."""
    inside = [code >> c & 1 for c in range(8)]
    after = {}
    for ring in FACES:
        for i in range(4):
            a, b = ring[i], ring[(i + 1) % 4]
            if inside[a] and not inside[b]:
                j = i
                while inside[ring[(j - 1) % 4]]:
                    j -= 1
                after[_edge(a, b)] = _edge(ring[(j - 1) % 4], ring[j % 4])
    loops, seen = [], set()
    for start in after:
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        while after[loop[-1]] != start:
            loop.append(after[loop[-1]])
            seen.add(loop[-1])
        loops.append(loop)
    return loops


def _table():
    """(256, k, 3) local edge numbers of each inside/outside code's triangles (-1: none), wound
    so their normals point outward (from inside corners to outside ones)."""
    table = []
    for code in range(256):
        tris = []
        for loop in _loops(code):
            for r in range(len(loop)):
                turned = loop[r:] + loop[:r]
                if not any(_on_one_face(turned[0], turned[k]) for k in range(2, len(turned) - 1)):
                    break
            else:  # (every loop of the 256 codes has such a vertex)
                raise AssertionError("no fan for code %d" % code)
            tris += [(turned[0], turned[k], turned[k + 1]) for k in range(1, len(turned) - 1)]
        table.append(tris)
    # the winding of all by one case: corner 0 alone inside, its triangle must face away from it
    mids = np.array([CORNERS[list(EDGES[e])].mean(axis=0) for e in table[1][0]])
    if np.dot(np.cross(mids[1] - mids[0], mids[2] - mids[0]), mids.mean(axis=0) - CORNERS[0]) < 0:
        table = [[t[::-1] for t in tris] for tris in table]
    out = np.full((256, max(len(t) for t in table), 3), -1, dtype=np.int64)
    for code, tris in enumerate(table):
        if tris:
            out[code, :len(tris)] = tris
    return out


TABLE = _table()


def level_set(values, lo, h, level):
    """The closed surface where a field sampled on the lattice equals `level`.

    Parameters
    ----------
    values : (nx, ny, nz) float, the field at the nodes lo + i h
    lo : (3,) float, mm
    h : float, lattice spacing, mm
    level : float; the inside is where the field exceeds it

    Returns
    -------
    vertices : (k, 3) float64, mm, each on a cut lattice edge (interpolated linearly)
    faces : (m, 3) int64, wound counter-clockwise seen from outside
    """
    values = np.asarray(values)
    lo = np.asarray(lo, dtype=np.float64)
    inside = _inside(values, level)
    shape = np.array(values.shape)
    # one vertex per cut lattice edge, numbered per axis
    numbers, points, count = [], [], 0
    for axis in range(3):
        low = tuple(slice(0, -1) if k == axis else slice(None) for k in range(3))
        high = tuple(slice(1, None) if k == axis else slice(None) for k in range(3))
        cut = np.nonzero(inside[low] != inside[high])
        number = np.full(inside[low].shape, -1, dtype=np.int64)
        number[cut] = count + np.arange(len(cut[0]))
        count += len(cut[0])
        fa = values[low][cut].astype(np.float64) - level
        fb = values[high][cut].astype(np.float64) - level
        at = np.column_stack(cut).astype(np.float64)
        # clamped off the nodes: a node exactly at the level would put two vertices on it (and
        # a node of the border, outside whatever its value, can hold the same value as its
        # neighbour: halfway)
        step = np.divide(fa, fa - fb, out=np.full(len(fa), 0.5), where=fa != fb)
        at[:, axis] += np.clip(step, 0.01, 0.99)
        numbers.append(number)
        points.append(lo + at * h)
    code = np.zeros(tuple(shape - 1), dtype=np.uint8)
    for c, (dx, dy, dz) in enumerate(CORNERS):
        code |= inside[dx:shape[0] - 1 + dx, dy:shape[1] - 1 + dy, dz:shape[2] - 1 + dz].astype(np.uint8) << c
    cut = (code != 0) & (code != 255)
    cubes = np.argwhere(cut)
    if not len(cubes):
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    # each cut cube's twelve edges' vertex numbers
    local = np.empty((len(cubes), 12), dtype=np.int64)
    for k, (a, b) in enumerate(EDGES):
        axis = int(np.argmax(CORNERS[b] - CORNERS[a]))
        at = cubes + CORNERS[a]
        local[:, k] = numbers[axis][at[:, 0], at[:, 1], at[:, 2]]
    tris = TABLE[code[cut]]
    cube, slot = np.nonzero(tris[:, :, 0] >= 0)
    faces = np.take_along_axis(local[cube], tris[cube, slot], axis=1)
    return np.concatenate(points), faces


def _inside(values, level):
    """Where the field exceeds `level`, the lattice's border counted as outside (so the surface
    closes on a box that cuts the solid)."""
    flags = values > level
    for k in range(3):
        index = [slice(None)] * 3
        for end in (0, -1):
            index[k] = end
            flags[tuple(index)] = False
    return flags
