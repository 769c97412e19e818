"""Benchmark of the design back end (not a test).

The 60 mm Stanford bunny (z up, base on the bed) with 4 mm hexagons, 1 mm gap, 4 mm depth,
0.6 mm screens, and two more shared models: wall time per stage and in total, peak RSS, cells,
cells shrunk or dropped, the injectable share with a 14 Ga needle on 0.2 mm layers, the worst
offset deviation, pairs closer than the minimum wall, and the body's triangle count and STL size.
Targets (issue #30): the bunny's design (load to body) <= 0.1x the time CuraEngine takes to slice
its body (0.2 mm, its defaults otherwise) on the same machine, printed beside it by `--baseline`
(PAIRS designs and slices in turn, each pair's ratio and their median: on a VM whose speed drifts
with other guests' load, one design against one slice minutes later moved 0.10-0.13x),
and <= 300 MB peak; the preview <= 0.5 s. Earlier (issue #14): worst screen >= 0.55 mm, <= 200k
triangles.

    .venv/bin/python bench/design.py [--baseline[=PAIRS]] [--one-core] [--numpy] [model ...]

`--one-core` pins the run (and the slice) to one core, the stand-in for a Raspberry Pi's budget;
`--numpy` measures the fallbacks used where geometry._bvh and geometry._lattice (C) were not built.
The stage "erasability" is each cell's answer; the hollow it is asked of is made right after the
shell, in "cells+overlaps".
"""

import io
import os
import resource
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
MODELS = os.path.join(os.path.dirname(ROOT), "shared", "models")
CASES = [("stanford-bunny.obj", "y", 60.0), ("cow.obj", "z", 60.0), ("rocker-arm.obj", "z", 60.0)]


def rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _rss_mb(pid):
    with open("/proc/%d/statm" % pid) as handle:
        return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


class StagePeaks:
    """The highest resident memory seen in each stage (sampled every 10 ms), MB. The sampler is a
    forked process, not a thread: a thread cannot run while manifold3d holds the interpreter, and
    missed the body boolean's peak (250-260 MB shown where it is 280-286 MB)."""

    def __init__(self):
        import json

        self.peaks = {}
        stages, answers = os.pipe(), os.pipe()
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                os.close(stages[1])
                os.close(answers[0])
                os.set_blocking(stages[0], False)
                stage, peaks, text = "load+repair", {}, b""
                while True:
                    try:
                        text += os.read(stages[0], 4096)
                    except BlockingIOError:
                        pass
                    *names, text = text.split(b"\n")
                    if b"stop" in names:
                        break
                    if names:
                        stage = names[-1].decode()
                    peaks[stage] = max(peaks.get(stage, 0.0), _rss_mb(parent))
                    time.sleep(0.01)
                os.write(answers[1], json.dumps(peaks).encode())
                code = 0
            finally:
                os._exit(code)
        os.close(stages[0])
        os.close(answers[1])
        self._pid, self._stages, self._answers = pid, stages[1], answers[0]

    def enter(self, name):
        """The stage `name` begins now."""
        os.write(self._stages, (name + "\n").encode())

    def stop(self):
        import json

        os.write(self._stages, b"stop\n")
        with os.fdopen(self._answers, "rb") as handle:
            self.peaks = json.loads(handle.read().decode())
        os.waitpid(self._pid, 0)
        os.close(self._stages)
        return ", ".join("%s %.0f MB" % kv for kv in self.peaks.items())


def slice_seconds(body):
    """Wall time (s) of the real CuraEngine slicing `body` (trimesh.Trimesh) at 0.2 mm, or None."""
    import tempfile

    sys.path.insert(0, os.path.join(ROOT, "tests"))
    import cura

    if not cura.available():
        print("(no CuraEngine or Cura definitions here: no baseline)")
        return None
    work = tempfile.mkdtemp(prefix="mag-bench-design-")
    stl = os.path.join(work, "body.stl")
    body.export(stl)
    t = time.perf_counter()
    cura.slice_models([stl], os.path.join(work, "body.gcode"), cache=False, layer_height=0.2)
    return time.perf_counter() - t


def run(name, up, size, baseline=0):
    from scipy.spatial import cKDTree

    from geometry import needle
    from geometry.design import make_design
    from geometry.injection import Injection, find_injection
    from geometry.load import load_model
    from geometry.meshes import to_manifold

    cpu = time.process_time()
    marks = [("start", time.perf_counter())]
    names = {"start": "load+repair", "shell": "shell", "cells": "cells+overlaps", "erasing": "erasability (its cells)",
             "body": "body boolean+tray"}
    peaks = StagePeaks()

    def say(stage):
        marks.append((stage, time.perf_counter()))  # `stage` begins now
        peaks.enter(names.get(stage, stage))

    mesh, _ = load_model(os.path.join(MODELS, name), size=size, up=up)
    say("shell")
    import inspect

    extra = {}
    if "eraser" in inspect.signature(make_design).parameters:  # the erasability check, as the CLI runs it
        from geometry.erase import Eraser

        extra = {"eraser": Eraser()}
    body, cells, info = make_design(mesh, shape="hexagon", size=4.0, gap=1.0, depth=4.0, screen=0.6,
                                    progress=lambda stage: None if stage == "shell" else say(stage), **extra)
    say("end")
    cpu = time.process_time() - cpu
    stage_peaks = peaks.stop()
    per_stage = ["%s %.1f s" % (names[a], tb - ta) for (a, ta), (_, tb) in zip(marks, marks[1:])]
    total = marks[-1][1] - marks[0][1]
    solids = [to_manifold(c) for _, c, _ in cells]
    tops = np.concatenate([[0.3], 0.3 + 0.2 * np.arange(1, int(body.bounds[1][2] / 0.2) + 2)])
    layers = np.column_stack([tops, np.r_[0.3, np.full(len(tops) - 1, 0.2)]])
    od = needle.outer_diameter(14)
    injectable = sum(isinstance(find_injection(s, layers, od, 0.8), Injection) for s in solids)
    centres = np.array([c.centroid for _, c, _ in cells])
    close = sum(1 for i, j in cKDTree(centres).query_pairs(12.0) if solids[i].min_gap(solids[j], 0.4) < 0.4 - 1e-6)
    stl = io.BytesIO()
    body.export(stl, file_type="stl")
    print("%-18s total %5.1f s (%s); CPU %.1f s; peak RSS %4.0f MB (by stage: %s)"
          % (name, total, ", ".join(per_stage), cpu, rss_mb(), stage_peaks))
    print("%18s %d cells, %d shrunk, %d dropped; injectable %d (%.1f %%); pairs under the 0.4 mm wall: %d"
          % ("", len(cells), info["fixes"], info["dropped"], injectable, 100.0 * injectable / max(len(cells), 1),
             close))
    print("%18s worst offset deviation %.3f mm (wall), %.3f mm (M'), 99 %% within %.3f mm; thinnest screen "
          "%.3f mm outer, %.3f mm inner (asked 0.6)" % ("", info["shell"]["wall"]["max"], info["shell"]["outer"]["max"],
                                                       info["shell"]["wall"]["p99"], info["shell"]["screens"]["outer"],
                                                       info["shell"]["screens"]["inner"]))
    print("%18s volume check %.2g mm3; body %d triangles, %.1f MB STL"
          % ("", info["checks"]["volume_error_mm3"], len(body.faces), len(stl.getvalue()) / 1e6))
    if info.get("erase"):
        print("%18s erasable from inside by a straight stick with a 3 mm magnet: %d of %d cells"
              % ("", info["erase"]["erasable"], len(cells)))
    if baseline:
        ratios = []
        for pair in range(baseline):
            if pair:  # the design again, as timed above (load to body)
                t = time.perf_counter()
                again, _ = load_model(os.path.join(MODELS, name), size=size, up=up)
                fresh = {"eraser": type(extra["eraser"])()} if extra else {}  # nothing carried over
                make_design(again, shape="hexagon", size=4.0, gap=1.0, depth=4.0, screen=0.6, **fresh)
                total = time.perf_counter() - t
                del again
            sliced = slice_seconds(body)
            if not sliced:
                break
            ratios.append(total / sliced)
            print("%18s pair %d: design %.1f s, CuraEngine slices the body (0.2 mm) in %.1f s: %.3fx"
                  % ("", pair + 1, total, sliced, ratios[-1]))
        if ratios:
            print("%18s the design takes %.3fx CuraEngine's slice (median of %d pairs, %.3f-%.3f; target <= 0.1x)"
                  % ("", float(np.median(ratios)), len(ratios), min(ratios), max(ratios)))


def preview_time():
    from geometry.load import load_model
    from geometry.preview import preview

    mesh, _ = load_model(os.path.join(MODELS, CASES[0][0]), size=CASES[0][2], up=CASES[0][1])
    t = time.perf_counter()
    p = preview(mesh, shape="hexagon", size=4.0, gap=1.0)
    print("preview (bunny)    %.2f s for %d cell outlines, no booleans (target <= 1 s)"
          % (time.perf_counter() - t, len(p["centres"])))


def main():
    if "--one-core" in sys.argv[1:]:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # inherited by CuraEngine
    import geometry.erase
    import geometry.sdf
    from geometry.memory import return_freed_memory

    return_freed_memory()  # as the command line and the editor's worker do
    print("cores: %d" % len(os.sched_getaffinity(0)))
    if "--numpy" in sys.argv[1:]:
        geometry.sdf._bvh = geometry.erase._lattice = None
    print("closest points: %s; the eraser's lines: %s; CPU time is printed beside wall time (this VM's wall "
          "time moves with other guests' load)" % ("C (geometry._bvh)" if geometry.sdf._bvh else "numpy fallback",
                                                   "C (geometry._lattice)" if geometry.erase._lattice else "numpy"))
    preview_time()
    only = [a for a in sys.argv[1:] if not a.startswith("--")]
    pairs = 0
    for a in sys.argv[1:]:
        if a == "--baseline" or a.startswith("--baseline="):
            pairs = int(a.partition("=")[2] or 3)
    for name, up, size in CASES:
        if not only or any(name.startswith(o) for o in only):
            run(name, up, size, baseline=pairs if name == CASES[0][0] else 0)


if __name__ == "__main__":
    main()
