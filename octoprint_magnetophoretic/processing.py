"""Processing of G-code files in OctoPrint's file storage: uploads and slicing results on their way
in (the preprocessor hook), stored files on request, and the metadata a processed file carries.

The engine runs in a worker child (`worker`, through `children.run`); at most `ENGINE_SLOTS` run at
once. No Flask here: refusals are `errors.Refused`.
"""

import os
import re
import tempfile
import threading

from flask_babel import gettext
from octoprint.filemanager import valid_file_type
from octoprint.filemanager.util import DiskFileWrapper

from geometry.bundle import DesignError

from . import __version__, children
from .errors import BadRequest, Busy, NotFound, Printing

ENGINE_SLOTS = 2
MARK = b";MAGNETOPHORETIC PROCESSED"
#: What a process that died mid-way (power cut, OOM killer) leaves in the data folder.
LEFTOVER = re.compile(r"^((upload|process)-.*\.gcode(\.mag)?|(engine|check)-\d+\.log)$")
TOTALS = ("cells_injected", "cells_not_injectable", "blocks", "liquid_ml", "added_time_s", "refills")


class Processor:
    """`notify(level, text, **extra)` shows a message; `message(dict)` sends a plugin message to
    the browsers; `asked(flag)` says whether the current upload asked to "select" or "print"."""

    def __init__(self, config, files, printer, store, folder, identifier, notify, message, asked, logger):
        self._config = config
        self._files = files
        self._printer = printer
        self._store = store
        self._folder = folder
        self._id = identifier
        self._notify = notify
        self._message = message
        self._asked = asked
        self._logger = logger
        self._slots = threading.BoundedSemaphore(ENGINE_SLOTS)
        self._own_adds = set()  # paths this plugin is adding itself: never processed again
        self._pending_meta = {}
        self._select_after = {}
        for name in os.listdir(folder):
            if LEFTOVER.match(name):
                _unlink(os.path.join(folder, name))

    # -- uploads and slicing results
    def preprocess(self, path, file_object, links=None):
        """The preprocessor hook: the original stored unchanged and the processed file beside it
        (or the processed file in its place, the original moved to a folder)."""
        if not valid_file_type(path, type="gcode") or path in self._own_adds:
            return file_object
        if not self._config.get("processing.enabled"):
            return file_object
        try:
            return self._preprocess(path, file_object, links)
        except Exception:
            self._logger.exception("Processing %s failed; stored unchanged", path)
            self._notify("error", gettext("Processing %(file)s failed; it was stored unchanged.", file=path))
            return file_object

    def _preprocess(self, path, file_object, links):
        fd, original = tempfile.mkstemp(prefix="upload-", suffix=".gcode", dir=self._folder)
        with os.fdopen(fd, "wb") as out:
            stream = file_object.stream()
            try:
                while True:
                    chunk = stream.read(1 << 20)
                    if not chunk:
                        break
                    out.write(chunk)
            finally:
                stream.close()
        keep = DiskFileWrapper(file_object.filename, original, move=True)
        with open(original, "rb") as handle:
            if MARK in handle.read(64 << 10):
                return keep  # already processed: never twice
        design_id, how = self._store.match(path, original)
        if how == "ambiguous":
            self._notify("warning", gettext("%(file)s was stored unprocessed: several designs have its body; "
                                            "associate one and process it", file=path))
        if design_id is None:
            return keep
        sliced = bool(links) and any(kind == "model" for kind, _ in links)
        processed = original + ".mag"
        result = self._run_engine(original, self._store.json_path(design_id), processed, path)
        if not result.get("ok"):
            level = "warning" if result.get("kind") == "foreign" else "error"
            self._notify(level, gettext("%(file)s was stored unprocessed: %(reason)s", file=path,
                                        reason=result.get("error", "?")))
            _unlink(processed)
            return keep
        report = result["report"]
        if sliced or self._config.get("output.mode") == "folder":
            # the processed file takes the name; the original is kept in the originals folder
            if not sliced:
                folder = self._config.get("output.folder")
                target = self._files.join_path("local", folder, os.path.basename(path))
                self._files.add_folder("local", folder, ignore_existing=True)
                self.add_own(target, keep)
            self._after_processing(path, report, design_id, print_it=False, stored_later=True)
            return DiskFileWrapper(file_object.filename, processed, move=True)
        target = self.processed_name(path)
        self.add_own(target, DiskFileWrapper(os.path.basename(target), processed, move=True))
        self._after_processing(target, report, design_id, print_it=self._asked("print"), original=path)
        return keep

    # -- stored files
    def process_stored(self, path, design_id=None):
        """Process a stored G-code file with its design (or `design_id`): {"ok", "path", "totals"};
        Busy when every engine slot is taken, Printing when the result would replace the file
        being printed, NotFound / BadRequest for files and designs that do not fit."""
        if not self._files.file_exists("local", path) or not valid_file_type(path, type="gcode"):
            raise NotFound("no such G-code file")
        disk = self._files.path_on_disk("local", path)
        if design_id is None:
            design_id, _ = self._store.match(path, disk)
        if design_id is None or design_id not in self._store.ids():
            raise BadRequest("no design belongs to %s; associate one" % path)
        fd, tmp = tempfile.mkstemp(prefix="process-", suffix=".gcode", dir=self._folder)
        os.close(fd)
        result = self._run_engine(disk, self._store.json_path(design_id), tmp, path, wait=False)
        if not result.get("ok"):
            _unlink(tmp)
            if result.get("kind") == "busy":
                raise Busy(result["error"])
            return result
        target = self.processed_name(path)
        if self.is_being_printed(target):
            _unlink(tmp)
            raise Printing("%s is being printed; it cannot be replaced now" % target)
        self.add_own(target, DiskFileWrapper(os.path.basename(target), tmp, move=True))
        self._after_processing(target, result["report"], design_id, print_it=False)
        return {"ok": True, "path": target, "totals": result["report"]["totals"]}

    def add_design_body(self, design):
        """Put a stored design's body file into the file list (the editor's result)."""
        target = design.body_file
        if self.is_being_printed(target):
            raise Printing("%s is being printed; it cannot be replaced now" % target)
        self.add_own(target, DiskFileWrapper(target, os.path.join(design.folder, target), move=False))
        return target

    def add_own(self, target, wrapper):
        self._own_adds.add(target)
        try:
            self._files.add_file("local", target, wrapper, allow_overwrite=True)
        finally:
            self._own_adds.discard(target)

    def processed_name(self, path):
        suffix = self._config.get("output.suffix")
        folder, name = os.path.split(path)
        stem, ext = os.path.splitext(name)
        name = stem + suffix + (ext or ".gcode")
        return self._files.join_path("local", folder, name) if folder else name

    def _after_processing(self, target, report, design_id, print_it, original=None, stored_later=False):
        t = report["totals"]
        meta = {"design": design_id, "version": __version__, "strategies": report.get("strategies"),
                "plan": [[b["layer"], b["cells"]] for b in report["blocks"]]}
        meta.update({k: t[k] for k in TOTALS})
        text = gettext("%(file)s: %(cells)d cells in %(blocks)d blocks, %(ml).2f ml of liquid", file=target,
                       cells=t["cells_injected"], blocks=t["blocks"], ml=t["liquid_ml"])
        # "processed" tells the browsers the file and its plan are there: sent once the metadata is
        if self._files.file_exists("local", target) and not stored_later:
            self._files.set_additional_metadata("local", target, self._id, meta, overwrite=True)
            self._notify("processed", text, path=target, report=t)
        else:  # the file is stored once the preprocessor returns: FileAdded sets the metadata
            self._pending_meta[target] = (meta, text)
        if print_it and self._printer.is_ready():
            self._printer.select_file(self._files.path_on_disk("local", target), False, True)
        elif original and self._asked("select"):
            self._select_after[original] = target

    # -- file events
    def on_file_added(self, payload):
        pending = self._pending_meta.pop(payload.get("path"), None)
        if pending and payload.get("storage") == "local":
            meta, text = pending
            self._files.set_additional_metadata("local", payload["path"], self._id, meta, overwrite=True)
            self._notify("processed", text, path=payload["path"], report={k: meta[k] for k in TOTALS})

    def on_file_selected(self, payload):
        target = self._select_after.pop(payload.get("path"), None)
        if target and self._printer.is_ready():
            self._printer.select_file(self._files.path_on_disk("local", target), False, False)

    # -- the engine in a worker child
    def _run_engine(self, src, design_json, out, label, wait=True):
        """Inject `src` into `out` in a worker child: the worker's result message. `wait` False
        answers at once (kind "busy") when every slot is taken."""
        timeout = self._config.get("processing.timeout")
        if not self._slots.acquire(timeout=timeout if wait else 0):
            return {"ok": False, "kind": "busy", "error": "%d files are being processed; try again shortly" % ENGINE_SLOTS}
        try:
            job = {"src": src, "design": design_json, "out": out, "settings": self._config.engine().as_nested()}

            def progress(msg):
                if "progress" in msg:
                    self._message({"type": "progress", "path": label, "progress": msg["progress"]})

            result = self._child("inject", job, timeout, "engine", progress)
        finally:
            self._slots.release()
        if result.get("kind") == "internal" and not result.get("ok"):
            result["error"] = "the engine failed: " + result["error"]
        return result

    def draw(self, path, design_id, picture=None, test_picture=None, text=None, fit=None, append=False,
             preview=False, cells=False):
        """A drawing of a picture (one of: a file on disk, a test picture's name, a text) onto the
        design printed by the stored G-code `path`, stored beside it as <name>.draw.gcode (or, with
        `append`, the print followed by the drawing, <name>.drawn.gcode): {"ok", "path", "report"}. `preview`:
        nothing is stored, {"ok", "design", "report"} (+ the cells' "triangles" and "counts" with
        `cells`)."""
        if not self._files.file_exists("local", path) or not valid_file_type(path, type="gcode"):
            raise NotFound("no such G-code file")
        if design_id is None:
            design_id, _ = self._store.match(path, self._files.path_on_disk("local", path))
        if design_id is None or design_id not in self._store.ids():
            raise BadRequest("no design belongs to %s; name one" % path)
        folder, name = os.path.split(path)
        target = os.path.splitext(name)[0] + (".drawn.gcode" if append else ".draw.gcode")
        target = self._files.join_path("local", folder, target) if folder else target
        if not preview and self.is_being_printed(target):
            raise Printing("%s is being printed; it cannot be replaced now" % target)
        tmp = None
        if not preview:
            fd, tmp = tempfile.mkstemp(prefix="draw-", suffix=".gcode", dir=self._folder)
            os.close(fd)
        if not self._slots.acquire(timeout=0):
            _unlink(tmp)
            raise Busy("%d files are being processed; try again shortly" % ENGINE_SLOTS)
        try:
            job = {"design": self._store.json_path(design_id), "gcode": self._files.path_on_disk("local", path),
                   "out": tmp, "settings": self._config.engine().as_nested(), "picture": picture,
                   "test_picture": test_picture, "text": text, "fit": fit or {}, "append": bool(append),
                   "preview": bool(preview), "cells": bool(cells)}
            result = self._child("draw", job, self._config.get("processing.timeout"), "draw")
        finally:
            self._slots.release()
        if not result.get("ok"):
            _unlink(tmp)
            error = result.get("error") or "the drawing failed"
            if result.get("kind") in ("picture", "draw", "gcode", "design", "settings", "memory"):
                raise BadRequest(error)
            raise RuntimeError("the drawing failed: " + error)
        if preview:
            return dict(result, design=design_id, path=path)
        self.add_own(target, DiskFileWrapper(os.path.basename(target), tmp, move=True))
        return {"ok": True, "path": target, "design": design_id, "report": result["report"]}

    def check_bundle(self, design_json):
        """Read a design bundle whole in a worker child with the memory and time limits (the
        store's check): (name, body file), or DesignError with the reason."""
        result = self._child("check", {"check": design_json}, self._config.get("processing.timeout"), "check")
        if not result.get("ok"):
            reason = result.get("error") or "it could not be read"
            if result.get("kind") == "internal":
                reason = "the bundle could not be read: " + reason
            raise DesignError(reason)
        return result["name"], result["body_file"]

    def _child(self, job_name, job, timeout, what, progress=None):
        log = os.path.join(self._folder, "%s-%d.log" % (what, threading.get_ident()))
        try:
            return children.run(job_name, job, timeout, log,
                                memory=self._config.memory("processing"), on_progress=progress or (lambda msg: None))
        finally:
            _unlink(log)

    # -- what a stored file is
    def storage_path(self, path):
        """The storage path of an existing local file named in a request, or Refused.

        OctoPrint's storage refuses paths that leave the uploads folder (ValueError)."""
        if not isinstance(path, str) or not path or "\0" in path:
            raise BadRequest("a file path is needed")
        try:
            storage = self._files.path_in_storage("local", self._files.path_on_disk("local", path))
        except Exception:
            raise BadRequest("invalid path") from None
        if not self._files.file_exists("local", storage):
            raise NotFound("no such file")
        return storage

    def metadata(self, path):
        """This plugin's metadata of a local file, or None. (OctoPrint 1.11's
        FileManager.get_additional_metadata drops its result, so the whole record is read.)"""
        try:
            return (self._files.get_metadata("local", path) or {}).get(self._id)
        except Exception:
            return None

    def design_for(self, path):
        try:
            disk = self._files.path_on_disk("local", path)
            return self._store.match(path, disk)[0] if os.path.isfile(disk) else None
        except Exception:
            return None

    def is_processed(self, payload):
        path = (payload or {}).get("path")
        if not path or (payload or {}).get("origin") != "local":
            return False
        if self.metadata(path):
            return True
        try:
            with open(self._files.path_on_disk("local", path), "rb") as handle:
                return MARK in handle.read(64 << 10)
        except OSError:
            return False

    def is_being_printed(self, path):
        if not (self._printer.is_printing() or self._printer.is_paused()):
            return False
        return ((self._printer.get_current_job() or {}).get("file") or {}).get("path") == path

    def processed_files(self):
        """Local G-code files that carry an injection plan (processed by this plugin)."""
        found = []

        def walk(entries):
            for entry in (entries or {}).values():
                if entry.get("type") == "folder":
                    walk(entry.get("children"))
                elif entry.get("type") == "machinecode":
                    meta = self.metadata(entry["path"])
                    if meta and "plan" in meta:
                        found.append(entry["path"])

        walk(self._files.list_files("local", recursive=True).get("local"))
        return sorted(found)


def _unlink(path):
    if not path:
        return
    try:
        os.unlink(path)
    except OSError:
        pass
