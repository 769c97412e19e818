"""Closed surfaces where a sampled field crosses a level: marching tetrahedra in bulk (numpy).

The field is sampled on a body-centred cubic lattice (the sampling manifold3d's own level set
uses): corner nodes A at lo + i h and centre nodes B at lo + (j - 1/2) h. Its tetrahedra each
join one A-A edge to the B-B edge across it; every tetrahedron is cut by one triangle or a quad,
with one vertex per cut lattice edge, so neighbouring tetrahedra share their vertices and the
result is a closed 2-manifold (the lattice's border counts as outside). manifold3d's level set
asks a Python callback for each node instead (about a million calls per offset of a 60 mm model),
which cost more than the rest of the shell.
"""

import numpy as np

# a tetrahedron's nodes: 0, 1 the A-A edge; 2, 3 the B-B edge. Its edges, by local number:
EDGES = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
# B-node offsets (in B indices, along the two axes across the A-A edge) of the four tetrahedra
# around an A-A edge, in turn
AROUND = ((0, 0), (1, 0), (1, 1), (0, 1))


def _table():
    """For each of the 16 inside/outside codes of a tetrahedron (bit n set: node n inside), its
    triangles as local edge numbers, wound so the normal points outward (from inside nodes to
    outside ones) on a positively oriented tetrahedron."""
    ref = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)  # det > 0
    edge_no = {e: k for k, e in enumerate(EDGES)}

    def edge(u, v):
        return edge_no[(min(u, v), max(u, v))]

    mids = np.array([ref[list(e)].mean(axis=0) for e in EDGES])
    table = []
    for code in range(16):
        inside = [n for n in range(4) if code >> n & 1]
        outside = [n for n in range(4) if not code >> n & 1]
        if len(inside) in (1, 3):
            lone, others = (inside[0], outside) if len(inside) == 1 else (outside[0], inside)
            tris = [[edge(lone, o) for o in others]]
        elif len(inside) == 2:
            (a, b), (c, d) = inside, outside
            ac, ad, bd, bc = edge(a, c), edge(a, d), edge(b, d), edge(b, c)
            tris = [[ac, ad, bd], [ac, bd, bc]]
        else:
            tris = []
        if tris:
            p = mids[tris[0]]
            normal = np.cross(p[1] - p[0], p[2] - p[0])
            if np.dot(normal, ref[outside[0]] - ref[inside[0]]) < 0:
                tris = [t[::-1] for t in tris]
        table.append(tris)
    return table


TABLE = _table()


def level_set(a_values, b_values, lo, h, level):
    """The closed surface where a field sampled on the lattice equals `level`.

    Parameters
    ----------
    a_values : (nx + 1, ny + 1, nz + 1) float, the field at the corner nodes lo + i h
    b_values : (nx + 2, ny + 2, nz + 2) float, the field at the centre nodes lo + (j - 1/2) h
    lo : (3,) float, mm
    h : float, lattice spacing, mm
    level : float; the inside is where the field exceeds it

    Returns
    -------
    vertices : (k, 3) float64, mm, each on a cut lattice edge (interpolated linearly)
    faces : (m, 3) int64, wound counter-clockwise seen from outside
    """
    a_values = np.asarray(a_values)
    b_values = np.asarray(b_values)
    lo = np.asarray(lo, dtype=np.float64)
    grid = _Numbering(np.array(a_values.shape), np.array(b_values.shape))
    inside = (_inside(a_values, level), _inside(b_values, level))
    faces, edge_ids, points = [], [], []
    for axis in range(3):
        for turn in range(4):
            _cut_tetrahedra(axis, turn, inside, (a_values, b_values), level, lo, h, grid, faces, edge_ids, points)
    if not faces:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    # one vertex per cut lattice edge (shared by every tetrahedron around that edge)
    edge_ids = np.concatenate(edge_ids)
    unique_ids, first = np.unique(edge_ids, return_index=True)
    vertices = np.concatenate(points)[first]
    faces = np.searchsorted(unique_ids, np.concatenate(faces))
    return vertices, faces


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


class _Numbering:
    """Global numbers of lattice edges: A-A by (A node, axis), B-B by (B node, axis), A-B by (A node,
    which of its 8 B neighbours); `na`, `nb` are the node counts per axis ((3,) each)."""

    def __init__(self, na, nb):
        self.na = na
        self.base_bb = 3 * int(na.prod())
        self.base_ab = self.base_bb + 3 * int(nb.prod())
        self.a_stride = np.array([na[1] * na[2], na[2], 1])
        self.b_stride = np.array([nb[1] * nb[2], nb[2], 1])

    def edge(self, n0, n1):
        return _edge_id(n0, n1, self.a_stride, self.b_stride, self.base_bb, self.base_ab)


def _cut_tetrahedra(axis, turn, inside, values, level, lo, h, grid, faces, edge_ids, points):
    """The triangles of the tetrahedra around the A-A edges along `axis` whose two B nodes are the
    `turn`-th pair around it: appended to `faces` (by edge number), with each cut edge's number
    and point to `edge_ids` and `points`."""
    a_in, b_in = inside
    across = [k for k in range(3) if k != axis]
    span = grid.na.copy()
    span[axis] -= 1  # A-A edges start at these A nodes
    e = np.zeros(3, dtype=int)
    e[axis] = 1

    def window(flags, off):
        return flags[tuple(slice(off[k], off[k] + span[k]) for k in range(3))]

    o2, o3 = e.copy(), e.copy()  # B index along the edge: its midpoint's, p + 1
    o2[across] = AROUND[turn]
    o3[across] = AROUND[(turn + 1) % 4]
    code = (window(a_in, np.zeros(3, dtype=int)).astype(np.uint8) | window(a_in, e).astype(np.uint8) << 1
            | window(b_in, o2).astype(np.uint8) << 2 | window(b_in, o3).astype(np.uint8) << 3)
    cut = (code != 0) & (code != 15)
    p = np.argwhere(cut)
    if not len(p):
        return
    code = code[cut]
    nodes = [(0, p), (0, p + e), (1, p + o2), (1, p + o3)]  # (0 = A / 1 = B, indices)
    # each node's position and field, once for the six edges
    pos = [_position(kind, idx, lo, h) for kind, idx in nodes]
    field = [_value(node, *values) - level for node in nodes]
    # the lattice is translation invariant: one orientation for all tetrahedra of this turn
    positive = np.linalg.det(np.array([pos[n][0] - pos[0][0] for n in (1, 2, 3)])) > 0
    tet_ids = np.empty((len(p), 6), dtype=np.int64)
    for k, (u, v) in enumerate(EDGES):
        tet_ids[:, k] = grid.edge(nodes[u], nodes[v])
        fu, fv = field[u], field[v]
        crossed = (fu > 0) != (fv > 0)
        pu, pv = pos[u][crossed], pos[v][crossed]
        # clamped off the nodes: a node exactly at the level would put two vertices on it
        s = np.clip(fu[crossed] / (fu[crossed] - fv[crossed]), 0.01, 0.99)[:, None]
        edge_ids.append(tet_ids[crossed, k])
        points.append(pu + (pv - pu) * s)
    for c in np.unique(code):
        rows = code == c
        for tri in TABLE[c]:
            faces.append(tet_ids[rows][:, tri if positive else tri[::-1]])


def _position(kind, index, lo, h):
    return lo + (np.asarray(index, dtype=np.float64) - 0.5 * kind) * h


def _value(node, a_values, b_values):
    kind, idx = node
    grid = a_values if kind == 0 else b_values
    return grid[idx[:, 0], idx[:, 1], idx[:, 2]].astype(np.float64)


def _edge_id(nu, nv, a_stride, b_stride, base_bb, base_ab):
    (ku, iu), (kv, iv) = nu, nv
    if ku == kv:  # along an axis
        axis = int(np.argmax(np.abs(iv[0] - iu[0])))
        low = np.minimum(iu, iv)
        if ku == 0:
            return (low @ a_stride) * 3 + axis
        return base_bb + (low @ b_stride) * 3 + axis
    (ia, ib) = (iu, iv) if ku == 0 else (iv, iu)
    d = ib - ia  # each 0 or 1: B node j lies at A node j - 1/2
    return base_ab + (ia @ a_stride) * 8 + d[:, 0] + 2 * d[:, 1] + 4 * d[:, 2]
