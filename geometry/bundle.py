"""The design bundle: what `magnetophoretic design` writes and `magnetophoretic inject` reads.

Files, all in the model's coordinates (mm):
- `<name>.body.stl`: the printable, watertight body (with the dump tray, if any) to slice;
- `<name>.cells.3mf`: one closed object per cell, named `cell-<id>` (`threemf`);
- `<name>.design.json`: parameters, counts, per-cell id / centre / axis / volume, the dump tray,
  warnings and the format version.
"""

import os
import re
from dataclasses import dataclass, field
from typing import Annotated, Any, Dict, List, Literal, Optional, Tuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from . import __version__
from .atomic import write_json
from .meshes import read_stl, stl_triangles, to_manifold

FORMAT = "magnetophoretic-design"
FORMAT_VERSION = 1
#: A design's name (its id in the plugin) and the stem of its files: no paths, no markup, no
#: control characters, nothing a G-code comment or a file system would read differently.
NAME_RULE = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$"
#: Largest design JSON read (a bundle of 100 000 cells is about 15 MB).
MAX_JSON = 32 << 20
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
            from .threemf import read_3mf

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
    from .threemf import write_3mf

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
    write_json(path, record)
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


def _plain(value):
    if value is None:
        return None
    return {k: np.asarray(v, dtype=float).round(4).tolist() for k, v in value.items()}
