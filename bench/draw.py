"""Benchmark and figures of the drawing (the magnet on the head), not a test.

Three cases, each registered from the real CuraEngine's G-code of its body, planned, written and
replayed by the simulator (tests/draw_sim.py):
- panel: the bundled 40 mm panel (7 x 7 square cells) with a 7 x 7 checkerboard, a downward magnet:
  how many cells come out right;
- cup: the showcase espresso cup (16 x 10 front cells facing -Y) with a magnet facing +Y on a 60 mm
  arm below the nozzle: the share of the front cells it can draw and why the others not;
- bunny: the bundled Stanford bunny designed with the defaults, a downward magnet: the share of
  cells it reaches.
It prints, per case, the cells reachable / dark / drawn, the plan and write time, the drawing's
duration and the simulator's verdict.

    .venv/bin/python bench/draw.py [panel] [cup] [bunny]
"""

import collections
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))
sys.path.insert(0, os.path.join(ROOT, "examples"))
CACHE = os.path.join(ROOT, ".cache", "bench", "draw")


def _slice(design, name):
    from octoprint_magnetophoretic.slicers import cura as slicer

    out = os.path.join(CACHE, name + ".gcode")
    if not os.path.exists(out):
        cmd = slicer.command(slicer.find_engine(), slicer.find_definitions(), {},
                             os.path.join(design.folder, design.body_file), out)
        code, log = slicer.run(cmd, slicer.find_definitions())
        if code != 0:
            raise SystemExit("CuraEngine failed: " + log)
    return out


def _design(name):
    from geometry.bundle import load_design

    path = os.path.join(CACHE, name, name + ".design.json")
    if name == "panel":
        return load_design(os.path.join(ROOT, "samples", "panel40", "panel.design.json"))
    if not os.path.exists(path):
        if name == "cup":
            import showcase

            showcase.build("cup", os.path.join(CACHE, name))
        else:
            import gzip
            import shutil

            from geometry import job

            os.makedirs(os.path.join(CACHE, name), exist_ok=True)
            model = os.path.join(CACHE, "stanford-bunny.obj")
            with gzip.open(os.path.join(ROOT, "samples", "stanford-bunny.obj.gz"), "rb") as src, \
                    open(model, "wb") as dst:
                shutil.copyfileobj(src, dst)
            params = job.check_parameters({"model_size": 60, "up": "y"})
            mesh, repairs = job.load(model, params)
            job.run(mesh, params, os.path.join(CACHE, name), name, repairs=repairs)
    return load_design(path)


def case(name):
    import numpy as np

    from draw_sim import replay
    from geometry import picture
    from octoprint_magnetophoretic.engine.draw import plan_drawing, registration_offset, render_drawing
    from octoprint_magnetophoretic.engine.settings import Settings

    design = _design(name)
    gcode = os.path.join(ROOT, "samples", "panel40", "panel.gcode") if name == "panel" else _slice(design, name)
    s = Settings({"magnet.direction": "y+", "magnet.offset_x": 0.0, "magnet.offset_y": 0.0,
                  "magnet.offset_z": -60.0}) if name == "cup" else Settings()
    offset = registration_offset(gcode, design, s)
    t0 = time.perf_counter()
    drawing = plan_drawing(design, offset, picture.builtin_picture("checkerboard", n=7 if name == "panel" else 8), s)
    t1 = time.perf_counter()
    lines, seconds = render_drawing(drawing, s, design_name=design.name)
    t2 = time.perf_counter()
    tri = design.body_triangles().reshape(-1, 3, 3) + offset
    cells = [dict(c, centre=list(np.asarray(c["centre"]) + offset)) for c in design.cells]
    result = replay(lines, tri, cells, s, s.volume, start=(0.0, 220.0, drawing.top + 10.0))
    dark = {p.id for p in drawing.pixels if p.on and p.reachable}
    ok = result.darkened == dark and all(result.held.get(c, 0) >= s["magnet.dwell_ms"] / 1000 - 1e-9 for c in dark)
    summary = drawing.summary()
    print("%-6s %d cells: %d face the magnet, %d reachable (%.0f %%), %d dark, %d drawn; plan %.1f s, write %.2f s; "
          "drawing %.0f s; simulator %s (closest %.2f mm)"
          % (name, summary["cells"], summary["facing"], summary["reachable"],
             100.0 * summary["reachable"] / summary["cells"], summary["dark"], summary["drawn"], t1 - t0, t2 - t1,
             seconds, "ok" if ok else "MISMATCH", result.min_gap))
    why = collections.Counter(p.why for p in drawing.pixels if not p.reachable)
    for text, n in why.most_common():
        print("       %4d %s" % (n, text))
    if name == "panel":
        xs = sorted({round(p.surface[0], 3) for p in drawing.pixels})
        ys = sorted({round(p.surface[1], 3) for p in drawing.pixels}, reverse=True)
        right = sum(p.on == ((xs.index(round(p.surface[0], 3)) + ys.index(round(p.surface[1], 3))) % 2 == 0)
                    for p in drawing.pixels)
        print("       checkerboard: %d / %d cells right" % (right, len(drawing.pixels)))


def main(argv):
    os.makedirs(CACHE, exist_ok=True)
    for name in argv or ("panel", "cup", "bunny"):
        case(name)


if __name__ == "__main__":
    main(sys.argv[1:])
