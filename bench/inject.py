"""Benchmark of the injection engine on large real Cura files (not a test).

Three cases, the first two sliced by CuraEngine at 0.06 mm layers:
- cow: the shared cow model scaled to 210 mm with 250 cubic cells a few mm under its surface
  (few cells per layer), 35 % infill, 3 walls (>= 50 MB of G-code);
- bunny: the bundled Stanford bunny designed with the defaults (60 mm, Y up, 4 mm hexagons:
  many cells over many layers, the hard case for planning), 60 % infill, 4 walls;
- bunny-prusa: the same design sliced by PrusaSlicer at 0.1 mm, 60 % infill, 4 perimeters (its
  reader's speed).
For each, a fresh child process times a plain Python binary line copy of the file and
`inject_file` on it (best of 3 each), and the stages of the best run (scan, plan, the rest:
render and splice); it reports MB/s, the ratio to the copy and the child's peak RSS.

Targets: ratio <= 2.0, peak RSS <= 150 MB whatever the file size. Cached in .cache/bench/.
"""

import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))
CACHE = os.path.join(ROOT, ".cache", "bench")
MODEL = os.path.join(os.path.dirname(ROOT), "shared", "models", "cow.obj")
MIN_SIZE = 50 << 20


def build_design():
    import numpy as np
    import trimesh

    from geometry.bundle import write_design
    from geometry.meshes import to_manifold, to_trimesh

    folder = os.path.join(CACHE, "cow")
    path = os.path.join(folder, "cow.design.json")
    if os.path.isfile(path):
        return path
    mesh = trimesh.load(MODEL, force="mesh", skip_materials=True)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    mesh.apply_scale(210.0 / mesh.extents.max())
    mesh.apply_translation(-mesh.bounds[0])
    body = to_manifold(mesh)
    import manifold3d as m3

    rng = np.random.default_rng(7)
    pts, idx = trimesh.sample.sample_surface_even(mesh, 900, seed=7)
    cells = []
    for p, n in zip(pts, mesh.face_normals[idx]):
        centre = p - 4.0 * n
        cube = m3.Manifold.cube([3.5, 3.5, 3.5], center=True).translate(list(centre))
        if (cube - body).volume() > 1e-6:
            continue
        if any(np.linalg.norm(centre - c) < 6.0 for c, _ in cells):
            continue
        cells.append((centre, cube))
        if len(cells) >= 250:
            break
    rng.shuffle(cells)
    for _, cube in cells:
        body = body - cube
    write_design(folder, "cow", to_trimesh(body),
                 [(i, to_trimesh(cube), (0.0, 0.0, 1.0)) for i, (_, cube) in enumerate(cells)],
                 parameters={"kind": "benchmark"}, dump=None)
    return path


def build_bunny():
    import gzip
    import shutil

    from geometry import job

    folder = os.path.join(CACHE, "bunny")
    path = os.path.join(folder, "stanford-bunny.design.json")
    if os.path.isfile(path):
        return path
    os.makedirs(folder, exist_ok=True)
    model = os.path.join(CACHE, "stanford-bunny.obj")
    with gzip.open(os.path.join(ROOT, "samples", "stanford-bunny.obj.gz"), "rb") as src, open(model, "wb") as dst:
        shutil.copyfileobj(src, dst)
    params = job.check_parameters({"model_size": 60, "up": "y"})
    mesh, repairs = job.load(model, params)
    return job.run(mesh, params, folder, "stanford-bunny", repairs=repairs)[0]


#: name: (design builder, slicer, its settings, smallest G-code it must give)
CASES = {
    "cow": (build_design, "cura", {"layer_height": 0.06, "infill_sparse_density": 35, "wall_line_count": 3}, MIN_SIZE),
    "bunny": (build_bunny, "cura", {"layer_height": 0.06, "infill_sparse_density": 60, "wall_line_count": 4}, 0),
    # the same design from PrusaSlicer (its own reader), 0.1 mm layers, 60 % infill, 4 perimeters
    "bunny-prusa": (build_bunny, "prusa", {"layer_height": 0.1, "fill_density": "60%", "perimeters": 4}, 0),
}


def slice_design(name, design_path, slicer, settings, min_size):
    import importlib

    from geometry.bundle import load_design

    out = os.path.join(CACHE, name + ".gcode")
    if os.path.isfile(out) and os.path.getsize(out) >= max(min_size, 1):
        return out
    d = load_design(design_path)
    t = time.time()
    importlib.import_module(slicer).slice_models([os.path.join(d.folder, d.body_file)], out, **settings)
    print("%s sliced in %.0f s" % (name, time.time() - t))
    if os.path.getsize(out) < min_size:
        raise SystemExit("the benchmark G-code is only %.1f MB" % (os.path.getsize(out) / 1e6))
    return out


CHILD = r"""
import json, os, sys, time
sys.path.insert(0, %(root)r)
from geometry.bundle import load_design
from octoprint_magnetophoretic.engine import inject_file
from octoprint_magnetophoretic.engine.settings import Settings
src, design, out = sys.argv[1:4]
def copy():
    t = time.perf_counter()
    with open(src, "rb") as f, open(out + ".copy", "wb") as g:
        for line in f:
            g.write(line)
    return time.perf_counter() - t
import octoprint_magnetophoretic.engine.rewrite as rewrite
stages = {}
def timed(name, fn):
    def run(*args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            stages[name] = stages.get(name, 0.0) + time.perf_counter() - t
    return run
# the stages of one run, timed where the engine calls them (wrapped once)
rewrite.scan_file, rewrite.make_plan = timed("scan", rewrite.scan_file), timed("plan", rewrite.make_plan)
def inject():
    d = load_design(design)
    stages.clear()
    t = time.perf_counter()
    report = inject_file(src, d, settings, out)
    total = time.perf_counter() - t
    stages["render and splice"] = total - sum(stages.values())
    return total, report, dict(stages)
# the 210 mm cow lies where CuraEngine's command line put it, past an Ender 3's 235 mm: a
# large-format printer's volume (the benchmark measures throughput, not fit)
settings = Settings.from_mapping({"dump": {"source": "fixed", "x": 40, "y": 5, "z": 10}, "brush": {"x": 215, "y": 215},
                                  "machine": {"width": 400, "depth": 400, "height": 300}})
copies, runs = [], []
for _ in range(3):
    copies.append(copy())
    runs.append(inject())
os.unlink(out + ".copy")
best = min(runs, key=lambda r: r[0])
import resource
own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
helper = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
print(json.dumps({"copy_s": min(copies), "inject_s": best[0], "totals": best[1]["totals"], "rss": own,
                  "helper_rss": helper, "stages": best[2]}))
"""


def run_case(name):
    build, slicer, slicing, min_size = CASES[name]
    design = build()
    src = slice_design(name, design, slicer, slicing, min_size)
    size = os.path.getsize(src)
    out = os.path.join(CACHE, name + ".mag.gcode")
    proc = subprocess.run([sys.executable, "-c", CHILD % {"root": ROOT}, src, design, out],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if proc.returncode:
        raise SystemExit(proc.stderr)
    r = json.loads(proc.stdout)
    mb = size / 1e6
    t = r["totals"]
    print("== %s" % name)
    print("file            %.1f MB (%s)" % (mb, os.path.relpath(src, ROOT)))
    print("line copy       %.2f s  %.0f MB/s" % (r["copy_s"], mb / r["copy_s"]))
    print("inject          %.2f s  %.0f MB/s  (%d of %d cells, %d blocks)"
          % (r["inject_s"], mb / r["inject_s"], t["cells_injected"], t["cells"], t["blocks"]))
    print("stages          %s" % ", ".join("%s %.2f s" % kv for kv in r["stages"].items()))
    print("ratio           %.2f  (target <= 2.0)" % (r["inject_s"] / r["copy_s"]))
    print("peak RSS        %.0f MB engine process, %.0f MB its forked scan helper (pages shared until "
          "written; target <= 150 MB)" % (r["rss"], r["helper_rss"]))
    os.unlink(out)


def main():
    os.makedirs(CACHE, exist_ok=True)
    for name in sys.argv[1:] or CASES:
        run_case(name)


if __name__ == "__main__":
    main()
