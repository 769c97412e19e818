"""The plugin's store of design bundles, and which G-code file belongs to which design.

Designs live in `<data folder>/designs/<id>/` (the files `magnetophoretic design` writes). A G-code
file is matched to a design by the body file name Cura writes in `;MESH:`, or by an association
made by hand. No OctoPrint import: names and paths from requests are checked here.
"""

import io
import json
import os
import re
import shutil
import tempfile
import threading
import zipfile

from geometry.bundle import DesignError, load_design

_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
_MESH = re.compile(rb"^;MESH:([^\r\n]*)", re.M)
#: How much of a G-code file is read for its mesh names (Cura names them in the first layer).
HEAD = 4 << 20
MAX_BUNDLE = 200 << 20


def safe_id(name):
    """A design id from a file name: letters, digits, '.', '_' and '-' only, or ValueError."""
    base = os.path.basename(str(name).replace("\\", "/"))
    for suffix in (".design.json", ".zip", ".body.stl", ".cells.3mf"):
        if base.lower().endswith(suffix):
            base = base[: -len(suffix)]
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", base).strip("._")[:64]
    if not cleaned or not _ID.match(cleaned):
        raise ValueError("%r is not a usable design name" % name)
    return cleaned


def mesh_names(path):
    """Mesh names (;MESH: lines, without NONMESH) in the first HEAD bytes of a G-code file."""
    with open(path, "rb") as handle:
        head = handle.read(HEAD)
    names = []
    for raw in _MESH.findall(head):
        name = raw.decode("utf-8", "replace").strip()
        base = re.split(r"[\\/]", name)[-1]
        if name != "NONMESH" and base not in names:
            names.append(base)
    return names


class DesignStore:
    def __init__(self, folder):
        self.folder = os.path.join(folder, "designs")
        self._assoc_path = os.path.join(folder, "associations.json")
        self._lock = threading.RLock()
        os.makedirs(self.folder, exist_ok=True)

    # -- designs
    def ids(self):
        return sorted(d for d in os.listdir(self.folder) if _ID.match(d) and self._json(d))

    def get(self, design_id):
        """The geometry.bundle.Design with this id, or DesignError."""
        path = self._json(self._check(design_id))
        if not path:
            raise DesignError("there is no design %r" % design_id)
        return load_design(path)

    def summary(self):
        out = []
        for design_id in self.ids():
            try:
                d = self.get(design_id)
            except DesignError as exc:
                out.append({"id": design_id, "error": str(exc)})
                continue
            out.append({"id": design_id, "name": d.name, "body_file": d.body_file, "cells": len(d.cells),
                        "liquid_ml": round(sum(c["volume"] for c in d.cells) / 1000.0, 3),
                        "parameters": d.parameters, "dump_tray": bool(d.dump)})
        return out

    def add_bundle(self, files):
        """Store a design from {file name: bytes}: the three bundle files, or one .zip holding them.

        Returns the design id. Raises DesignError with the reason when the bundle is incomplete
        or broken; nothing is stored then.
        """
        if len(files) == 1 and next(iter(files)).lower().endswith(".zip"):
            files = _unzip(next(iter(files.values())))
        jsons = [n for n in files if n.endswith(".design.json")]
        if len(jsons) != 1:
            raise DesignError("a design bundle needs exactly one .design.json file (got %d)" % len(jsons))
        design_id = safe_id(jsons[0])
        with self._lock:
            tmp = tempfile.mkdtemp(prefix=".upload-", dir=self.folder)
            try:
                for name, data in files.items():
                    base = os.path.basename(name.replace("\\", "/"))
                    if not base or base.startswith(".") or not base.endswith((".design.json", ".stl", ".3mf")):
                        continue
                    with open(os.path.join(tmp, base), "wb") as handle:
                        handle.write(data)
                design = load_design(os.path.join(tmp, os.path.basename(jsons[0])))
                design.cell_solids()  # proves the cells file is complete and closed
                design.body_solid()
                target = os.path.join(self.folder, design_id)
                if os.path.isdir(target):
                    shutil.rmtree(target)
                os.replace(tmp, target)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
        return design_id

    def add_folder(self, path):
        """Store the bundle whose .design.json is `path` (files beside it)."""
        design = load_design(path)
        files = {}
        for name in (os.path.basename(path), design.body_file, design.cells_file):
            with open(os.path.join(design.folder, name), "rb") as handle:
                files[name] = handle.read()
        return self.add_bundle(files)

    def delete(self, design_id):
        with self._lock:
            target = os.path.join(self.folder, self._check(design_id))
            if not os.path.isdir(target):
                raise DesignError("there is no design %r" % design_id)
            shutil.rmtree(target)
            assoc = {k: v for k, v in self._associations().items() if v != design_id}
            self._save_associations(assoc)

    # -- which design a G-code file belongs to
    def associate(self, gcode_path, design_id):
        """Associate a G-code file (its path in OctoPrint's storage) with a design, or None to clear."""
        with self._lock:
            assoc = self._associations()
            if design_id is None:
                assoc.pop(gcode_path, None)
            else:
                self.get(design_id)
                assoc[gcode_path] = design_id
            self._save_associations(assoc)

    def match(self, storage_path, disk_path):
        """(design id, how) for a G-code file: by hand-made association, else by ;MESH: name."""
        assoc = self._associations()
        if storage_path in assoc and assoc[storage_path] in self.ids():
            return assoc[storage_path], "association"
        names = mesh_names(disk_path)
        if not names:
            return None, None
        for design_id in self.ids():
            try:
                body = self.get(design_id).body_file
            except DesignError:
                continue
            if body in names:
                return design_id, "mesh"
        return None, None

    # -- internals
    def _check(self, design_id):
        if not isinstance(design_id, str) or not _ID.match(design_id):
            raise DesignError("%r is not a design id" % (design_id,))
        return design_id

    def _json(self, design_id):
        folder = os.path.join(self.folder, design_id)
        if not os.path.isdir(folder):
            return None
        found = [f for f in os.listdir(folder) if f.endswith(".design.json")]
        return os.path.join(folder, found[0]) if len(found) == 1 else None

    def _associations(self):
        try:
            with open(self._assoc_path, "r", encoding="utf-8") as handle:
                data = json.load(handle)
            return data if isinstance(data, dict) else {}
        except (OSError, ValueError):
            return {}

    def _save_associations(self, assoc):
        tmp = self._assoc_path + ".tmp"
        with open(tmp, "w", encoding="utf-8") as handle:
            json.dump(assoc, handle, indent=1)
        os.replace(tmp, self._assoc_path)


def _unzip(data):
    if len(data) > MAX_BUNDLE:
        raise DesignError("the bundle is larger than %d MB" % (MAX_BUNDLE >> 20))
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            total = sum(i.file_size for i in z.infolist())
            if total > MAX_BUNDLE:
                raise DesignError("the bundle unpacks to more than %d MB" % (MAX_BUNDLE >> 20))
            return {i.filename: z.read(i) for i in z.infolist() if not i.is_dir()}
    except zipfile.BadZipFile:
        raise DesignError("the uploaded file is not a zip archive") from None
