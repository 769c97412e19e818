"""The design editor's routes (the Magnetophoretic tab): parameters, model and preview requests,
the generation job, downloads, and the injection plan of processed files. The work itself is the
`Editor`'s (children); these routes check permissions, paths and parameters, then delegate.
"""

import io
import os
import zipfile

import flask
import octoprint.plugin
from octoprint.access.permissions import Permissions

from geometry import cells as cellgeom
from geometry import job as design_job
from geometry import needle
from geometry.bundle import DesignError, safe_name
from geometry.picture import TEST_PICTURES

from ..slicers import cura as slicer
from .api import json_object, replies, user_name
from ..engine.draw import FIT
from ..errors import BadRequest, NotFound
from ..processing import TOTALS
from ..jobs.editor import MODEL_BYTES_PER_FACE
from ..slicers.plugins import SLICER

#: Model files the editor takes (OctoPrint knows STL; the others are added to its file types).
MODEL_TYPES = ("stl", "obj", "3mf", "ply")


def public(job):
    """A job without its (large) result, for polling and socket messages."""
    if not job:
        return job
    out = dict(job)
    result = out.pop("result", None)
    if result:
        out["summary"] = result.get("summary")
        out["design_id"] = result.get("design_id")
        out["body_path"] = result.get("body_path")
    return out


class EditorApi(octoprint.plugin.BlueprintPlugin):
    """Routes of the editor tab; a mixin of the plugin class (`self._editor`, `_config`, ...)."""

    @octoprint.plugin.BlueprintPlugin.route("/editor/parameters", methods=["GET"])
    @Permissions.FILES_LIST.require(403)
    def editor_parameters(self):
        gauge = self._config.engine()["injector.needle_gauge"]
        return flask.jsonify({"parameters": [_row(p) for p in design_job.PARAMETERS], "shown": list(design_job.SHOWN),
                              "choice_text": design_job.CHOICE_TEXT, "gauge": gauge, "needle_od": needle.outer_diameter(gauge),
                              "sizes": {shape: design_job.size_bounds(shape, gauge) for shape in cellgeom.SHAPES},
                              "layer_height": slicer.DEFAULT_PROFILE["layer_height"], "slicer": SLICER,
                              "slicer_ready": self.is_slicer_configured(), "formats": list(MODEL_TYPES),
                              "draw_fit": [_row(f) for f in FIT], "test_pictures": list(TEST_PICTURES),
                              # the model file the editor refuses unread (jobs.editor._check_file)
                              "max_model_bytes": MODEL_BYTES_PER_FACE * self._config.get("editor.max_faces"),
                              "job": public(self._editor.job()) if self._editor else None})

    @octoprint.plugin.BlueprintPlugin.route("/editor/model", methods=["POST"])
    @Permissions.FILES_UPLOAD.require(403)  # a preview runs native code on the server: upload rights
    @replies
    def editor_model(self):
        return self._editor_request("model")

    @octoprint.plugin.BlueprintPlugin.route("/editor/preview", methods=["POST"])
    @Permissions.FILES_UPLOAD.require(403)
    @replies
    def editor_preview(self):
        return self._editor_request("preview")

    @octoprint.plugin.BlueprintPlugin.route("/editor/outline", methods=["POST"])
    @Permissions.FILES_UPLOAD.require(403)
    @replies
    def editor_outline(self):
        """An own cell outline from an SVG file's text ({"svg"}): its points, read in the preview
        child (nothing it refers to is fetched or run), or the reason it cannot be one (400)."""
        from geometry.outline import MAX_BYTES

        svg = json_object().get("svg")
        if not isinstance(svg, str) or not svg.strip():
            raise BadRequest("send the SVG file's text")
        if len(svg.encode("utf-8")) > MAX_BYTES:
            raise BadRequest("the SVG file is larger than %d kB" % (MAX_BYTES >> 10))
        return _answer(self._editor.outline(svg))

    @octoprint.plugin.BlueprintPlugin.route("/editor/generate", methods=["POST"])
    @Permissions.FILES_UPLOAD.require(403)
    @replies
    def editor_generate(self):
        data = json_object()
        path, disk = self._model_path(data.get("path"))
        settings = self._config.engine()
        params = _params(data.get("params"), settings["injector.needle_gauge"])
        name = safe_name(data.get("name") or os.path.splitext(os.path.basename(path))[0])
        job = self._editor.start(disk, params, settings["injector.needle_gauge"], self._config.get("editor.max_faces"),
                                 name, path, layer_height=slicer.DEFAULT_PROFILE["layer_height"],
                                 timeout=self._config.get("editor.timeout"), owner=user_name(),
                                 settings=settings.as_nested())
        return flask.jsonify(public(job))

    @octoprint.plugin.BlueprintPlugin.route("/editor/session", methods=["GET"])
    @Permissions.FILES_UPLOAD.require(403)
    def editor_session(self):
        """This user's editor state, checked again: a model that is gone, parameters out of bounds
        and a name that is not plain are left out (the editor then keeps its defaults)."""
        return flask.jsonify(self._checked_session(self._sessions.read(user_name())))

    @octoprint.plugin.BlueprintPlugin.route("/editor/session", methods=["PUT"])
    @Permissions.FILES_UPLOAD.require(403)
    @replies
    def editor_session_put(self):
        state = self._checked_session(json_object(), strict=True)
        self._keep_session(state)
        return flask.jsonify({k: v for k, v in state.items() if k != "paint"})  # (the painting is the caller's)

    @octoprint.plugin.BlueprintPlugin.route("/editor/open", methods=["POST"])
    @Permissions.FILES_UPLOAD.require(403)
    @replies
    def editor_open(self):
        """A stored design back in the editor: its parameters, its model when that is among the
        uploads (by the path the editor gave it, else by the file's name), and its name, kept as
        this user's editor state; `model_missing` names a model that is not here."""
        data = json_object()
        design_id = data.get("design")
        if not isinstance(design_id, str) or design_id not in self._store.ids():
            raise NotFound("there is no stored design of that name")
        try:
            design = self._store.get(design_id)
        except DesignError as exc:
            raise BadRequest(str(exc)) from None
        params = dict(design.parameters or {})
        wanted = params.get("model")
        state = self._checked_session({"params": params, "name": design_id, "paint": params.get("paint"),
                                       "model": self._find_model(wanted) if isinstance(wanted, str) else None})
        self._keep_session(state)
        missing = None
        if "model" not in state:
            missing = os.path.basename(wanted) if isinstance(wanted, str) and wanted else None
        return flask.jsonify(dict(state, design=design_id, model_missing=missing))

    def _keep_session(self, state):
        """`state` kept as this user's editor state (too large a state: 400)."""
        try:
            self._sessions.write(user_name(), state)
        except ValueError as exc:
            raise BadRequest(str(exc)) from None

    def _find_model(self, wanted):
        """The storage path of the uploaded model `wanted` names: that path if it is a model here,
        else the first model (by path) with the same file name; None if there is none."""
        try:
            path = self._model_path(wanted)[0]
            if self._file_manager.file_exists("local", path):
                return path
        except Exception:
            pass
        name = os.path.basename(wanted.replace("\\", "/")).lower()
        found = []

        def walk(entries):
            for entry in (entries or {}).values():
                if entry.get("type") == "folder":
                    walk(entry.get("children"))
                elif entry.get("name", "").lower() == name and entry.get("path"):
                    found.append(entry["path"])

        walk(self._file_manager.list_files("local", recursive=True).get("local"))
        found = [p for p in sorted(found) if os.path.splitext(p)[1].lower().lstrip(".") in MODEL_TYPES]
        return found[0] if found else None

    def _checked_session(self, raw, strict=False):
        """{"model", "params", "name"} of `raw` that hold; with `strict` a bad part is refused (400)."""
        out = {}
        model = raw.get("model")
        if model:
            try:
                out["model"] = self._model_path(model)[0]
                if not self._file_manager.file_exists("local", out["model"]):
                    raise NotFound("no such model")
            except Exception as exc:
                out.pop("model", None)
                if strict and not isinstance(exc, NotFound):
                    raise BadRequest("model: %s" % exc) from None
        params = raw.get("params")
        if isinstance(params, dict):
            shown = {k: v for k, v in params.items() if k in design_job.SHOWN or k in ("regions", "outline", "access_at")}
            try:
                _params(shown, self._config.engine()["injector.needle_gauge"])
                out["params"] = shown
            except ValueError as exc:
                if strict:
                    raise BadRequest(str(exc)) from None
        if raw.get("paint") is not None and out.get("model"):
            from geometry.paint import PaintError, check as check_paint

            try:
                out["paint"] = check_paint(raw["paint"])
            except PaintError as exc:
                if strict:
                    raise BadRequest("paint: %s" % exc) from None
        name = raw.get("name")
        if isinstance(name, str) and name.strip():
            try:
                out["name"] = safe_name(name)
            except Exception:
                if strict:
                    raise BadRequest("the design name is not a plain name") from None
        return out

    @octoprint.plugin.BlueprintPlugin.route("/editor/slice/cancel", methods=["POST"])
    @Permissions.SLICE.require(403)
    @replies
    def editor_slice_cancel(self):
        """Cancel the editor's slice of a body (the plugin's own slicers; OctoPrint's API has no cancel)."""
        path = self._processor.storage_path(json_object().get("path"))
        disk = self._file_manager.path_on_disk("local", path)
        return flask.jsonify({"ok": True, "cancelled": self.cancel_slicing_of(disk)})

    @octoprint.plugin.BlueprintPlugin.route("/editor/job", methods=["GET"])
    @Permissions.FILES_LIST.require(403)
    def editor_job(self):
        return flask.jsonify({"job": self._editor.job()})

    @octoprint.plugin.BlueprintPlugin.route("/editor/cancel", methods=["POST"])
    @Permissions.FILES_UPLOAD.require(403)
    @replies
    def editor_cancel(self):
        self._editor.cancel()
        return flask.jsonify({"ok": True})

    @octoprint.plugin.BlueprintPlugin.route("/editor/download/<design_id>/<kind>", methods=["GET"])
    @Permissions.FILES_DOWNLOAD.require(403)
    @replies
    def editor_download(self, design_id, kind):
        try:
            design = self._store.get(design_id)
            json_path = self._store.json_path(design_id)
        except DesignError as exc:
            raise NotFound(str(exc)) from None
        files = {"body": design.body_file, "cells": design.cells_file, "design": os.path.basename(json_path)}
        if kind in files:
            return flask.send_file(os.path.join(design.folder, files[kind]), as_attachment=True,
                                   download_name=files[kind])
        if kind != "bundle":
            raise NotFound("download one of body, cells, design, bundle")
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
            for name in files.values():
                z.write(os.path.join(design.folder, name), name)
        buffer.seek(0)
        return flask.send_file(buffer, as_attachment=True, download_name=design_id + ".design.zip",
                               mimetype="application/zip")

    @octoprint.plugin.BlueprintPlugin.route("/editor/plan", methods=["GET"])
    @Permissions.FILES_LIST.require(403)
    @replies
    def editor_plan(self):
        """Which cells are injected after which layer, for a processed G-code file."""
        path = self._processor.storage_path(flask.request.args.get("path"))
        meta = self._processor.metadata(path)
        if not meta or "plan" not in meta:
            raise NotFound("%s has no injection plan: it was not processed" % path)
        cells = {}
        try:
            cells = {c["id"]: c["centre"] for c in self._store.get(meta.get("design")).cells}
        except DesignError:
            pass
        analysis = (self._file_manager.get_metadata("local", path) or {}).get("analysis") or {}
        return flask.jsonify({"path": path, "design": meta.get("design"), "plan": meta["plan"],
                              "totals": {k: meta.get(k) for k in TOTALS}, "strategies": meta.get("strategies"),
                              "centres": cells, "print_time_s": analysis.get("estimatedPrintTime")})

    @octoprint.plugin.BlueprintPlugin.route("/editor/processed", methods=["GET"])
    @Permissions.FILES_LIST.require(403)
    def editor_processed(self):
        """Local G-code files that carry an injection plan (processed by this plugin)."""
        return flask.jsonify({"files": self._processor.processed_files()})

    def _editor_request(self, op):
        data = json_object()
        path, disk = self._model_path(data.get("path"))
        settings = self._config.engine()
        gauge = settings["injector.needle_gauge"]
        params = _params(data.get("params"), gauge)
        faces = self._config.get("editor.max_faces")
        if op == "model":
            reply = self._editor.model(disk, params, gauge, faces, label=path)
        else:
            reply = self._editor.preview(disk, params, gauge, faces, settings.as_nested(),
                                         slicer.DEFAULT_PROFILE["layer_height"], label=path)
        return _answer(reply)

    def _model_path(self, path):
        """(storage path, disk path) of a model file named in a request, or Refused."""
        storage = self._processor.storage_path(path)
        if os.path.splitext(storage)[1].lower().lstrip(".") not in MODEL_TYPES:
            raise BadRequest("%s is not a model file (%s)" % (storage, ", ".join(MODEL_TYPES)))
        return storage, self._file_manager.path_on_disk("local", storage)


def _answer(reply):
    """The preview child's `reply` as a response: the user's model or values 400, the child's
    deadline 504, a child that stopped 503."""
    if not reply.get("ok"):
        status = {"model": 400, "bounds": 400, "memory": 400, "timeout": 504}.get(reply.get("kind"), 503)
        return flask.make_response(flask.jsonify(reply), status)
    return flask.jsonify(reply)


def _row(p):
    """A schema row as the editor's fields read it (editor_fields.js)."""
    return {"key": p.key, "default": p.default, "lo": p.lo, "hi": p.hi, "step": p.step, "unit": p.unit,
            "choices": list(p.choices) if p.choices else None, "kind": p.kind, "label": p.label, "hint": p.hint,
            "off": None if p.off == "never" else p.off}


def _params(raw, gauge):
    """Checked design parameters from a request; CellBoundsError (kind "bounds") otherwise."""
    if raw is not None and not isinstance(raw, dict):
        raise BadRequest("params must be an object")
    try:
        return design_job.check_parameters(raw or {}, needle_gauge=gauge)
    except ValueError as exc:
        if isinstance(exc, cellgeom.CellBoundsError):
            raise
        raise cellgeom.CellBoundsError(str(exc)) from None
