"""Conversions between trimesh meshes and manifold3d solids, and small mesh helpers.

manifold3d does the booleans, slices and volumes; trimesh does file input and output.
"""

import numpy as np
import trimesh

try:
    import manifold3d
except ImportError as exc:  # fail at use, not at import
    manifold3d = None
    _MANIFOLD_ERROR = exc


def _require_manifold():
    if manifold3d is None:
        raise ImportError("manifold3d is required for this operation: %s" % _MANIFOLD_ERROR)
    return manifold3d


def to_manifold(mesh):
    """trimesh.Trimesh -> manifold3d.Manifold. Raises ValueError if it is not a closed solid."""
    m3 = _require_manifold()
    verts = np.array(mesh.vertices, dtype=np.float32)
    faces = np.array(mesh.faces, dtype=np.uint32)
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
    return trimesh.Trimesh(verts, faces, process=False)


def prism(polygon, z0, z1):
    """Vertical prism over the shapely `polygon` (mm) from z0 to z1 (mm), as a Manifold."""
    m3 = _require_manifold()
    rings = [np.asarray(polygon.exterior.coords)[:-1]]
    rings += [np.asarray(r.coords)[:-1] for r in polygon.interiors]
    section = m3.CrossSection([r.astype(np.float64) for r in rings], m3.FillRule.EvenOdd)
    return m3.Manifold.extrude(section, z1 - z0).translate([0.0, 0.0, z0])


def section_polygons(solid, z):
    """Cross-section of the Manifold `solid` at height `z` (mm) as a shapely (Multi)Polygon."""
    import shapely

    rings = solid.slice(z).to_polygons()
    if not rings:
        return shapely.Polygon()
    polys = [shapely.Polygon(r) for r in rings if len(r) >= 3]
    # EvenOdd: outer rings and holes alike come back as rings; symmetric difference rebuilds them
    result = shapely.Polygon()
    for p in polys:
        if p.is_valid:
            result = result.symmetric_difference(p)
        else:
            result = result.symmetric_difference(p.buffer(0))
    return result
