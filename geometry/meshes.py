"""Conversions between trimesh meshes and manifold3d solids, and small mesh helpers.

manifold3d does the booleans, slices and volumes; trimesh does general file input and output.
trimesh is imported only where it is used: it costs ~75 MB of memory, which the injection engine
(STL and 3MF of our own bundles, read here with numpy) does without.
"""

import struct

import numpy as np

try:
    import manifold3d
except ImportError as exc:  # fail at use, not at import
    manifold3d = None
    _MANIFOLD_ERROR = exc


def edge_keys(faces):
    """(m, 3) int64 keys of the edges (k, k + 1) of faces (m, 3) (vertex numbers under 2^31): the
    same for both faces of an edge, and in the order of the edges' sorted ends (one int64 per
    edge: a 1-d sort, unique or isin is ~10-30x faster than on rows)."""
    faces = np.asarray(faces, dtype=np.int64)
    ends = np.sort(np.stack([faces, np.roll(faces, -1, axis=1)], axis=2), axis=2)
    return ends[..., 0] << 32 | ends[..., 1]


def _require_manifold():
    if manifold3d is None:
        raise ImportError("manifold3d is required for this operation: %s" % _MANIFOLD_ERROR)
    return manifold3d


def to_manifold(mesh):
    """trimesh.Trimesh (or a (vertices, faces) pair) -> manifold3d.Manifold.

    Raises ValueError if it is not a closed, manifold solid.
    """
    m3 = _require_manifold()
    verts, faces = mesh if isinstance(mesh, tuple) else (mesh.vertices, mesh.faces)
    verts = np.array(verts, dtype=np.float32)
    faces = np.array(faces, dtype=np.uint32)
    solid = m3.Manifold(m3.Mesh(vert_properties=verts, tri_verts=faces))
    status = solid.status()
    if status != m3.Error.NoError:
        raise ValueError("mesh is not a closed, manifold solid (%s)" % status.name)
    return solid


def to_trimesh(solid):
    """manifold3d.Manifold -> trimesh.Trimesh (vertices in the manifold's units)."""
    mesh = solid.to_mesh()
    verts = np.array(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.array(mesh.tri_verts, dtype=np.int64)
    import trimesh

    return trimesh.Trimesh(verts, faces, process=False)


def read_stl(path):
    """(vertices (n, 3) float, faces (m, 3) int) of a binary or ASCII STL, duplicate corners merged."""
    return _weld(stl_triangles(path).reshape(-1, 3))


def stl_triangles(path):
    """(m, 3, 3) float: the corners of each triangle of a binary or ASCII STL, mm, as stored."""
    with open(path, "rb") as handle:
        data = handle.read()
    if len(data) >= 84:
        (count,) = struct.unpack_from("<I", data, 80)
        if 84 + 50 * count == len(data):
            rec = np.frombuffer(data, dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]),
                                count=count, offset=84)
            return rec["v"].astype(np.float64)
    text = data.decode("ascii", "replace")
    if "vertex" not in text:
        raise ValueError("%s is not an STL file" % path)
    nums = [line.split()[1:4] for line in text.splitlines() if line.strip().startswith("vertex")]
    corners = np.array(nums, dtype=np.float64)
    if len(corners) % 3:
        raise ValueError("%s is a broken ASCII STL" % path)
    return corners.reshape(-1, 3, 3)


def section_segments(triangles, z, spans=None):
    """(k, 2, 2) float: the segments (XY, mm) where the plane at height `z` cuts the (m, 3, 3)
    `triangles`; together they are the outline of a closed surface's cross-section there. A corner
    on the plane counts as below it, so each cut triangle gives one segment. `spans`: the
    triangles' (lowest, highest) corner heights, ((m,), (m,)), for many planes through one mesh."""
    lo, hi = spans if spans is not None else (triangles[:, :, 2].min(axis=1), triangles[:, :, 2].max(axis=1))
    tri = triangles[np.nonzero((lo <= z) & (hi > z))[0]]
    a, b, c, _ = split_corners(tri, tri[:, :, 2] <= z)
    return np.stack(cut_points(a, b, c, z), axis=1)[:, :, :2]


def split_corners(triangles, under):
    """The corners of (m, 3, 3) `triangles` that a plane cuts, each with `under` (m, 3) bool its
    corners below the plane: (a, b, c, a_under), a (m, 3) the corner alone on its side, b and c
    the others in the triangle's order (so a, b, c keeps its orientation), a_under (m,) bool."""
    a_under = under.sum(axis=1) == 1
    lone = np.argmax(under == a_under[:, None], axis=1)
    at = np.arange(len(triangles))
    return triangles[at, lone], triangles[at, (lone + 1) % 3], triangles[at, (lone + 2) % 3], a_under


def cut_points(a, b, c, z):
    """Where the edges a-b and a-c (each (m, 3), a on the other side of the plane) meet the planes
    at heights `z` (a number, or (m,)): two (m, 3) arrays."""
    return tuple(a + ((z - a[:, 2]) / (q[:, 2] - a[:, 2]))[:, None] * (q - a) for q in (b, c))


def _weld(corners):
    """(vertices (n, 3), faces (m, 3) int64) from (3m, 3) triangle corners, equal corners merged:
    the result of np.unique(corners, axis=0, return_inverse=True), by a lexical sort on the three
    columns (np.unique's row sort is several times slower on the half-million corners of a body)."""
    corners = np.asarray(corners)
    if len(corners) == 0:
        return corners.reshape(0, 3), np.zeros((0, 3), dtype=np.int64)
    order = np.lexsort((corners[:, 2], corners[:, 1], corners[:, 0]))
    ranked = corners[order]
    new = np.empty(len(ranked), dtype=bool)
    new[0] = True
    np.any(ranked[1:] != ranked[:-1], axis=1, out=new[1:])
    inverse = np.empty(len(ranked), dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    return ranked[new], inverse.reshape(-1, 3)


def prism(polygon, z0, z1):
    """Vertical prism over the shapely `polygon` (mm) from z0 to z1 (mm), as a Manifold."""
    m3 = _require_manifold()
    from shapely.geometry.polygon import orient

    # outer ring counter-clockwise, holes clockwise: read by the positive winding rule that
    # CrossSection's constructor applies in manifold3d 3.x and 4.x alike (3.x took a fill rule,
    # 4.0 dropped it), a valid polygon's holes stay holes
    polygon = orient(polygon, 1.0)
    rings = [np.asarray(polygon.exterior.coords)[:-1]]
    rings += [np.asarray(r.coords)[:-1] for r in polygon.interiors]
    section = m3.CrossSection([r.astype(np.float64) for r in rings])
    return m3.Manifold.extrude(section, z1 - z0).translate([0.0, 0.0, z0])


def section_polygons(solid, z):
    """Cross-section of the Manifold `solid` at height `z` (mm) as a shapely (Multi)Polygon."""
    import shapely

    rings = solid.slice(z).to_polygons()
    if not rings:
        return shapely.Polygon()
    if len(rings) == 1 and len(rings[0]) >= 3:  # the common case: one outline, nothing to rebuild
        poly = shapely.Polygon(rings[0])
        if poly.is_valid:
            return poly
    polys = [shapely.Polygon(r) for r in rings if len(r) >= 3]
    # EvenOdd: outer rings and holes alike come back as rings; symmetric difference rebuilds them
    result = shapely.Polygon()
    for p in polys:
        if p.is_valid:
            result = result.symmetric_difference(p)
        else:
            result = result.symmetric_difference(p.buffer(0))
    return result


def face_parts(verts, tris):
    """(count, (m,) face labels, (count,) signed volumes) of the connected surfaces of the triangle
    mesh verts (n, 3), tris (m, 3); a void's surface has a negative volume."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    edges = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]]])
    graph = coo_matrix((np.ones(len(edges), dtype=np.int8), (edges[:, 0], edges[:, 1])), shape=(len(verts),) * 2)
    count, label = connected_components(graph, directed=False)
    face_label = label[tris[:, 0]]
    tri = np.asarray(verts, dtype=np.float64)[tris]
    volume = np.bincount(face_label, np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0,
                         minlength=count)
    return count, face_label, volume


def _components(solid):
    """(verts (n, 3) float32, tris (m, 3), count, face labels (m,), volumes (count,)) of a
    Manifold's connected surfaces (`face_parts`; vertices split for properties merged)."""
    mesh = solid.to_mesh()
    verts = np.asarray(mesh.vert_properties, dtype=np.float32)[:, :3]
    tris = np.asarray(mesh.tri_verts, dtype=np.int64)
    if not len(tris):
        return verts, tris, 0, np.zeros(0, dtype=np.int64), np.zeros(0)
    canon = np.arange(len(verts))
    canon[np.asarray(mesh.merge_from_vert, dtype=np.int64)] = np.asarray(mesh.merge_to_vert, dtype=np.int64)
    tris = canon[tris]
    return (verts, tris) + face_parts(verts, tris)


def part_boxes(solid):
    """((k, 6) bounding boxes (min xyz, max xyz), (k,) volumes) of the connected surfaces of a
    Manifold, as `parts` would give them, without making a Manifold of each."""
    verts, tris, count, face_label, volume = _components(solid)
    used = np.unique(face_label)
    tri = verts[tris].astype(np.float64)
    lo = np.full((count, 3), np.inf)
    hi = np.full((count, 3), -np.inf)
    for k in range(3):
        np.minimum.at(lo, face_label, tri[:, k])
        np.maximum.at(hi, face_label, tri[:, k])
    return np.hstack([lo[used], hi[used]]), volume[used]


def parts(solid):
    """The connected surfaces of a manifold3d.Manifold, each a Manifold; a void's surface comes
    back on its own, with negative volume.

    This is what Manifold.decompose() meant up to manifold3d 3.x (4.0 keeps each void with the
    solid around it), in time linear in the triangles (decompose took seconds for a few hundred
    cells clipped together); one meaning whatever manifold3d is installed."""
    m3 = _require_manifold()
    # (vertices split for properties are one point: merged before finding the parts)
    verts, tris, count, face_label, _ = _components(solid)
    if not len(tris):
        return []
    order = np.argsort(face_label, kind="stable")
    bounds = np.searchsorted(face_label[order], np.arange(count + 1))
    out = []
    for k in range(count):
        faces = tris[order[bounds[k]:bounds[k + 1]]]
        if not len(faces):
            continue  # a vertex no triangle uses
        used, local = np.unique(faces, return_inverse=True)
        out.append(m3.Manifold(m3.Mesh(vert_properties=verts[used], tri_verts=local.reshape(-1, 3).astype(np.uint32))))
    return out
