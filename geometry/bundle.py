"""The design bundle: what `magnetophoretic design` writes and `magnetophoretic inject` reads.

Files, all in the model's coordinates (mm):
- `<name>.body.stl`: the printable, watertight body (with the dump tray, if any) to slice;
- `<name>.cells.3mf`: one closed object per cell, named `cell-<id>`;
- `<name>.design.json`: parameters, counts, per-cell id / centre / axis / volume, the dump tray,
  warnings and the format version.
"""

import json
import os
import zipfile
from dataclasses import dataclass, field
from xml.etree import ElementTree

import numpy as np

from . import __version__
from .meshes import read_stl, to_manifold

FORMAT = "magnetophoretic-design"
FORMAT_VERSION = 1
_NS = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"


class DesignError(ValueError):
    """A design bundle is missing, broken or of an unknown version."""


@dataclass
class Design:
    name: str
    body_file: str                 # file name of the body STL (what Cura writes in ;MESH:)
    body_bounds: np.ndarray        # (2, 3) float, mm
    cells: list                    # [{"id", "centre", "axis", "volume"}], volume in mm³
    dump: dict = None              # {"min": [x, y, z], "max": [x, y, z]} inner cavity of the tray, mm
    model_bounds: np.ndarray = None  # (2, 3) bounds of the body without the tray
    parameters: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    folder: str = "."
    _solids: dict = None
    _body: object = None

    @property
    def cells_file(self):
        return self.name + ".cells.3mf"

    def cell_solids(self):
        """{cell id: manifold3d.Manifold} in the model frame (loaded once)."""
        if self._solids is None:
            meshes = read_3mf(os.path.join(self.folder, self.cells_file), arrays=True)
            solids = {}
            for name, mesh in meshes.items():
                if not name.startswith("cell-"):
                    continue
                try:
                    solids[int(name[5:])] = to_manifold(mesh)
                except ValueError as exc:
                    raise DesignError("%s: %s is broken: %s" % (self.cells_file, name, exc)) from None
            missing = [c["id"] for c in self.cells if c["id"] not in solids]
            if missing:
                raise DesignError("%s lacks cells %s listed in the design" % (self.cells_file, missing[:10]))
            self._solids = solids
        return self._solids

    def body_solid(self):
        if self._body is None:
            path = os.path.join(self.folder, self.body_file)
            try:
                self._body = to_manifold(read_stl(path))
            except (OSError, ValueError) as exc:
                raise DesignError("cannot read the body %s: %s" % (path, exc)) from None
        return self._body


def write_design(folder, name, body, cells, parameters=None, warnings=None, dump=None, model_bounds=None):
    """Write a bundle.

    Parameters
    ----------
    folder : str
    name : str
      Base name of the files.
    body : trimesh.Trimesh
      The printable body, mm.
    cells : list of (id, trimesh.Trimesh, axis)
      Each cell cavity; `axis` (3,) is the cell's outward direction.
    dump : dict or None
      Inner cavity of the dump tray, {"min": (3,), "max": (3,)} mm.
    Returns the path of the design JSON.
    """
    os.makedirs(folder, exist_ok=True)
    body_file = name + ".body.stl"
    body.export(os.path.join(folder, body_file))
    write_3mf(os.path.join(folder, name + ".cells.3mf"), [("cell-%d" % cid, mesh) for cid, mesh, _ in cells])
    record = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "generator": "magnetophoretic %s" % __version__,
        "name": name,
        "units": "mm",
        "body_file": body_file,
        "cells_file": name + ".cells.3mf",
        "body_bounds": np.asarray(body.bounds).round(4).tolist(),
        "model_bounds": np.asarray(model_bounds if model_bounds is not None else body.bounds).round(4).tolist(),
        "dump": _plain(dump),
        "parameters": parameters or {},
        "counts": {"cells": len(cells)},
        "cells": [
            {"id": int(cid), "centre": np.asarray(mesh.centroid).round(4).tolist(),
             "axis": np.asarray(axis, dtype=float).round(5).tolist(), "volume": round(float(mesh.volume), 4)}
            for cid, mesh, axis in cells
        ],
        "warnings": list(warnings or []),
    }
    path = os.path.join(folder, name + ".design.json")
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as handle:
        json.dump(record, handle, indent=1)
    os.replace(tmp, path)
    return path


def load_design(path):
    """Read a design JSON (or a folder holding exactly one)."""
    if os.path.isdir(path):
        found = [f for f in os.listdir(path) if f.endswith(".design.json")]
        if len(found) != 1:
            raise DesignError("%s holds %d design files; name one" % (path, len(found)))
        path = os.path.join(path, found[0])
    try:
        with open(path, "r", encoding="utf-8") as handle:
            record = json.load(handle)
    except OSError as exc:
        raise DesignError("cannot read the design %s: %s" % (path, exc.strerror)) from None
    except ValueError as exc:
        raise DesignError("the design %s is not valid JSON: %s" % (path, exc)) from None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise DesignError("%s is not a magnetophoretic design file" % path)
    if record.get("version", 0) > FORMAT_VERSION:
        raise DesignError("%s is design format %s; this version reads up to %d — update the software"
                          % (path, record.get("version"), FORMAT_VERSION))
    try:
        return Design(
            name=record["name"],
            body_file=os.path.basename(record["body_file"]),
            body_bounds=np.asarray(record["body_bounds"], dtype=float).reshape(2, 3),
            model_bounds=np.asarray(record.get("model_bounds") or record["body_bounds"], dtype=float).reshape(2, 3),
            cells=[{"id": int(c["id"]), "centre": c["centre"], "axis": c.get("axis"), "volume": float(c["volume"])}
                   for c in record["cells"]],
            dump=record.get("dump"),
            parameters=record.get("parameters", {}),
            warnings=record.get("warnings", []),
            folder=os.path.dirname(os.path.abspath(path)),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise DesignError("the design %s is incomplete: %s" % (path, exc)) from None


def write_3mf(path, named_meshes):
    """Write [(name, trimesh.Trimesh)] as one 3MF with one object each (mm, no transforms)."""
    root = ElementTree.Element("model", {"unit": "millimeter", "xml:lang": "en-US", "xmlns": _NS})
    resources = ElementTree.SubElement(root, "resources")
    build = ElementTree.SubElement(root, "build")
    for index, (name, mesh) in enumerate(named_meshes, start=1):
        obj = ElementTree.SubElement(resources, "object", {"id": str(index), "name": name, "type": "model"})
        m = ElementTree.SubElement(obj, "mesh")
        verts = ElementTree.SubElement(m, "vertices")
        for x, y, z in np.asarray(mesh.vertices):
            ElementTree.SubElement(verts, "vertex", {"x": "%.5f" % x, "y": "%.5f" % y, "z": "%.5f" % z})
        tris = ElementTree.SubElement(m, "triangles")
        for a, b, c in np.asarray(mesh.faces):
            ElementTree.SubElement(tris, "triangle", {"v1": str(a), "v2": str(b), "v3": str(c)})
        ElementTree.SubElement(build, "item", {"objectid": str(index)})
    tmp = path + ".tmp"
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("[Content_Types].xml",
                   '<?xml version="1.0" encoding="UTF-8"?>'
                   '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
                   '<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
                   '<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>'
                   '</Types>')
        z.writestr("_rels/.rels",
                   '<?xml version="1.0" encoding="UTF-8"?>'
                   '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
                   '<Relationship Target="/3D/3dmodel.model" Id="rel0" '
                   'Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/></Relationships>')
        z.writestr("3D/3dmodel.model", ElementTree.tostring(root, encoding="utf-8", xml_declaration=True))
    os.replace(tmp, path)


def read_3mf(path, arrays=False):
    """{object name: trimesh.Trimesh} of a 3MF file, build-item transforms applied.

    With `arrays`, the values are (vertices, faces) pairs and trimesh is not needed.
    """
    try:
        with zipfile.ZipFile(path) as z:
            model = next((n for n in z.namelist() if n.lower().endswith(".model")), None)
            if model is None:
                raise DesignError("%s holds no 3D model" % path)
            root = ElementTree.fromstring(z.read(model))
    except (OSError, zipfile.BadZipFile, ElementTree.ParseError) as exc:
        raise DesignError("cannot read %s: %s" % (path, exc)) from None
    ns = {"m": root.tag[1:].split("}")[0]} if root.tag.startswith("{") else {"m": ""}
    q = (lambda tag: "{%s}%s" % (ns["m"], tag)) if ns["m"] else (lambda tag: tag)
    objects = {}
    for obj in root.iter(q("object")):
        mesh = obj.find(q("mesh"))
        if mesh is None:
            continue
        verts = np.array([[float(v.get("x")), float(v.get("y")), float(v.get("z"))]
                          for v in mesh.find(q("vertices"))], dtype=np.float64)
        faces = np.array([[int(t.get("v1")), int(t.get("v2")), int(t.get("v3"))]
                          for t in mesh.find(q("triangles"))], dtype=np.int64)
        objects[obj.get("id")] = (obj.get("name") or "object-%s" % obj.get("id"), verts, faces)
    result = {}
    for item in root.iter(q("item")):
        entry = objects.get(item.get("objectid"))
        if entry is None:
            continue
        name, verts, faces = entry
        transform = item.get("transform")
        if transform:
            t = np.array([float(v) for v in transform.split()]).reshape(4, 3)
            verts = verts @ t[:3] + t[3]
        if arrays:
            result[name] = (verts, faces)
        else:
            import trimesh

            result[name] = trimesh.Trimesh(verts, faces, process=False)
    return result


def _plain(value):
    if value is None:
        return None
    return {k: np.asarray(v, dtype=float).round(4).tolist() for k, v in value.items()}
