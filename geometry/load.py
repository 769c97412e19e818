"""Load a model file and make it a closed solid in printer millimetres, saying what was repaired.

Real input is dirty: scans with holes (the Stanford bunny has five in its base), duplicate
vertices, several bodies, flipped faces. What can be repaired is, and each repair is reported;
what cannot is refused with the reason.
"""

import numpy as np

from .meshes import edge_keys, parts, to_manifold, to_trimesh

FORMATS = (".stl", ".obj", ".ply", ".3mf", ".off", ".glb", ".gltf")
#: Inputs with more faces than this are refused (memory and time on a Raspberry Pi).
MAX_FACES = 3_000_000
#: Longest hole boundary (edges) closed by a fan; larger openings are refused.
MAX_HOLE_EDGES = 2000


class ModelError(ValueError):
    """A model file cannot be made into a printable solid; the message says why."""


def load_model(path, scale=1.0, size=None, rotate=None, up="z", place_on_bed=True, max_faces=MAX_FACES):
    """Load, repair and place a model.

    Parameters
    ----------
    path : str
      STL, OBJ, PLY, 3MF, OFF or glTF file; units are taken as mm.
    scale : float
      Uniform scale applied first (e.g. 25.4 for inches).
    size : float or None
      If given, scale so that the largest extent is `size` mm (after `scale`).
    rotate : (3,) float or None
      Rotation about X, Y, Z in degrees, applied in that order.
    up : 'z' or 'y'
      The model's up axis; 'y' (common in scans) is turned to z.
    place_on_bed : bool
      Move the bottom to z = 0 and centre X and Y on 0.
    max_faces : int
      Refuse inputs with more triangles than this.

    Returns
    -------
    mesh : trimesh.Trimesh
      Closed, consistently wound, outward-facing solid, mm. A 3MF painted in PrusaSlicer or
      OrcaSlicer brings its painting as metadata["painted"] (paint.Painted, placed with the mesh).
    repairs : list of str
      What was done to the input.
    """
    import trimesh

    lower = str(path).lower()
    if not lower.endswith(FORMATS):
        raise ModelError("%s is not a model file (%s)" % (path, ", ".join(FORMATS)))
    painted = None
    if lower.endswith(".3mf"):
        from .paint import PaintError, read_3mf

        try:
            painted = read_3mf(path, max_faces)
        except PaintError as exc:
            raise ModelError("%s: %s" % (path, exc)) from None
    try:
        if painted is not None:  # read with its painting, in the same frame
            loaded = trimesh.Trimesh(painted[0], painted[1], process=False)
            painted = painted[2]
        else:
            loaded = trimesh.load(path, force="mesh", skip_materials=True, process=False)
    except ImportError:
        # trimesh's OBJ reader wants Pillow for textured files; the geometry is all we need
        if not lower.endswith(".obj"):
            raise
        loaded = _read_obj(path)
    except Exception as exc:  # the loaders raise many kinds of errors on broken files
        raise ModelError("cannot read %s: %s" % (path, exc)) from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ModelError("%s holds no triangles (a point cloud or an empty file)" % path)
    if len(loaded.faces) > max_faces:
        raise ModelError("%s has %d triangles, more than %d: simplify it first" % (path, len(loaded.faces), max_faces))
    # the geometry only: a textured model's visuals can hold a deferred import error of Pillow
    # (trimesh 4.0) that copying the mesh would raise
    loaded = trimesh.Trimesh(loaded.vertices, loaded.faces, process=False)
    mesh, repairs = repair(loaded)
    mesh.metadata["up_guess"] = guess_up(mesh)  # in the file's frame, whatever `up` asks
    transform = np.eye(4)
    if up == "y":
        transform = trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]) @ transform
    elif up != "z":
        raise ModelError("up must be 'z' or 'y', not %r" % up)
    if rotate is not None:
        for axis, angle in zip(np.eye(3), rotate):
            transform = trimesh.transformations.rotation_matrix(np.radians(angle), axis) @ transform
    mesh.apply_transform(transform)
    if not np.isfinite(scale) or scale <= 0:
        raise ModelError("scale must be a positive number, not %r" % scale)
    factor = scale
    if size is not None:
        extent = mesh.extents.max() * scale
        if not extent > 0:
            raise ModelError("the model has no extent")
        factor = scale * float(size) / extent
    if factor != 1.0:
        mesh.apply_scale(factor)
        repairs.append("scaled by %.4g" % factor)
    if place_on_bed:
        lo, hi = mesh.bounds
        move = [-(lo[0] + hi[0]) / 2.0, -(lo[1] + hi[1]) / 2.0, -lo[2]]
        mesh.apply_translation(move)
        transform = trimesh.transformations.translation_matrix(move) @ np.diag([factor, factor, factor, 1.0]) @ transform
    else:
        transform = np.diag([factor, factor, factor, 1.0]) @ transform
    if painted is not None:
        # the painting is geometric (its leaves in mm), so the repairs' reordering does not touch it
        mesh.metadata["painted"] = painted.transformed(transform)
        repairs.append("read the painting of regions %s" % ", ".join(map(str, painted.used)) if painted.used
                       else "read the 3MF's painting (nothing painted)")
    # without what the repairs cached (edges, adjacency: 19 MB on the bunny, the whole design long)
    return trimesh.Trimesh(mesh.vertices, mesh.faces, process=False, metadata=mesh.metadata), repairs


#: A face lies flat on a base when its normal is within about 10° of straight down.
FLAT_COS = 0.985


def guess_up(mesh):
    """Which of the file's axes ('z' or 'y') is most likely up, and why: the one whose lowest
    faces, lying flat, cover the most area (a scan's cut base, the largest flat face of a box);
    'z', as the file says, when neither has a flat base or they tie within 10 %.

    mesh : (n, 3) vertices and faces in the file's own frame, mm (any scale)
    Returns (axis, area_share): the base's area over the whole surface's, 0..1.
    """
    normals = np.asarray(mesh.face_normals)
    areas = np.asarray(mesh.area_faces)
    centres = np.asarray(mesh.triangles_center)
    total = float(areas.sum()) or 1.0
    extent = float(np.max(mesh.extents)) or 1.0
    scores = {}
    for axis, k in (("z", 2), ("y", 1)):
        low = centres[:, k] <= centres[:, k].min() + 0.01 * extent
        flat = normals[:, k] <= -FLAT_COS
        scores[axis] = float(areas[low & flat].sum()) / total
    best = "y" if scores["y"] > 1.1 * scores["z"] and scores["y"] > 0.005 else "z"
    return best, round(scores[best], 4)


def repair(mesh):
    """(closed solid, repairs) from a trimesh.Trimesh, or ModelError."""
    import trimesh

    repairs = []
    mesh = mesh.copy()
    if not np.all(np.isfinite(mesh.vertices)):
        raise ModelError("the model has vertices at infinity or NaN")
    before_v = len(mesh.vertices)
    mesh.merge_vertices()
    if len(mesh.vertices) < before_v:
        repairs.append("merged %d duplicate vertices" % (before_v - len(mesh.vertices)))
    before_f = len(mesh.faces)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) < before_f:
        repairs.append("removed %d degenerate or duplicate triangles" % (before_f - len(mesh.faces)))
    if len(mesh.faces) < 4:
        raise ModelError("the model has fewer than 4 usable triangles")
    closed, consistent, bodies = edge_use(mesh.faces)
    if not closed:
        filled = _fill_holes(mesh)
        if filled:
            repairs.append("closed %d hole%s" % (filled, "" if filled == 1 else "s"))
            closed, consistent, bodies = edge_use(mesh.faces)
    if not closed:
        raise ModelError("the model has open edges that are not simple holes (non-manifold or torn surface); "
                         "repair it in a mesh editor")
    if not consistent:
        trimesh.repair.fix_winding(mesh)
        repairs.append("made the triangle winding consistent")
    if signed_volume(mesh.vertices, mesh.faces) < 0:
        mesh.invert()
        repairs.append("turned the inside-out surface outward")
    if bodies > 1:
        solids = []
        for body in mesh.split(only_watertight=False):
            if body.volume < 0:
                body.invert()
            try:
                solids.append(to_manifold(body))
            except ValueError:
                raise ModelError("one of the model's %d bodies is not a closed solid" % bodies) from None
        import manifold3d

        union = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add)
        mesh = to_trimesh(union)
        repairs.append("united %d bodies into %d" % (bodies, sum(p.volume() > 0 for p in parts(union))))
    else:
        try:
            to_manifold(mesh)
        except ValueError as exc:
            raise ModelError("the repaired model is still not a closed solid: %s" % exc) from None
    if signed_volume(mesh.vertices, mesh.faces) <= 0:
        raise ModelError("the model encloses no volume")
    return mesh, repairs


def edge_use(faces):
    """What the repairs ask of a triangle surface, from one sort of its edges (trimesh's
    watertight, winding and split checks sort them once each: a fifth of the bunny's load).

    faces : (m, 3) int vertex indices, no degenerate triangle
    Returns (closed, consistent, bodies): every edge is shared by exactly two triangles; (closed
    only, else None) the two run it in opposite directions; and how many groups of triangles
    joined across edges it has (trimesh's `split`), else None.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces, dtype=np.int64)
    a, b = f.ravel(), np.roll(f, -1, axis=1).ravel()  # edge 3i + j runs from corner j to the next
    keys = edge_keys(f).ravel()
    order = np.argsort(keys)
    ordered = keys[order]
    if len(ordered) % 2 or np.any(ordered[0::2] != ordered[1::2]) or np.any(ordered[1:-1:2] == ordered[2::2]):
        return False, None, None
    first, second = order[0::2], order[1::2]
    consistent = bool(np.all(a[first] == b[second]))
    graph = coo_matrix((np.ones(len(first), dtype=np.int8), (first // 3, second // 3)), shape=(len(f), len(f)))
    return True, consistent, int(connected_components(graph, directed=False)[0])


def signed_volume(vertices, faces):
    """The volume (mm3) a closed triangle surface encloses, negative where it faces inward."""
    v = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def _flat_patch(vertices, ring):
    """Triangles (k, 3) closing the boundary loop `ring` without new vertices: a constrained
    Delaunay triangulation in the loop's best-fit plane, or None where the projected loop is not a
    simple polygon (then a fan closes it)."""
    import shapely

    pts = vertices[ring]
    centre = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centre)
    uv = (pts - centre) @ vt[:2].T
    poly = shapely.Polygon(uv)
    if not poly.is_valid or poly.area <= 0:
        return None
    if hasattr(shapely, "constrained_delaunay_triangles"):
        out = _delaunay(poly, uv)
        if out is None:
            return None
    else:
        # shapely < 2.1 (the newest for Python 3.9) has no constrained Delaunay: manifold's own
        # triangulator, which also adds no vertices (ear clipping, so thinner triangles)
        import manifold3d

        ccw = poly.exterior.is_ccw
        order = np.arange(len(uv)) if ccw else np.arange(len(uv))[::-1]
        out = order[np.asarray(manifold3d.triangulate([np.ascontiguousarray(uv[order])]), dtype=np.int64)].tolist()
    if len(out) != len(ring) - 2:
        return None
    out = np.array(out)
    # orient every triangle against the boundary's direction (the loop runs with the surface's winding)
    ring_area = shapely.Polygon(uv).exterior.is_ccw
    res = []
    for a, b, c in out:
        tri_ccw = shapely.Polygon(uv[[a, b, c]]).exterior.is_ccw
        res.append((ring[a], ring[c], ring[b]) if tri_ccw == ring_area else (ring[a], ring[b], ring[c]))
    return np.array(res, dtype=np.int64)


def _delaunay(poly, uv):
    """Index triples into uv (n, 2) of the constrained Delaunay triangulation of the simple polygon
    `poly` (shapely >= 2.1), or None where it adds vertices."""
    import shapely

    lookup = {(round(x, 9), round(y, 9)): i for i, (x, y) in enumerate(uv)}
    out = []
    for t in shapely.constrained_delaunay_triangles(poly).geoms:
        coords = np.asarray(t.exterior.coords)[:3]
        try:
            out.append([lookup[(round(x, 9), round(y, 9))] for x, y in coords])
        except KeyError:
            return None
    return out


def _read_obj(path):
    """Vertices and faces of an OBJ file (polygons fanned into triangles), nothing else."""
    import trimesh

    verts, faces = [], []
    with open(path, "r", encoding="utf-8", errors="replace") as handle:
        for line in handle:
            if line.startswith("v "):
                verts.append([float(v) for v in line.split()[1:4]])
            elif line.startswith("f "):
                idx = [int(part.split("/")[0]) for part in line.split()[1:]]
                idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
                faces += [[idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1)]
    if not verts or not faces:
        raise ModelError("%s holds no triangles" % path)
    return trimesh.Trimesh(np.array(verts), np.array(faces), process=False)


def _fill_holes(mesh):
    """Close every boundary loop with a fan around its centroid; return the count closed."""
    import trimesh

    faces = np.asarray(mesh.faces, dtype=np.int64)
    keys = edge_keys(faces).ravel()
    unique, counts = np.unique(keys, return_counts=True)
    boundary = unique[counts == 1]
    if len(boundary) == 0:
        return 0
    if np.any(counts > 2):
        return 0  # non-manifold edges: not a hole problem
    # directed boundary edges, oriented as in their face, form loops
    directed = np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2)[np.isin(keys, boundary)]
    nxt = {}
    for a, b in directed:
        if a in nxt:
            return 0  # a vertex where two holes touch: not simple
        nxt[a] = b
    loops = []
    seen = set()
    for start in list(nxt):
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        v = nxt[start]
        while v != start:
            if v in seen or v not in nxt or len(loop) > MAX_HOLE_EDGES:
                return 0
            loop.append(v)
            seen.add(v)
            v = nxt[v]
        loops.append(loop)
    verts = [mesh.vertices]
    faces = [mesh.faces]
    n = len(mesh.vertices)
    for loop in loops:
        ring = np.array(loop)
        patch = _flat_patch(mesh.vertices, ring)
        if patch is not None:
            faces.append(patch)
            continue
        centre = mesh.vertices[loop].mean(axis=0)
        verts.append(centre[None, :])
        # the fan runs against the boundary's direction so the new triangles match the winding
        faces.append(np.column_stack([np.roll(ring, -1), ring, np.full(len(ring), n)]))
        n += 1
    closed = trimesh.Trimesh(np.vstack(verts), np.vstack(faces), process=False)
    mesh.vertices, mesh.faces = closed.vertices, closed.faces
    return len(loops)
