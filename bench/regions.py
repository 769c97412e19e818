"""Benchmark of painted regions (not a test): the 60 mm Stanford bunny (Y up) painted as the README
shows it — 3 mm circles on the head (region 1), 8 mm houndstooths on the back (region 3), no cells
on the lower body (region 2), 4 mm hexagons elsewhere — designed once; per region the cells, the
share the needle can inject at 0.2 mm layers (the editor's check: the needle with
`injector.xy_tolerance` on each side), and the design's thinnest screens; and the preview's time in
the preview process after a stroke (a new painting) and after a region's setting changes (the same
painting), median of 5, against the unpainted preview.

    .venv/bin/python bench/regions.py
"""

import os
import statistics
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
MODEL = os.path.join(os.path.dirname(ROOT), "shared", "models", "stanford-bunny.obj")


def painting(mesh):
    """The README's painting, per triangle of the loaded bunny (each painted whole)."""
    from geometry.paint import whole

    c = mesh.triangles_center
    region = np.zeros(len(c), dtype=int)
    region[(c[:, 0] > 8) & (c[:, 2] > 26) & (c[:, 2] < 44)] = 3       # the back
    region[(c[:, 0] < -18) & (c[:, 2] > 30) & (c[:, 2] < 48)] = 1     # the head
    region[c[:, 2] < 12] = 2                                          # the lower body
    return {"faces": len(c), "codes": {str(i): whole(r) for i, r in enumerate(region) if r}}


def main():
    from geometry import job, needle
    from geometry.bundle import load_design
    from geometry.injection import injection_windows, printed_layers
    from geometry.memory import return_freed_memory
    from geometry.sdf import SignedDistance
    from octoprint_magnetophoretic.engine.settings import Settings
    from octoprint_magnetophoretic.jobs.editor import preview

    return_freed_memory()
    with open(os.path.join(ROOT, "samples", "outlines", "houndstooth.svg"), "rb") as handle:
        from geometry.outline import read_svg

        outline = [list(p) for p in read_svg(handle.read(), "houndstooth").points]
    base = job.check_parameters({"up": "y", "model_size": 60})
    mesh, _ = job.load(MODEL, base)
    paint = painting(mesh)
    regions = [{"region": 1, "name": "head", "shape": "circle", "size": 3.0}, {"region": 2, "name": "lower body", "cells": False},
               {"region": 3, "name": "back", "shape": "outline", "size": 8.0}]
    params = job.check_parameters(dict(base, paint=paint, regions=regions, outline=outline))
    surface = SignedDistance(mesh)

    cache = {}  # as the editor's preview process keeps it

    def timed(p, n=5):
        out = []
        for _ in range(n):
            t = time.perf_counter()
            preview(mesh, p, surface=surface, paint_cache=cache)
            out.append(time.perf_counter() - t)
        return statistics.median(out)

    plain = timed(base)
    same = timed(params)
    # a stroke: another painting each time (one more triangle painted), so nothing is reused
    strokes = []
    for k in range(5):
        p = dict(params, paint={"faces": paint["faces"], "codes": dict(paint["codes"], **{str(k): "4"})})
        t = time.perf_counter()
        preview(mesh, p, surface=surface, paint_cache=cache)
        strokes.append(time.perf_counter() - t)
    print("preview, bunny: unpainted %.2f s; painted, after a stroke %.2f s, after a region's setting %.2f s"
          % (plain, statistics.median(strokes), same))
    with tempfile.TemporaryDirectory() as out:
        t = time.perf_counter()
        path, summary = job.run(mesh, params, out, "painted-bunny")
        took = time.perf_counter() - t
        design = load_design(path)
        record = design.parameters
        solids = design.cell_solids()
        s = Settings.from_mapping({})
        od = needle.outer_diameter(14) + 2.0 * s["injector.xy_tolerance"]
        layers = printed_layers(0.0, float(design.body_bounds[1][2]), 0.2)
        found = injection_windows([solids[c["id"]] for c in design.cells], layers, od, s["planning.min_fill"])
        ok = np.array([isinstance(f, list) for f in found])
        cell_regions = np.array(record["cell_regions"])
        screens = record["shell_deviation"]["screens"]
        print("design %.1f s, %d cells; thinnest screens %.3f mm outer, %.3f mm inner (one shell for all regions)"
              % (took, len(design.cells), screens["outer"], screens["inner"]))
        for r in record["regions_found"]:
            mine = cell_regions == r["region"]
            share = ok[mine].mean() if mine.any() else float("nan")
            print("  region %d (%s): %d cells on %.0f mm², %.0f %% injectable" % (
                r["region"], r["name"], r["cells"], r["painted_mm2"], 100 * share))


if __name__ == "__main__":
    main()
