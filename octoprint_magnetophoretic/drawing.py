"""Drawing a picture with the magnet onto a print in OctoPrint's file storage (the /draw route's
work): the design matched, the drawing planned and written in a worker child in an engine slot,
the file stored beside the print. No Flask here: refusals are `errors.Refused`.
"""

import os
import tempfile

from octoprint.filemanager import valid_file_type
from octoprint.filemanager.util import DiskFileWrapper

from .errors import BadRequest, NotFound, Printing, worker_failure


class Drawing:
    """`processor`: the Processor, which adds the plugin's own files and says what is printing."""

    def __init__(self, config, files, store, runner, processor, folder):
        self._config = config
        self._files = files
        self._store = store
        self._runner = runner
        self._processor = processor
        self._folder = folder

    def draw(self, path, design_id, picture=None, test_picture=None, text=None, fit=None, append=False,
             preview=False, cells=False):
        """A drawing of a picture (one of: a file on disk, a test picture's name, a text) onto the
        design printed by the stored G-code `path`, stored beside it as <name>.draw.gcode (or, with
        `append`, the print followed by the drawing, <name>.drawn.gcode): {"ok", "path", "report"}.
        `preview`: nothing is stored, {"ok", "design", "report"} (+ the cells' "triangles" and
        "counts" with `cells`). Busy when no engine slot is free."""
        if not self._files.file_exists("local", path) or not valid_file_type(path, type="gcode"):
            raise NotFound("no such G-code file")
        if design_id is None:
            design_id, _ = self._store.match(path, self._files.path_on_disk("local", path))
        if design_id is None or design_id not in self._store.ids():
            raise BadRequest("no design belongs to %s; name one" % path)
        folder, name = os.path.split(path)
        target = os.path.splitext(name)[0] + (".drawn.gcode" if append else ".draw.gcode")
        target = self._files.join_path("local", folder, target) if folder else target
        if not preview and self._processor.is_being_printed(target):
            raise Printing("%s is being printed; it cannot be replaced now" % target)
        tmp = None
        if not preview:
            fd, tmp = tempfile.mkstemp(prefix="draw-", suffix=".gcode", dir=self._folder)
            os.close(fd)
        job = {"design": self._store.json_path(design_id), "gcode": self._files.path_on_disk("local", path),
               "out": tmp, "settings": self._config.engine().as_nested(), "picture": picture,
               "test_picture": test_picture, "text": text, "fit": fit or {}, "append": bool(append),
               "preview": bool(preview), "cells": bool(cells)}
        result = self._runner.run("draw", job, "draw")
        if not result.get("ok"):
            _unlink(tmp)
            raise worker_failure(result, "the drawing")  # busy: 429
        if preview:
            return dict(result, design=design_id, path=path)
        self._processor.add_own(target, DiskFileWrapper(os.path.basename(target), tmp, move=True))
        return {"ok": True, "path": target, "design": design_id, "report": result["report"]}


def _unlink(path):
    if path:
        try:
            os.unlink(path)
        except OSError:
            pass
