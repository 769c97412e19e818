"""The plugin's store of design bundles, and which G-code file belongs to which design.

Designs live in `<data folder>/designs/<id>/` (the files `magnetophoretic design` writes). A G-code
file is matched to a design by the body file name the slicer writes (Cura's `;MESH:`,
PrusaSlicer's `; printing object` labels), or by an association made by hand. No OctoPrint import: names and paths from requests are checked here.
"""

import io
import json
import os
import re
import shutil
import tempfile
import threading
import zipfile

from geometry.atomic import write_json
from geometry.bundle import NAME_RULE, DesignError, load_design

_ID = re.compile(NAME_RULE)
_MESH = re.compile(rb"^(?:;MESH:|; printing object )([^\r\n]*?)(?: id:\d+(?: copy \d+)?)?[ \t]*\r?$", re.M)
#: How much of a G-code file is read for its mesh names (the slicers name them in the first layer).
HEAD = 4 << 20
MAX_BUNDLE = 200 << 20


def mesh_names(path, head=None):
    """Object names (Cura's ;MESH: lines without NONMESH, PrusaSlicer's object labels) in the first
    HEAD bytes of a G-code file (`head`, if read already)."""
    if head is None:
        with open(path, "rb") as handle:
            head = handle.read(HEAD)
    names = []
    for raw in _MESH.findall(head):
        name = raw.decode("utf-8", "replace").strip()
        base = re.split(r"[\\/]", name)[-1]
        if name != "NONMESH" and base not in names:
            names.append(base)
    return names


def store_summary(design):
    """What the store lists of a design (a geometry.bundle.Design): name, body file, cells, liquid,
    parameters, whether it has a dump tray."""
    return {"name": design.name, "body_file": design.body_file, "cells": len(design.cells),
            "liquid_ml": round(sum(c["volume"] for c in design.cells) / 1000.0, 3),
            "parameters": design.parameters, "dump_tray": bool(design.dump)}


def proved(design_json):
    """A bundle a child of this plugin has just written, read back as any reader of it will and
    proved (the body and every cell closed solids): (the Design, what `DesignStore.add_proved`
    needs of it)."""
    design = load_design(design_json)
    design.body_solid()
    design.cell_solids()
    return design, {"name": design.name, "body_file": design.body_file, "cells_file": design.cells_file,
                    "summary": store_summary(design)}


class DesignExists(DesignError):
    """A design of that name, or with that body file, is stored already."""


class NotOwner(DesignError):
    """The design belongs to another user."""


OWNER_FILE = "owner.json"


def read_here(design_json, named=None):
    """Read a stored-to-be bundle whole in this process: (name, body file name), or DesignError.
    `named(name, body file)` may refuse the design once its record is read, before the solids
    are built."""
    design = load_design(design_json)
    if named is not None:
        named(design.name, design.body_file)
    design.cell_solids()  # proves the cells file is complete and closed
    design.body_solid()
    return design.name, design.body_file


class BundleReader:
    """`read_here` in a worker child in an engine slot (`jobs.runner.Runner`), with the processing
    limits: what the plugin's store reads an uploaded bundle with."""

    def __init__(self, runner):
        self._runner = runner

    def __call__(self, design_json, named=None):
        def progress(msg):
            if msg.get("stage") == "named" and named is not None:
                named(str(msg.get("name")), str(msg.get("body_file")))

        result = self._runner.run("read", {"read": design_json}, "read", progress)
        if result.get("kind") == "busy":
            from .errors import Busy

            raise Busy(result["error"])
        if not result.get("ok"):
            reason = result.get("error") or "it could not be read"
            if result.get("kind") == "internal":
                reason = "the bundle could not be read: " + reason
            raise DesignError(reason)
        return result["name"], result["body_file"]


class DesignStore:
    """`read(design_json, named) -> (name, body file)` reads a bundle before it is stored
    (default: in this process; the plugin's is a BundleReader, a worker child with limits),
    calling `named(name, body file)` as soon as the name is known."""

    def __init__(self, folder, read=read_here):
        self._read_bundle = read
        self.folder = os.path.join(folder, "designs")
        self._assoc_path = os.path.join(folder, "associations.json")
        self._lock = threading.RLock()
        self._summaries = {}  # design id -> (mtime of its JSON, summary): the status poll reads no JSON twice
        os.makedirs(self.folder, exist_ok=True)
        # what an interrupted upload or replacement left behind
        for name in os.listdir(self.folder):
            if name.startswith((".upload-", ".old-")):
                shutil.rmtree(os.path.join(self.folder, name), ignore_errors=True)

    # -- designs
    def ids(self):
        return sorted(d for d in os.listdir(self.folder) if _ID.match(d) and self._json(d))

    def get(self, design_id):
        """The geometry.bundle.Design with this id, or DesignError."""
        path = self._json(self._valid_id(design_id))
        if not path:
            raise DesignError("there is no design %r" % design_id)
        return load_design(path)

    def summary(self):
        out = []
        for design_id in self.ids():
            path = self._json(design_id)
            try:
                stamp = os.stat(path).st_mtime_ns
            except (OSError, TypeError):
                continue
            cached = self._summaries.get(design_id)
            if cached is None or cached[0] != stamp:
                try:
                    item = dict(store_summary(self.get(design_id)), id=design_id, owner=self.owner(design_id))
                except DesignError as exc:
                    item = {"id": design_id, "error": str(exc)}
                cached = self._summaries[design_id] = (stamp, item)
            out.append(cached[1])
        return out

    def add_bundle(self, files, owner=None, overwrite=False, admin=False):
        """Store a design from {file name: bytes or the path of a file}: the three bundle files, or
        one .zip holding them.

        The files are copied to disk as they are (a zip's members streamed, never more than
        MAX_BUNDLE in all), then read whole by the store's `check` (in the plugin: a worker child
        with memory and time limits). The design's id is the name its record gives. A design of
        that name is replaced only with `overwrite`, and only by the user who stored it (`owner`)
        or an admin; a design whose body file name another design already has is refused (a G-code
        file could not tell them apart). Returns the design id. Raises DesignError (DesignExists,
        NotOwner) with the reason; nothing is stored then, and a replaced design stays whole until
        the new one is in place.
        """
        tmp = tempfile.mkdtemp(prefix=".upload-", dir=self.folder)
        try:
            if len(files) == 1 and next(iter(files)).lower().endswith(".zip"):
                _unzip(next(iter(files.values())), tmp)
            else:
                budget = [MAX_BUNDLE]
                for name, source in files.items():
                    _store_file(tmp, name, source, budget)
            jsons = [n for n in os.listdir(tmp) if n.endswith(".design.json")]
            if len(jsons) != 1:
                raise DesignError("a design bundle needs exactly one .design.json file (got %d)" % len(jsons))
            # the slow part, outside the lock: other requests of the store go on meanwhile; who
            # may store it is decided as soon as its name is read, before its solids are built
            design_id, body_file = self._read_bundle(
                os.path.join(tmp, jsons[0]), lambda name, body: self._may_store(name, body, owner, overwrite, admin))
            self._install(tmp, design_id, body_file, owner, overwrite, admin)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return design_id

    def add_proved(self, design_json, stored, owner=None, overwrite=False, admin=False):
        """Store a bundle this plugin's own child wrote and proved (the editor's generation): its
        files copied in, no second reading. `stored`: what the child says of it ({"name",
        "body_file", "cells_file", "summary"}). Ownership as for add_bundle."""
        design_id, body_file = stored["name"], stored["body_file"]
        self._may_store(design_id, body_file, owner, overwrite, admin)
        tmp = tempfile.mkdtemp(prefix=".upload-", dir=self.folder)
        try:
            budget = [MAX_BUNDLE]
            folder = os.path.dirname(design_json)
            for name in (os.path.basename(design_json), body_file, stored["cells_file"]):
                _store_file(tmp, name, os.path.join(folder, name), budget)
            self._install(tmp, design_id, body_file, owner, overwrite, admin, summary=stored.get("summary"))
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return design_id

    def _install(self, tmp, design_id, body_file, owner, overwrite, admin, summary=None):
        """Move the checked bundle in folder `tmp` in as `design_id` (a design it replaces stays
        whole until the new one is in place); `summary`: its store_summary, if known already."""
        with open(os.path.join(tmp, OWNER_FILE), "w", encoding="utf-8") as handle:
            json.dump({"owner": owner}, handle)
        with self._lock:
            target = os.path.join(self.folder, design_id)
            self._may_store(design_id, body_file, owner, overwrite, admin)  # again: others stored meanwhile
            old = None
            if os.path.isdir(target):
                old = tempfile.mkdtemp(prefix=".old-", dir=self.folder)
                os.replace(target, os.path.join(old, "design"))
            os.replace(tmp, target)
            self._summaries.pop(design_id, None)
            path = self._json(design_id)
            if summary is not None and path:
                self._summaries[design_id] = (os.stat(path).st_mtime_ns,
                                              dict(summary, id=design_id, owner=owner))
        if old:
            shutil.rmtree(old, ignore_errors=True)

    def folder_of(self, design_id):
        """The folder of a stored design's files."""
        return os.path.dirname(self.json_path(design_id))

    def owner(self, design_id):
        """The user who stored the design, or None (stored before owners were kept, or by the CLI)."""
        try:
            with open(os.path.join(self.folder, self._valid_id(design_id), OWNER_FILE), "r", encoding="utf-8") as f:
                value = json.load(f).get("owner")
            return value if isinstance(value, str) else None
        except (OSError, ValueError, AttributeError):
            return None

    def _may_store(self, design_id, body_file, owner, overwrite, admin):
        """Raise DesignExists / NotOwner unless a bundle named `design_id` with `body_file` may be
        stored now by `owner`."""
        if not isinstance(design_id, str) or not _ID.match(design_id):
            raise DesignError("the design's name %r is not a plain name" % (design_id,))
        if os.path.isdir(os.path.join(self.folder, design_id)):
            if not overwrite:
                raise DesignExists("a design named %s is stored already; replace it explicitly" % design_id)
            self.may_change(design_id, owner, admin)
        for other in self.summary():
            if other["id"] != design_id and other.get("body_file") == body_file:
                raise DesignExists("the design %s has the body file %s already; a G-code file could not "
                                   "tell the two apart" % (other["id"], body_file))

    def may_change(self, design_id, user, admin=False):
        """Raise NotOwner unless `user` may replace or delete the design: an admin, the user who
        stored it, or anyone for a design stored without an owner (by the CLI, or before owners
        were kept). The one ownership rule of every design command."""
        stored_by = self.owner(design_id)
        if not admin and stored_by is not None and stored_by != user:
            raise NotOwner("the design %s belongs to another user" % design_id)

    def delete(self, design_id, user=None, admin=True):
        """Delete a design (NotOwner unless `user` may change it; the default is the store's own
        caller, who may)."""
        with self._lock:
            target = os.path.join(self.folder, self._valid_id(design_id))
            if not os.path.isdir(target):
                raise DesignError("there is no design %r" % design_id)
            self.may_change(design_id, user, admin)
            shutil.rmtree(target)
            self._summaries.pop(design_id, None)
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

    def match(self, storage_path, disk_path, head=None):
        """(design id, how) for a G-code file: by hand-made association, else by object name
        (`head`: the file's first HEAD bytes, if read already).

        Where designs share a body file name (stored before that was refused) nothing is
        guessed: (None, "ambiguous")."""
        assoc = self._associations()
        if storage_path in assoc and assoc[storage_path] in self.ids():
            return assoc[storage_path], "association"
        names = mesh_names(disk_path, head)
        if not names:
            return None, None
        found = [i["id"] for i in self.summary() if i.get("body_file") in names]
        if len(found) > 1:
            return None, "ambiguous"
        return (found[0], "mesh") if found else (None, None)

    def json_path(self, design_id):
        """The .design.json file of a stored design, or DesignError."""
        path = self._json(self._valid_id(design_id))
        if path is None:
            raise DesignError("there is no design %r" % design_id)
        return path

    # -- internals
    def _valid_id(self, design_id):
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
        write_json(self._assoc_path, assoc)


#: What a file of a bundle may be called (a zip's member or an upload's part, without folders).
_FILE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,100}\.(design\.json|stl|3mf)$")


def _store_file(folder, name, source, budget):
    """Copy one bundle file (bytes, a path or a binary file object) into `folder` under its plain
    name (characters other than letters, digits, '.', '_', '-' made '_'); files that are not a
    bundle's are skipped. `budget` ([bytes left]) caps the total."""
    base = re.sub(r"[^A-Za-z0-9._-]", "_", os.path.basename(str(name).replace("\\", "/")))
    if not _FILE.match(base):
        return
    if isinstance(source, (bytes, bytearray)):
        source = io.BytesIO(source)
    elif isinstance(source, str):
        source = open(source, "rb")
    with source, open(os.path.join(folder, base), "wb") as out:
        while True:
            chunk = source.read(1 << 20)
            if not chunk:
                break
            budget[0] -= len(chunk)
            if budget[0] < 0:
                raise DesignError("the bundle is larger than %d MB" % (MAX_BUNDLE >> 20))
            out.write(chunk)


def _unzip(source, folder):
    """Stream the bundle files of a zip (bytes or a path) into `folder`; what the zip says of its
    sizes is not trusted, the bytes are counted."""
    if isinstance(source, (bytes, bytearray)):
        source = io.BytesIO(source)
    try:
        with zipfile.ZipFile(source) as z:
            budget = [MAX_BUNDLE]
            for info in z.infolist():
                if not info.is_dir():
                    _store_file(folder, info.filename, z.open(info), budget)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, NotImplementedError, EOFError):
        raise DesignError("the uploaded file is not a zip archive this can read") from None
