"""The design editor's jobs, run in the worker child (`worker serve` and `worker generate`) so that
native code (trimesh, manifold3d, shapely) that aborts or runs out of memory ends the child, never
the OctoPrint server.

`serve` reads one JSON request per line on stdin and answers one JSON line on stdout; it keeps
the last loaded model, so a parameter change costs only the placement. Requests:
{"op": "model" | "preview", "path", "params", "gauge", "max_faces", "settings", "layer_height", "label"};
{"op": "outline", "svg": text}: an own cell outline read from an SVG file (its points, or why not).

`generate` reads one JSON job {"path", "params", "gauge", "max_faces", "out", "name", "layer_height"}
and writes {"stage", "progress"} lines, then {"ok": true, "design", "summary", "cells"} or
{"ok": false, "error"}.
"""

import base64
import json
import os
import sys

import numpy as np

from .children import emit
from ..designs import proved

#: A model file larger than this many bytes per triangle the editor takes is refused unread
#: (about 50 bytes a triangle in a binary STL, more in text formats).
MODEL_BYTES_PER_FACE = 200

#: Share of the generation time each stage takes on the bunny (for the progress bar).
STAGES = (("load", 0.0), ("shell", 0.1), ("cells", 0.55), ("erasing", 0.8), ("body", 0.85), ("writing", 0.92),
          ("check", 0.96))


def b64(array, dtype):
    return base64.b64encode(np.ascontiguousarray(array, dtype=dtype).tobytes()).decode("ascii")


def _check_file(path, max_faces):
    """Refuse what cannot be a usable model before a loader spends memory on it."""
    from geometry.load import ModelError

    if not os.path.isfile(path):
        raise ModelError("the model file is gone")
    size = os.path.getsize(path)
    if size == 0:
        raise ModelError("the model file is empty")
    if path.lower().endswith(".stl") and size >= 84:
        with open(path, "rb") as handle:
            head = handle.read(84)
        count = int.from_bytes(head[80:84], "little")
        if not head.lstrip().lower().startswith(b"solid") and size == 84 + 50 * count and count > max_faces:
            raise ModelError("the model has %d triangles, more than the %d the editor takes (setting "
                             "editor.max_faces): simplify it first" % (count, max_faces))
    # a cheap upper bound first
    if size > MODEL_BYTES_PER_FACE * max_faces:
        raise ModelError("the model file is %.0f MB, too large for %d triangles (setting editor.max_faces)"
                         % (size / 1e6, max_faces))


class Session:
    """What `serve` keeps between requests: the last model, loaded and placed."""

    def __init__(self):
        self.key = None
        self.mesh = None
        self.surface = None
        self.repairs = []
        self.paint_cache = {}  # the last painting read for this model (job.painting)

    def model(self, req):
        from geometry import job, load

        params = job.check_parameters(req.get("params"), needle_gauge=req.get("gauge", 14))
        path = req["path"]
        max_faces = int(req.get("max_faces") or load.MAX_FACES)
        _check_file(path, max_faces)
        st = os.stat(path)
        key = (path, st.st_mtime_ns, st.st_size, params["model_size"], params["scale"], params["up"],
               tuple(params["rotate"] or ()))
        if key != self.key:
            from geometry.sdf import SignedDistance

            self.key, self.mesh, self.surface = None, None, None
            self.paint_cache = {}
            self.mesh, self.repairs = job.load(path, params, max_faces=max_faces)
            self.surface = SignedDistance(self.mesh)  # kept with the model: previews reuse it
            self.key = key
        return params

    def handle(self, req):
        op = req.get("op")
        if op == "model":
            self.model(req)
            m = self.mesh
            up, share = m.metadata.get("up_guess", ("z", 0.0))
            return {"ok": True, "key": "%x" % (hash(self.key) & 0xFFFFFFFF), "faces": int(len(m.faces)),
                    "bounds": np.asarray(m.bounds).round(3).tolist(), "repairs": self.repairs,
                    "up_guess": {"axis": up, "base_share": share},
                    "positions": b64(m.vertices, "<f4"), "indices": b64(m.faces, "<u4"), "paint": _own_paint(m)}
        if op == "preview":
            params = self.model(req)
            return dict(preview(self.mesh, params, req.get("settings"), req.get("layer_height"), self.surface,
                                self.paint_cache), ok=True, key="%x" % (hash(self.key) & 0xFFFFFFFF))
        if op == "outline":
            from geometry.outline import read_svg

            text = req.get("svg")
            if not isinstance(text, str):
                raise ValueError("the outline must be the text of an SVG file")
            outline = read_svg(text.encode("utf-8"), "the SVG file")
            return {"ok": True, "points": [list(p) for p in outline.points]}
        if op == "ping":
            return {"ok": True}
        return {"ok": False, "error": "unknown request %r" % op, "kind": "internal"}


def preview(mesh, params, settings=None, layer_height=None, surface=None, paint_cache=None):
    """The preview of `params` on `mesh` as JSON-ready data: outlines (flat float32, base64) with
    their point counts, a status per cell, and the figures the editor shows beside the view."""
    from geometry import job, needle
    from geometry.preview import STATUSES
    from geometry.preview import preview as outlines

    from ..engine.estimate import figures as estimate
    from ..engine.settings import Settings

    region, fine = job.selections(params)
    s = Settings.from_mapping(settings or {})
    od = needle.outer_diameter(params["needle_gauge"]) + 2.0 * s["injector.xy_tolerance"]  # as the planner asks
    shape = job.shape_of(params)
    painted = job.painting(params, mesh, shape, cache=paint_cache)
    p = outlines(mesh, shape=shape, size=params["cell_size"], gap=params["gap"], region=region,
                 fine=fine, depth=params["depth"], needle_od=od, layout=params["layout"], surface=surface,
                 painted=painted)
    status = p["status"]
    kept = [i for i, s in enumerate(status) if s != "too_close"]
    injected = [i for i in kept if status[i] != "not_injectable"]
    figures = estimate(p["tops"][injected], p["volumes"][injected], float(layer_height or 0.2), s,
                       xy=p["centres"][injected, :2], dump_side=params.get("dump_side", "front"))
    figures.update({"cells": len(kept), "injectable": len(injected), "counts": {k: status.count(k) for k in STATUSES}})
    if painted is not None:  # the cells each painted region gets (the editor's region table shows them)
        regions = painted[0].region_at(p["centres"][kept]) if kept else np.zeros(0, dtype=int)
        figures["regions"] = {str(r): int((regions == r).sum()) for r in [0] + painted[0].used}
    flat = np.vstack(p["outlines"]) if p["outlines"] else np.zeros((0, 3))
    return {"outlines": b64(flat, "<f4"), "counts": [len(o) for o in p["outlines"]], "status": status,
            "figures": figures}


def _own_paint(mesh):
    """The painting a painted 3MF brought, per triangle of `mesh` as the editor paints it (each
    triangle whole, in the region at its centre), or None."""
    painted = mesh.metadata.get("painted")
    if painted is None:
        return None
    from geometry.paint import whole

    regions = painted.region_at(mesh.triangles_center)
    return {"faces": int(len(mesh.faces)), "codes": {str(i): whole(r) for i, r in enumerate(regions.tolist()) if r}}


def _strategy(chosen, layer_height, settings, dump_side="front"):
    """The figures of one choice of layers ({cell id: Injection}), as a processed file's report has them."""
    from ..engine.estimate import added_seconds, groups, strategy

    picks = list(chosen.values())
    tops = [i.z for i in picks]
    seconds = added_seconds(tops, [i.volume for i in picks], layer_height, settings, [(i.x, i.y) for i in picks],
                            dump_side=dump_side)
    return strategy(len(groups(tops, layer_height)), seconds, [i.fill for i in picks], settings)


def serve():
    from .worker import reply

    session = Session()
    for line in sys.stdin:
        if not line.strip():
            continue
        req = None
        try:
            req = json.loads(line)
            answer = session.handle(req)
        except Exception as exc:  # reported to the editor, the session goes on
            if isinstance(exc, MemoryError):
                session = Session()  # whatever it held may be half built
            answer = reply(exc, req)
        emit(answer)
    return 0


def outlook(design, summary, layer_height, gauge, settings):
    """What each cell of a generated `design` will be, injectable with the needle at the slicer's
    layers or not, and what both planning strategies would give there: ([cell record], (n, 3)
    triangle corners of the cells in the model's frame, where the editor draws it, [corners per
    cell]). `summary` gets the counts and the strategies' figures."""
    from geometry import needle
    from geometry.injection import injection_windows, printed_layers

    from ..engine.estimate import figures as estimate
    from ..engine.plan import fewest_stops

    solids = design.cell_solids()
    layers = printed_layers(0.0, float(design.body_bounds[1][2]), layer_height)
    od = needle.outer_diameter(gauge) + 2.0 * settings["injector.xy_tolerance"]  # as the planner asks
    adjusted = set(design.parameters.get("adjusted") or [])
    shift = np.asarray(summary["shift"], dtype=float)
    cells, windows = [], {}
    min_fill = settings["planning.min_fill"]
    erased = (design.parameters.get("erase") or {}).get("cells")
    if erased is not None and len(erased) != len(design.cells):
        erased = None
    for c, found in zip(design.cells, injection_windows([solids[c["id"]] for c in design.cells], layers, od, min_fill)):
        ok = isinstance(found, list)
        if ok:
            windows[c["id"]] = found
        cells.append({"id": c["id"], "status": "not_injectable" if not ok else
                      "adjusted" if c["id"] in adjusted else "ok", "volume": round(c["volume"], 2),
                      "reason": None if ok else found.reason})
        if erased is not None:
            cells[-1]["erase"] = erased[c["id"]]  # why the eraser cannot reach it, or None
    summary["injectable"] = sum(1 for c in cells if c["status"] != "not_injectable")
    plans = {"highest": {cid: w[0] for cid, w in windows.items()}, "fewest_stops": fewest_stops(windows)}
    side = design.parameters.get("dump_side", "front")
    summary["strategies"] = {name: _strategy(chosen, layer_height, settings, side) for name, chosen in plans.items()}
    # the editor's figures panel for this design, as the preview's: the strategy the settings pick
    picks = list(plans.get(settings["planning.strategy"], plans["highest"]).values())
    summary["figures"] = dict(
        estimate([i.z for i in picks], [i.volume for i in picks], layer_height, settings, [(i.x, i.y) for i in picks],
                 dump_side=side),
        cells=len(cells), injectable=summary["injectable"], strategy=settings["planning.strategy"],
        counts={k: sum(1 for c in cells if c["status"] == k) for k in ("ok", "adjusted", "not_injectable")})
    if erased is not None:
        summary["figures"]["erasable"] = sum(1 for c in cells if c["erase"] is None)
    flat, counts = cell_triangles(design, solids, shift)
    return cells, flat, counts


def cell_triangles(design, solids=None, shift=(0.0, 0.0, 0.0)):
    """The cells' solids as triangles for the 3D view: ((n, 3) corners, design.cells order, less
    `shift` (the model's frame); [corners per cell])."""
    solids = solids or design.cell_solids()
    positions = []
    for c in design.cells:
        mesh_c = solids[c["id"]].to_mesh()
        positions.append(np.asarray(mesh_c.vert_properties)[:, :3][np.asarray(mesh_c.tri_verts).ravel()]
                         - np.asarray(shift, dtype=float))
    return (np.vstack(positions) if positions else np.zeros((0, 3))), [len(p) for p in positions]


def generate(req, say):
    """One design from `req`, its stages told through `say`; the result message (errors raise)."""
    from geometry import job, load

    from ..engine.settings import Settings

    shares = dict(STAGES)

    def stage(name):
        say({"stage": name, "progress": shares.get(name.split()[0], None)})

    params = job.check_parameters(req.get("params"), needle_gauge=req.get("gauge", 14))
    max_faces = int(req.get("max_faces") or load.MAX_FACES)
    _check_file(req["path"], max_faces)
    stage("load")
    mesh, repairs = job.load(req["path"], params, max_faces=max_faces)
    path, summary = job.run(mesh, params, req["out"], req["name"], repairs=repairs, progress=stage,
                            model_name=req.get("model_name"))
    stage("check")
    # proved here, once: what the design store asks of an uploaded bundle
    design, stored = proved(path)
    cells, flat, counts = outlook(design, summary, float(req.get("layer_height") or 0.2), params["needle_gauge"],
                                  Settings.from_mapping(req.get("settings") or {}))
    return {"ok": True, "design": path, "summary": summary, "cells": cells, "triangles": b64(flat, "<f4"),
            "counts": counts, "body_bounds": np.asarray(design.body_bounds).round(3).tolist(),
            "stored": stored}
