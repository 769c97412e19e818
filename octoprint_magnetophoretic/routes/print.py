"""The live print view's routes: the state of the processed print (`monitor.PrintMonitor`), its plan
and cells for the 3D view, and the refill entry. Reading needs the status permission; the cells'
shapes also the file list's; entering a refill (it resumes the print) the print permission.

The browsers get each new state pushed (plugin message "print"); these routes serve a page that
opens or reloads mid-print.
"""

import threading

import flask
import octoprint.plugin
from octoprint.access.permissions import Permissions

from ..errors import BadRequest, NotFound
from .api import json_object, replies, require


class PrintApi(octoprint.plugin.BlueprintPlugin):
    """Reaches the service as `self._monitor`, the worker slots as `self._runner`, the store as
    `self._store`."""

    @octoprint.plugin.BlueprintPlugin.route("/print", methods=["GET"])
    @Permissions.STATUS.require(403)
    def print_state(self):
        return flask.jsonify({"state": self._monitor.state(), "permissions": {"refill": Permissions.PRINT.can()}})

    @octoprint.plugin.BlueprintPlugin.route("/print/plan", methods=["GET"])
    @Permissions.STATUS.require(403)
    @replies
    def print_plan(self):
        return flask.jsonify(self._monitor.plan())

    @octoprint.plugin.BlueprintPlugin.route("/print/cells", methods=["GET"])
    @Permissions.STATUS.require(403)
    @Permissions.FILES_LIST.require(403)
    @replies
    def print_cells(self):
        """The print's cells as triangles in the print's frame: at once when made before; else
        202 while a worker child makes them (the browsers are told "print_cells" when done);
        {"cells": null} when the print's design is not known (the view shows injection points)."""
        key, job = self._monitor.cells_job()
        if key is None:
            return flask.jsonify({"cells": None})
        cached = self._monitor.cached_cells(key)
        if cached is not None:
            return flask.jsonify({"cells": cached})
        try:
            job = dict(job, design=self._store.json_path(job["design"]))
        except Exception:
            raise NotFound("the print's design is no longer stored") from None
        if self._monitor.claim_cells(key):
            threading.Thread(target=self._make_cells, args=(key, job), daemon=True,
                             name="magnetophoretic-print-cells").start()
        return flask.make_response(flask.jsonify({"pending": True}), 202)

    def _make_cells(self, key, job):
        answer = None
        try:
            result = self._runner.run("cells", job, "print-cells", wait=True)
            if result.get("ok"):
                answer = {k: result[k] for k in ("ids", "triangles", "counts")}
        finally:
            self._monitor.keep_cells(key, answer)
        self._message({"type": "print_cells", "ok": answer is not None})

    @octoprint.plugin.BlueprintPlugin.route("/print", methods=["POST"])
    @replies
    def print_action(self):
        require(Permissions.PRINT)  # a refill resumes the print
        body = json_object()
        if body.get("action") != "refill":
            raise BadRequest("unknown action; the one action is refill")
        return flask.jsonify(self._monitor.refill(body.get("loaded_ml"), resume=body.get("resume", True) is not False))

