"""The design bundle: what `magnetophoretic design` writes and `magnetophoretic inject` reads.

Files, all in the model's coordinates (mm):
- `<name>.body.stl`: the printable, watertight body (with the dump tray, if any) to slice;
- `<name>.cells.3mf`: one closed object per cell, named `cell-<id>`;
- `<name>.design.json`: parameters, counts, per-cell id / centre / axis / volume, the dump tray,
  warnings and the format version.
"""

import json
import os
import re
import zipfile
from dataclasses import dataclass, field
from typing import Annotated, Any, Dict, List, Literal, Optional, Tuple
from xml.etree import ElementTree
from xml.parsers import expat

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from . import __version__
from .meshes import read_stl, stl_triangles, to_manifold

FORMAT = "magnetophoretic-design"
FORMAT_VERSION = 1
_NS = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"
#: A design's name (its id in the plugin) and the stem of its files: no paths, no markup, no
#: control characters, nothing a G-code comment or a file system would read differently.
NAME_RULE = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$"
#: Largest design JSON read (a bundle of 100 000 cells is about 15 MB).
MAX_JSON = 32 << 20
#: Largest cell model inside a .cells.3mf, uncompressed.
MAX_3MF_MODEL = 256 << 20
#: No coordinate in a design is farther than this from the origin (mm).
MAX_MM = 10000.0
#: Cell centres and the dump tray may lie this far outside the body's bounds (mm): rounding.
BOUNDS_SLACK = 1.0


class DesignError(ValueError):
    """A design bundle is missing, broken or of an unknown version."""


# -- the design record (.design.json), checked once on load
Coord = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_MM, le=MAX_MM)]
Vec3 = Tuple[Coord, Coord, Coord]
Bounds = Tuple[Vec3, Vec3]
Text = Annotated[str, Field(max_length=1000)]


def _ordered(bounds, what):
    if bounds is not None and any(lo > hi for lo, hi in zip(*bounds)):
        raise ValueError("%s: the minimum exceeds the maximum" % what)
    return bounds


def _inside(point, bounds, slack=BOUNDS_SLACK):
    return all(lo - slack <= v <= hi + slack for v, lo, hi in zip(point, *bounds))


class _Record(BaseModel):
    model_config = ConfigDict(strict=True, extra="ignore")


class CellRecord(_Record):
    id: Annotated[int, Field(ge=0, le=10 ** 7)]
    centre: Vec3
    axis: Optional[Vec3] = None
    volume: Annotated[float, Field(allow_inf_nan=False, gt=0.0, le=1e6)]  # mm³


class DumpRecord(_Record):
    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _box(self):
        _ordered((self.min, self.max), "the dump tray")
        return self


class DesignRecord(_Record):
    """What a .design.json holds; every number finite and in range, every name a plain name."""

    format: Literal["magnetophoretic-design"]
    version: int
    name: Annotated[str, Field(pattern=NAME_RULE)]
    units: Literal["mm"] = "mm"
    generator: Optional[Annotated[str, Field(max_length=200)]] = None
    body_file: Annotated[str, Field(pattern=NAME_RULE[:-1] + r"\.stl$")]
    cells_file: Optional[Annotated[str, Field(pattern=NAME_RULE[:-1] + r"\.3mf$")]] = None
    body_bounds: Bounds
    model_bounds: Optional[Bounds] = None
    dump: Optional[DumpRecord] = None
    parameters: Dict[str, Any] = {}
    counts: Optional[Dict[str, Any]] = None
    cells: Annotated[List[CellRecord], Field(max_length=100000)]
    warnings: Annotated[List[Text], Field(max_length=1000)] = []

    @field_validator("version")
    @classmethod
    def _version(cls, v):
        if v > FORMAT_VERSION:
            raise ValueError("design format %d; this version reads up to %d: update the software"
                             % (v, FORMAT_VERSION))
        if v < 1:
            raise ValueError("no design format has version %d" % v)
        return v

    @model_validator(mode="after")
    def _consistent(self):
        _ordered(self.body_bounds, "body_bounds")
        _ordered(self.model_bounds, "model_bounds")
        if self.cells_file is not None and self.cells_file != self.name + ".cells.3mf":
            raise ValueError("cells_file must be %s.cells.3mf" % self.name)
        ids = [c.id for c in self.cells]
        if len(set(ids)) != len(ids):
            raise ValueError("cells: two cells have the same id")
        for i, c in enumerate(self.cells):
            if not _inside(c.centre, self.body_bounds):
                raise ValueError("cells.%d.centre %s lies outside the body's bounds" % (i, list(c.centre)))
        if self.dump is not None and not (_inside(self.dump.min, self.body_bounds)
                                          and _inside(self.dump.max, self.body_bounds)):
            raise ValueError("dump: the tray lies outside the body's bounds")
        return self


def safe_name(text):
    """A design name from any text (a file name): characters outside NAME_RULE become '_'; or
    DesignError when nothing usable is left."""
    base = os.path.basename(str(text).replace("\\", "/"))
    for suffix in (".design.json", ".zip", ".body.stl", ".cells.3mf"):
        if base.lower().endswith(suffix):
            base = base[: -len(suffix)]
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", base).strip("._")[:64]
    if not re.match(NAME_RULE, cleaned):
        raise DesignError("%r is not a usable design name (letters, digits, '.', '_' and '-')" % str(text)[:80])
    return cleaned


def parse_design(text, what="the design"):
    """The DesignRecord of a design JSON (str or bytes), or DesignError naming the field at fault."""
    if len(text) > MAX_JSON:
        raise DesignError("%s is larger than %d MB" % (what, MAX_JSON >> 20))
    try:
        return DesignRecord.model_validate_json(text)
    except ValidationError as exc:
        err = exc.errors()[0]
        if err["type"] == "json_invalid":
            raise DesignError("%s is not valid JSON (%s)" % (what, err["ctx"].get("error", err["msg"]))) from None
        if err["loc"] == ("format",) or (not err["loc"] and err["type"] in ("model_type", "dict_type")):
            raise DesignError("%s is not a magnetophoretic design file" % what) from None
        field_name = ".".join(str(p) for p in err["loc"]) or "the record"
        msg = re.sub(r"^(Value|Assertion) error, ", "", err["msg"])
        raise DesignError("%s: %s: %s" % (what, field_name, msg)) from None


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
    _triangles: object = None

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
                    raise DesignError("%s: %s is broken: %s" % (self.cells_file, name[:60], exc)) from None
            missing = [c["id"] for c in self.cells if c["id"] not in solids]
            if missing:
                raise DesignError("%s lacks cells %s listed in the design" % (self.cells_file, missing[:10]))
            self._solids = solids
        return self._solids

    def body_triangles(self):
        """(m, 3, 3) float: the body's triangles as stored, model frame, mm (read once)."""
        if self._triangles is None:
            try:
                self._triangles = stl_triangles(os.path.join(self.folder, self.body_file))
            except (OSError, ValueError) as exc:
                raise DesignError("cannot read the body %s: %s" % (self.body_file, exc)) from None
        return self._triangles

    def body_solid(self):
        if self._body is None:
            path = os.path.join(self.folder, self.body_file)
            try:
                self._body = to_manifold(read_stl(path))
            except (OSError, ValueError) as exc:
                raise DesignError("cannot read the body %s: %s" % (self.body_file, exc)) from None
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
    if not re.match(NAME_RULE, str(name)):
        raise DesignError("%r is not a usable design name (letters, digits, '.', '_' and '-'; at most 64)"
                          % str(name)[:80])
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
    """Read and check a design JSON (or a folder holding exactly one): a Design, or DesignError
    naming the file (not its folder) and the field at fault."""
    if os.path.isdir(path):
        found = [f for f in os.listdir(path) if f.endswith(".design.json")]
        if len(found) != 1:
            raise DesignError("%s holds %d design files; name one" % (os.path.basename(path), len(found)))
        path = os.path.join(path, found[0])
    what = "the design %s" % os.path.basename(path)
    try:
        if os.path.getsize(path) > MAX_JSON:
            raise DesignError("%s is larger than %d MB" % (what, MAX_JSON >> 20))
        with open(path, "rb") as handle:
            text = handle.read()
    except OSError as exc:
        raise DesignError("cannot read %s: %s" % (what, exc.strerror)) from None
    record = parse_design(text, what)
    return Design(
        name=record.name,
        body_file=record.body_file,
        body_bounds=np.asarray(record.body_bounds, dtype=float),
        model_bounds=np.asarray(record.model_bounds or record.body_bounds, dtype=float),
        cells=[{"id": c.id, "centre": list(c.centre), "axis": None if c.axis is None else list(c.axis),
                "volume": c.volume} for c in record.cells],
        dump=None if record.dump is None else {"min": list(record.dump.min), "max": list(record.dump.max)},
        parameters=record.parameters,
        warnings=list(record.warnings),
        folder=os.path.dirname(os.path.abspath(path)),
    )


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
    what = os.path.basename(path)
    try:
        with zipfile.ZipFile(path) as z:
            model = next((n for n in z.namelist() if n.lower().endswith(".model")), None)
            if model is None:
                raise DesignError("%s holds no 3D model" % what)
            # the size a zip declares is not trusted: at most MAX_3MF_MODEL bytes are read
            with z.open(model) as handle:
                data = handle.read(MAX_3MF_MODEL + 1)
            if len(data) > MAX_3MF_MODEL:
                raise DesignError("%s unpacks to more than %d MB" % (what, MAX_3MF_MODEL >> 20))
            objects, items = _parse_model(data)
            del data
    except DesignError:
        raise
    except (OSError, zipfile.BadZipFile, expat.ExpatError, NotImplementedError, EOFError) as exc:
        raise DesignError("cannot read %s: %s" % (what, exc)) from None
    except (TypeError, ValueError) as exc:  # a missing or non-numeric attribute
        raise DesignError("cannot read %s: %s" % (what, str(exc)[:200])) from None
    try:
        result = {}
        for objectid, transform in items:
            entry = objects.get(objectid)
            if entry is None:
                continue
            name, verts, faces = entry
            if transform:
                t = np.array([float(v) for v in transform.split()]).reshape(4, 3)
                verts = verts @ t[:3] + t[3]
            if arrays:
                result[name] = (verts, faces)
            else:
                import trimesh

                result[name] = trimesh.Trimesh(verts, faces, process=False)
    except (TypeError, ValueError) as exc:  # a broken transform
        raise DesignError("cannot read %s: %s" % (what, str(exc)[:200])) from None
    return result


# write_3mf's own output, exactly (what ElementTree writes for it): a model of this shape is read
# with regular expressions and byte replacements, every other by expat. The patterns keep out
# entities, comments and anything else an XML parser would read differently.
_NUMBER = rb'-?[0-9]+(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?'
_OBJECT = re.compile(
    rb'<object id="([0-9]+)" name="([-.\w]*)" type="model"><mesh><vertices>((?:<vertex x="%s" y="%s" z="%s" />)*)'
    rb'</vertices><triangles>((?:<triangle v1="[0-9]+" v2="[0-9]+" v3="[0-9]+" />)*)</triangles></mesh></object>'
    % (_NUMBER, _NUMBER, _NUMBER))
_HEAD = (b"<?xml version='1.0' encoding='utf-8'?>\n<model unit=\"millimeter\" xml:lang=\"en-US\" "
         b"xmlns=\"http://schemas.microsoft.com/3dmanufacturing/core/2015/02\"><resources>")
_TAIL = re.compile(rb'</resources><build>((?:<item objectid="[0-9]+" />)*)</build></model>')


def _parse_canonical(data):
    """`_parse_model` for a model exactly as `write_3mf` writes it (several times faster); None for
    any other."""
    if not data.startswith(_HEAD):
        return None
    end = data.rfind(b"</resources>")
    tail = _TAIL.fullmatch(data, max(end, 0))
    if tail is None:
        return None
    objects, at = {}, len(_HEAD)
    for match in _OBJECT.finditer(data, at, end):
        if match.start() != at:  # something else between two objects
            return None
        at = match.end()
        oid, name, verts, tris = (g.decode("ascii") if i < 2 else g for i, g in enumerate(match.groups()))
        v = _numbers(verts, (b'<vertex x="', b'" y="', b'" z="', b'" />'), np.float64)
        f = _numbers(tris, (b'<triangle v1="', b'" v2="', b'" v3="', b'" />'), np.int64)
        if not np.isfinite(v).all() or (len(f) and f.max() >= len(v)):
            raise ValueError("object %s has vertices that are not numbers or triangles without vertices" % oid[:20])
        if len(v) or len(f):
            objects[oid] = (name or "object-%s" % oid, v, f)
    if at != end:
        return None
    items = [(oid.decode("ascii"), None) for oid in re.findall(rb'objectid="([0-9]+)"', tail.group(1))]
    return objects, items


def _numbers(text, marks, dtype):
    """(n, 3) array of the numbers in the canonical elements `text`, whose markup is `marks`."""
    for mark in marks:
        text = text.replace(mark, b" ")
    values = np.fromstring(text.decode("ascii"), dtype=dtype, sep=" ")  # text mode: numbers checked above
    return values.reshape(-1, 3)


def _parse_model(data):
    """({object id: (name, vertices (n, 3) float, faces (m, 3) int)}, [(object id, transform)]) of a
    3MF model's XML, read as a stream by expat: no element is kept, only the numbers' text until
    their object is complete (a third of ElementTree's time on a bundle of many cells)."""
    fast = _parse_canonical(data)
    if fast is not None:
        return fast
    objects, items = {}, []
    verts, faces = [], []
    current = []   # [attributes of the object being read]
    tags = {}      # expat's "namespace tag" -> tag

    def attributes(attrs):  # expat's ordered list [name, value, ...] as a dict
        return dict(zip(attrs[0::2], attrs[1::2]))

    def close():  # objects do not nest: one ends where the next begins, or at the end
        if not current:
            return
        a = current.pop()
        v = np.array(verts, dtype=np.float64).reshape(-1, 3)
        f = np.array(faces, dtype=np.int64).reshape(-1, 3)
        del verts[:], faces[:]
        if not np.isfinite(v).all() or (len(f) and (f.min() < 0 or f.max() >= len(v))):
            raise ValueError("object %s has vertices that are not numbers or triangles without vertices"
                             % str(a.get("id"))[:20])
        if len(v) or len(f):
            objects[a.get("id")] = (a.get("name") or "object-%s" % a.get("id"), v, f)

    def start(name, attrs):
        tag = tags.get(name)
        if tag is None:
            tag = tags.setdefault(name, name[name.rfind(" ") + 1:])
        if tag == "vertex":
            if attrs[0::2] == ["x", "y", "z"]:  # as write_3mf and most writers order them
                verts.extend(attrs[1::2])
            else:
                a = attributes(attrs)
                verts.extend((a.get("x"), a.get("y"), a.get("z")))
        elif tag == "triangle":
            if attrs[0::2] == ["v1", "v2", "v3"]:
                faces.extend(attrs[1::2])
            else:
                a = attributes(attrs)
                faces.extend((a.get("v1"), a.get("v2"), a.get("v3")))
        elif tag == "object":
            close()
            current.append(attributes(attrs))
            del verts[:], faces[:]
        elif tag == "item":
            a = attributes(attrs)
            items.append((a.get("objectid"), a.get("transform")))

    parser = expat.ParserCreate(namespace_separator=" ")
    parser.ordered_attributes = True
    parser.StartElementHandler = start
    parser.Parse(data, True)
    close()
    return objects, items


def _plain(value):
    if value is None:
        return None
    return {k: np.asarray(v, dtype=float).round(4).tolist() for k, v in value.items()}
