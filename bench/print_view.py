"""Benchmark of the live print view (engine.progress and monitor.PrintMonitor), not a test.

The hard case: bench/inject.py's bunny (286 cells, 0.06 mm layers, 60 % infill, ~75 MB of Cura
G-code) processed with a 10 ml syringe (so it stops for refills) and PrusaSlicer's bunny. For each
it prints
- reading the file at print start (index_file): seconds and the process's peak RSS;
- one state (state_at) in µs;
- the serial hook's cost per line sent (PrintMonitor.position over every line of the file, as
  OctoPrint's gcode.sent hook calls it), and how many states it pushed to the browsers (each one
  message per open page) and their size in bytes.

    .venv/bin/python bench/print_view.py [bunny] [bunny-prusa]
"""

import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "bench"))
sys.path.insert(0, os.path.join(ROOT, "tests"))


READ = r"""
import json, resource, sys, time
sys.path.insert(0, %(root)r)
from octoprint_magnetophoretic.engine import progress
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
t = time.perf_counter()
progress.index_file(sys.argv[1])
print(json.dumps([time.perf_counter() - t, before, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0]))
"""


def processed(name):
    import inject as bench_inject

    from geometry.bundle import load_design
    from octoprint_magnetophoretic.engine import inject_file
    from octoprint_magnetophoretic.engine.settings import Settings

    build, slicer, slicing, min_size = bench_inject.CASES[name]
    design = build()
    src = bench_inject.slice_design(name, design, slicer, slicing, min_size)
    out = os.path.join(bench_inject.CACHE, name + ".live.gcode")
    if not os.path.isfile(out) or os.path.getmtime(out) < os.path.getmtime(src):
        settings = Settings.from_mapping({"syringe": {"capacity_ml": 10.0, "initial_ml": 10.0}})
        inject_file(src, load_design(design), settings, out)
    return out


def run(name):
    from octoprint_magnetophoretic.engine import progress
    from octoprint_magnetophoretic.engine.settings import Settings
    from octoprint_magnetophoretic.monitor import PrintMonitor

    import subprocess

    path = processed(name)
    size = os.path.getsize(path)
    # the read alone in a fresh process: its time and what it holds (the plugin keeps the index)
    child = subprocess.run([sys.executable, "-c", READ % {"root": ROOT}, path], stdout=subprocess.PIPE, text=True,
                           check=True)
    read_s, before, after = json.loads(child.stdout)
    index = progress.index_file(path)
    cells = sum(len(b.cells) for b in index.blocks)
    refills = sum(1 for b in index.blocks if b.refill_line is not None)
    offsets = list(range(0, size, max(1, size // 5000)))
    t = time.perf_counter()
    for pos in offsets:
        progress.state_at(index, pos)
    state_us = (time.perf_counter() - t) / len(offsets) * 1e6

    pushed = []
    folder = os.path.join(ROOT, ".cache", "bench", "monitor")
    os.makedirs(folder, exist_ok=True)
    settings = Settings()
    monitor = PrintMonitor(folder, lambda state: pushed.append(len(json.dumps(state))), lambda *a: None,
                           lambda: settings, lambda: None)
    monitor.started(name, path)
    while monitor.state().get("phase") == "reading":
        time.sleep(0.01)
    # every line's end offset, as the gcode.sent hook's filepos tags give them
    ends = []
    with open(path, "rb") as f:
        pos = 0
        for line in f:
            pos += len(line)
            if not line.startswith(b";"):
                ends.append({"source:file", "filepos:%d" % pos})
    pushed.clear()
    t = time.perf_counter()
    for tags in ends:
        monitor.position(tags)
    hook_s = time.perf_counter() - t
    monitor.close()
    print("== %s" % name)
    print("file              %.1f MB, %d blocks, %d cells, %d refills" % (size / 1e6, len(index.blocks), cells, refills))
    print("read at start     %.2f s (%.0f MB/s), peak RSS %.0f MB in a process that held %.0f MB before" % (
        read_s, size / 1e6 / read_s, after, before))
    print("one state         %.0f µs" % state_us)
    print("serial hook       %.2f µs a line over %d lines sent (%.1f s in all)" % (
        hook_s / len(ends) * 1e6, len(ends), hook_s))
    print("pushes            %d states (marks passed; the %.0f s tick is wall time, so none here), "
          "%.0f bytes each on average, %.0f kB in all per open page" % (
              len(pushed), 5.0, sum(pushed) / max(len(pushed), 1), sum(pushed) / 1e3))


def main():
    for name in sys.argv[1:] or ("bunny", "bunny-prusa"):
        run(name)


if __name__ == "__main__":
    main()
