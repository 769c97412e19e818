"""The plugin's worker child: every piece of heavy or native work (manifold3d, shapely, trimesh)
runs here, so a crash or running out of memory ends this process, never the OctoPrint server.

    python -m octoprint_magnetophoretic.jobs.worker inject | read | draw | panel | cells | generate   # one job
    python -m octoprint_magnetophoretic.jobs.worker serve                       # editor previews, kept alive

A one-shot job reads one JSON object on stdin and writes JSON lines on stdout: progress
({"progress": 0..1} and/or {"stage"}), then one result with "ok". `serve` answers one JSON line per
request line. A failure is {"ok": false, "error", "kind"}; `KINDS` is the one table of kinds.

- inject {"src", "design", "out", "settings"} -> {"ok", "report"}
- read {"read": DESIGN_JSON} -> {"ok", "name", "body_file"}: a bundle read whole before it is stored
  (its name said first, {"stage": "named", ...}, so the store can refuse it before the slow part)
- draw {"design", "gcode", "out", "settings", "picture" | "test_picture" | "text", "fit", "append"} -> {"ok",
  "report"}: the magnet's drawing of a picture onto a printed design (engine.draw); with "preview"
  nothing is written (no "out") and, with "cells", the cells' triangles come along for the view
- panel {"out", "name", "width", "height", "shape", "size", "gap", "gauge"} -> {"ok", "design", "stored"}: a
  flat test panel's bundle, written and proved (the calibration's first print)
- cells {"design", "offset"} -> {"ok", "ids", "triangles", "counts"}: a design's cells as triangles in
  a print's frame (the design moved by its registration offset), for the live print view
- generate / serve: the design editor's jobs (`editor_worker`)
"""

import json
import os
import sys

from .children import emit


def _kinds():
    """(exception class, kind) in the order they are tried; the kinds the plugin tells apart:
    foreign (not our slicer's G-code: stored unprocessed, a warning), gcode, design, settings,
    bounds and model (the user's input: 400 in the editor), memory (a worker's limit)."""
    from geometry.bundle import DesignError
    from geometry.cells import CellBoundsError
    from geometry.load import ModelError

    from geometry.picture import PictureError

    from ..engine import ForeignGcode, GcodeError
    from ..engine.draw import DrawError
    from ..engine.render import RenderError
    from ..engine.settings import SettingsError

    return ((ForeignGcode, "foreign"), (GcodeError, "gcode"), (RenderError, "gcode"), (CellBoundsError, "bounds"),
            (ModelError, "model"), (DesignError, "design"), (SettingsError, "settings"), (PictureError, "picture"),
            (DrawError, "draw"), (MemoryError, "memory"))


def reply(exc, req=None):
    """The failure message for an exception; a file is named as the user knows it (`label`), never
    by its path on the server's disk."""
    try:
        kinds = _kinds()
    except Exception:  # an import failed: that is the internal error to report
        kinds = ()
    kind = next((k for cls, k in kinds if isinstance(exc, cls)), "internal")
    if kind == "memory":
        text = "it needs more memory than the plugin allows a worker (settings processing.memory_mb, editor.memory_mb)"
    else:
        text = " ".join(str(exc).split()) or exc.__class__.__name__
        if kind == "internal":
            text = "%s: %s" % (exc.__class__.__name__, text)
    if isinstance(req, dict) and isinstance(req.get("path"), str) and req["path"]:
        text = text.replace(req["path"], str(req.get("label") or os.path.basename(req["path"])))
    return {"ok": False, "error": text, "kind": kind}


def inject(job, say):
    from geometry.bundle import load_design

    from ..engine import inject_file
    from ..engine.settings import Settings

    last = [0.0]

    def progress(fraction):
        if fraction - last[0] >= 0.02 or fraction >= 1.0:
            last[0] = fraction
            say({"progress": round(fraction, 3)})

    settings = Settings.from_mapping(job.get("settings") or {})
    design = load_design(job["design"])
    return {"ok": True, "report": inject_file(job["src"], design, settings, job["out"], progress=progress)}


def read(job, say):
    from ..designs import read_here

    # the name first: the store refuses a design the user may not store before the slow part
    name, body_file = read_here(job["read"], lambda n, b: say({"stage": "named", "name": n, "body_file": b}))
    return {"ok": True, "name": name, "body_file": body_file}


def draw(job, say):
    from geometry import picture
    from geometry.bundle import load_design

    from ..engine.draw import draw_file
    from ..engine.settings import Settings

    settings = Settings.from_mapping(job.get("settings") or {})
    design = load_design(job["design"])
    say({"stage": "picture"})
    darkness = picture.darkness_of(image=job.get("picture"), test_picture=job.get("test_picture"), text=job.get("text"))
    from ..engine.draw import check_fit

    fit = job.get("fit") or {}
    shift = fit.get("shift") or (0.0, 0.0)
    fit = check_fit(dict(fit, shift_u=shift[0], shift_v=shift[1]))  # the job's numbers checked again
    if job.get("preview"):
        from .editor import b64, cell_triangles
        from ..engine.draw import preview_file

        answer = {"ok": True, "report": preview_file(design, darkness, settings, job["gcode"], **fit)}
        if job.get("cells"):  # the cells' shapes, for a view that does not have this design
            flat, counts = cell_triangles(design)
            answer.update(triangles=b64(flat, "<f4"), counts=counts)
        return answer
    report = draw_file(design, darkness, settings, job["gcode"], job["out"], append=bool(job.get("append")), **fit)
    return {"ok": True, "report": report}


def panel(job, say):
    from geometry.bundle import write_design
    from geometry.panel import make_panel

    from ..designs import proved

    body, cells, info = make_panel(width=float(job["width"]), height=float(job["height"]), shape=job["shape"],
                                   size=float(job["size"]), gap=float(job.get("gap", 1.0)),
                                   needle_gauge=int(job["gauge"]))
    path = write_design(job["out"], job["name"], body, cells, parameters=info["parameters"], dump=info["dump"],
                        model_bounds=info["model_bounds"])
    return {"ok": True, "design": path, "stored": proved(path)[1]}


def cells(job, say):
    from geometry.bundle import load_design

    from .editor import b64, cell_triangles

    design = load_design(job["design"])
    offset = [float(v) for v in job.get("offset") or (0.0, 0.0, 0.0)]
    flat, counts = cell_triangles(design, shift=[-v for v in offset])  # the print's frame
    return {"ok": True, "ids": [int(c["id"]) for c in design.cells], "triangles": b64(flat, "<f4"), "counts": counts}


def one_shot(name):
    job = None
    try:
        job = json.loads(sys.stdin.read())
        if name == "generate":
            from .editor import generate as run
        else:
            run = {"inject": inject, "read": read, "draw": draw, "panel": panel, "cells": cells}[name]
        emit(run(job, emit))
        return 0
    except Exception as exc:  # every failure is reported, never raised into OctoPrint
        message = reply(exc, job)
        emit(message)
        return 1 if message["kind"] in ("internal", "memory") else 0


def main(argv):
    from geometry.memory import return_freed_memory

    return_freed_memory()  # a design's freed arrays go back at once: a lower peak under the child's limit
    name = argv[1] if len(argv) > 1 else ""
    if name == "serve":
        from .editor import serve

        return serve()
    if name in ("inject", "read", "generate", "draw", "panel", "cells"):
        return one_shot(name)
    sys.stderr.write("usage: python -m octoprint_magnetophoretic.jobs.worker inject|read|generate|draw|panel|cells|serve\n")
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv))
