"""Processing of G-code files in OctoPrint's file storage: uploads and slicing results on their way
in (the preprocessor hook), stored files on request, and the metadata a processed file carries.

The engine runs in a worker child in one of the engine's slots (`jobs.runner`). An upload is read
once here, as it is copied in (its head kept for the processed mark and the object names); the
child reads it to scan and to splice. No Flask here: refusals are `errors.Refused`.
"""

import concurrent.futures
import os
import re
import tempfile
import time

from flask_babel import gettext
from octoprint.filemanager import valid_file_type
from octoprint.filemanager.util import DiskFileWrapper

from . import __version__
from .designs import HEAD
from .engine import mark
from .errors import BadRequest, NotFound, Printing, worker_failure
from .jobs.runner import SLOTS

#: What a process that died mid-way (power cut, OOM killer) leaves in the data folder, removed at
#: start-up ("check" logs: an older version's name for the "read" job's).
LEFTOVER = re.compile(r"^((upload|process|draw|calibration)-.*\.gcode(\.mag)?|(engine|read|check|draw)-\d+\.log)$")
TOTALS = ("cells_injected", "cells_not_injectable", "blocks", "liquid_ml", "added_time_s", "refills")


class Processor:
    """`notify(level, text, **extra)` shows a message; `message(dict)` sends a plugin message to
    the browsers; `asked(flag)` says whether the current upload asked to "select" or "print";
    `in_request()` whether this thread is serving an HTTP request (it never waits for a slot)."""

    def __init__(self, config, files, printer, store, runner, folder, identifier, notify, message, asked, logger):
        self._config = config
        self._files = files
        self._printer = printer
        self._store = store
        self._runner = runner
        self._folder = folder
        self._id = identifier
        self._notify = notify
        self._message = message
        self._asked = asked
        self._logger = logger
        self._own_adds = set()  # paths this plugin is adding itself: never processed again
        self._pending_meta = {}
        self._select_after = {}
        self._deferred = {}  # upload path -> (design, print?, select?): processed once stored
        self._later = concurrent.futures.ThreadPoolExecutor(SLOTS, thread_name_prefix="magnetophoretic-later")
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
        original, head = self._copy_in(file_object)
        keep = DiskFileWrapper(file_object.filename, original, move=True)
        if mark.sealed(original, head[:mark.HEAD]):
            return keep  # already processed: never twice
        design_id, how = self._store.match(path, original, head=head)
        if how == "ambiguous":
            self._notify("warning", gettext("%(file)s was stored unprocessed: several designs have its body; "
                                            "associate one and process it", file=path))
        if design_id is None:
            return keep
        sliced = bool(links) and any(kind == "model" for kind, _ in links)
        processed = original + ".mag"
        result = self._run_engine(original, self._store.json_path(design_id), processed, path)
        if result.get("kind") == "busy" and not sliced:
            # every slot is taken and this is a request thread: stored now, processed once OctoPrint
            # has stored it and a slot is free (the upload does not wait for one)
            _unlink(processed)
            self._deferred[path] = (design_id, self._asked("print"), self._asked("select"))
            self._notify("info", gettext("%(file)s is stored; it is processed as soon as the files before it are "
                                         "done.", file=path), path=path)
            return keep
        if not result.get("ok"):
            level = "warning" if result.get("kind") == "foreign" else "error"
            self._notify(level, gettext("%(file)s was stored unprocessed: %(reason)s", file=path,
                                        reason=result.get("error", "?")))
            _unlink(processed)
            return keep
        report = result["report"]
        if report.get("already_processed"):  # injection blocks, but no seal: changed after processing
            _unlink(processed)
            self._notify("warning", gettext("%(file)s holds injection blocks but was changed after it was processed: "
                                            "it was stored as it is. Process the slicer's file instead.", file=path))
            return keep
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

    def _copy_in(self, file_object):
        """Copy an upload's stream to a file of ours: (its path, its first HEAD bytes), so what the
        preprocessor must know of it (the mark, the object names) needs no second read."""
        fd, original = tempfile.mkstemp(prefix="upload-", suffix=".gcode", dir=self._folder)
        head = bytearray()
        with os.fdopen(fd, "wb") as out:
            stream = file_object.stream()
            try:
                for chunk in iter(lambda: stream.read(1 << 20), b""):
                    if len(head) < HEAD:
                        head += chunk[:HEAD - len(head)]
                    out.write(chunk)
            finally:
                stream.close()
        return original, bytes(head)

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
        result = self._run_engine(disk, self._store.json_path(design_id), tmp, path)
        if not result.get("ok"):
            _unlink(tmp)
            raise worker_failure(result, "processing")
        if result["report"].get("already_processed"):
            _unlink(tmp)
            raise BadRequest("%s is processed already (or holds injection blocks): process the slicer's file" % path)
        target = self.processed_name(path)
        if self.is_being_printed(target):
            _unlink(tmp)
            raise Printing("%s is being printed; it cannot be replaced now" % target)
        self.add_own(target, DiskFileWrapper(os.path.basename(target), tmp, move=True))
        self._after_processing(target, result["report"], design_id, print_it=False)
        return {"ok": True, "path": target, "totals": result["report"]["totals"]}

    def store_generated(self, job, result):
        """A design a child of this plugin wrote and proved (`result["stored"]`: the editor's, the
        calibration's test panel): into the design store without a second reading, and its body
        into the file list."""
        stored = result["stored"]
        design_id = self._store.add_proved(result["design"], stored, owner=job.get("owner"), overwrite=True)
        target = stored["body_file"]
        if self.is_being_printed(target):
            raise Printing("%s is being printed; it cannot be replaced now" % target)
        body = os.path.join(self._store.folder_of(design_id), target)
        self.add_own(target, DiskFileWrapper(target, body, move=False))
        self._notify("designs", gettext("Design %(name)s stored: %(cells)d cells; %(file)s is in the file list",
                                        name=design_id, cells=stored["summary"]["cells"], file=target))
        # ("design" was the child's path in a work folder that is removed now: never shown)
        return {"design_id": design_id, "body_path": target, "design": None}

    def print_lines(self, name, lines):
        """Store `lines` as the G-code file `name` (the plugin's own: never processed) and print it
        (the calibration's target and wells)."""
        fd, tmp = tempfile.mkstemp(prefix="calibration-", suffix=".gcode", dir=self._folder)
        with os.fdopen(fd, "w", encoding="ascii", newline="\n") as out:
            out.write("\n".join(lines) + "\n")
        self.add_own(name, DiskFileWrapper(name, tmp, move=True))
        self._printer.select_file(self._files.path_on_disk("local", name), False, printAfterSelect=True)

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
                "plan": [[b["layer"], b["cells"]] for b in report["blocks"]],
                # print = design + offset: the live print view shows the design's cells where they print
                "registration": (report.get("registration") or {}).get("offset")}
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

    def close(self):
        """At shutdown: uploads still waiting to be processed are left as they were stored."""
        self._later.shutdown(wait=False, cancel_futures=True)

    # -- uploads processed later (every slot was taken when they came)
    def _process_later(self, path, design_id, print_it, select_it):
        """Process the stored upload `path` as its upload would have been (in this plugin's own
        thread, waiting for a slot): the processed copy beside it, or in folder mode in its place
        with the original moved to the originals folder; then select or print it as the upload
        asked (a print OctoPrint started from the original is held at its start and replaced)."""
        try:
            if not self._files.file_exists("local", path) or design_id not in self._store.ids():
                return
            fd, tmp = tempfile.mkstemp(prefix="process-", suffix=".gcode", dir=self._folder)
            os.close(fd)
            result = self._run_engine(self._files.path_on_disk("local", path), self._store.json_path(design_id), tmp,
                                      path, wait=True)
            report = result.get("report") or {}
            if not result.get("ok") or report.get("already_processed"):
                _unlink(tmp)
                reason = result.get("error") or "it holds injection blocks but was changed after it was processed"
                self._notify("warning" if result.get("kind") == "foreign" else "error",
                             gettext("%(file)s was stored unprocessed: %(reason)s", file=path, reason=reason))
                return
            target = self.processed_name(path)
            if self._config.get("output.mode") == "folder" and not self.is_being_printed(path):
                folder = self._config.get("output.folder")
                self._files.add_folder("local", folder, ignore_existing=True)
                self._own_adds.add(path)
                try:
                    self._files.move_file("local", path, self._files.join_path("local", folder,
                                                                                 os.path.basename(path)))
                finally:
                    self._own_adds.discard(path)
                target = path
            if self.is_being_printed(target):
                _unlink(tmp)
                self._notify("error", gettext("%(file)s is being printed; it cannot be replaced now", file=target))
                return
            self.add_own(target, DiskFileWrapper(os.path.basename(target), tmp, move=True))
            self._after_processing(target, report, design_id, print_it=False)
            self._start_instead(path, target, print_it, select_it)
        except Exception:
            self._logger.exception("Processing %s later failed", path)
            self._notify("error", gettext("Processing %(file)s failed; it was stored unchanged.", file=path))

    def _start_instead(self, original, target, print_it, select_it):
        """Select or print `target` as the upload of `original` asked; a print of the original that
        is held at its start (control.py pauses unprocessed design G-code) is cancelled first."""
        job = ((self._printer.get_current_job() or {}).get("file") or {}).get("path")
        if print_it and job == original and self._printer.is_paused():
            self._printer.cancel_print()
            deadline = time.time() + 30
            while not self._printer.is_ready() and time.time() < deadline:
                time.sleep(0.2)
        if (print_it or select_it) and self._printer.is_ready():
            self._printer.select_file(self._files.path_on_disk("local", target), False, bool(print_it))

    # -- file events
    def on_file_added(self, payload):
        path = payload.get("path")
        pending = self._pending_meta.pop(path, None)
        if pending and payload.get("storage") == "local":
            meta, text = pending
            self._files.set_additional_metadata("local", payload["path"], self._id, meta, overwrite=True)
            self._notify("processed", text, path=payload["path"], report={k: meta[k] for k in TOTALS})
        later = self._deferred.pop(path, None)
        if later and payload.get("storage") == "local":
            self._later.submit(self._process_later, path, *later)

    def on_file_selected(self, payload):
        target = self._select_after.pop(payload.get("path"), None)
        if target and self._printer.is_ready():
            self._printer.select_file(self._files.path_on_disk("local", target), False, False)

    # -- the engine in a worker child
    def _run_engine(self, src, design_json, out, label, wait=None):
        """Inject `src` into `out` in a worker child in an engine slot: the worker's result message
        (kind "busy" when no slot was free; `wait`: for as long as it takes, in the plugin's own
        threads)."""
        job = {"src": src, "design": design_json, "out": out, "settings": self._config.engine().as_nested()}

        def progress(msg):
            if "progress" in msg:
                self._message({"type": "progress", "path": label, "progress": msg["progress"]})

        result = self._runner.run("inject", job, "engine", progress, wait=wait)
        if result.get("kind") == "internal" and not result.get("ok"):
            result["error"] = "the engine failed: " + result["error"]
        return result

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
        try:  # a copied mark line, or a processed file edited since, does not count
            return mark.sealed(self._files.path_on_disk("local", path))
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
