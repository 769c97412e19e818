"""Where the injection blocks' time goes (not a test): the hours they add to a print, by phase.

The bunny of bench/inject.py (60 mm, Y up, 4 mm hexagons: many cells over many layers) sliced by
CuraEngine at 0.2 mm (its defaults otherwise) and at 0.06 mm (60 % infill, 4 walls), planned
with both strategies (the paper's rule, `highest`, and `fewest_stops`). Each block is written by
the engine's own renderer, whose counting writer gives the estimate the processed file carries;
its seconds are split by phase (tool change and fork, refill parking, travel to the dump area,
purge, injections, nozzle wipe over the brush, return to the print). Beside them: the plastic
print's own time from the slicer's header, the liquid in the cells and the liquid purged, and the
cells' fill.

    .venv/bin/python bench/blocks.py [--settings FILE.yaml] [case ...]
    (cases: bunny-0.2, bunny-0.06, bunny-prusa-0.2, bunny-prusa-m73-0.2, spot-0.2, homer-0.2,
    rocker-0.2; all by default)

Targets (issue #30): added time <= 25 % of the plastic time with fewest_stops, <= 40 % with the
paper's rule; purged liquid <= the liquid in the cells; no cell below planning.min_fill.
"""

import os
import re
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from inject import CACHE, build_bunny, slice_design  # noqa: E402  (bench/inject.py: the design, its slices)

MODELS = os.path.join(os.path.dirname(ROOT), "shared", "models")

#: name: (model, its design parameters, slicer, the slicer's settings); "bunny" is bench/inject.py's
CASES = {
    "bunny-0.2": ("bunny", None, "cura", {"layer_height": 0.2}),
    "bunny-0.06": ("bunny", None, "cura", {"layer_height": 0.06, "infill_sparse_density": 60, "wall_line_count": 4}),
    # other shapes and the other slicer family: the targets hold for any model, not one tuned case
    # PrusaSlicer's default: no M73 remaining times, the clock from its estimate; and with them
    "bunny-prusa-0.2": ("bunny", None, "prusa", {"layer_height": 0.2}),
    "bunny-prusa-m73-0.2": ("bunny", None, "prusa", {"layer_height": 0.2, "remaining_times": True}),
    "spot-0.2": ("spot.obj", {"model_size": 80, "up": "y"}, "cura", {"layer_height": 0.2}),
    "homer-0.2": ("homer.obj", {"model_size": 100, "up": "y"}, "cura", {"layer_height": 0.2}),
    "rocker-0.2": ("rocker-arm.obj", {"model_size": 80, "up": "z", "cell_size": 5.0}, "cura", {"layer_height": 0.2}),
}


def build(model, params):
    """The design bundle (path) of a shared model with the editor's defaults and `params`."""
    from geometry import job

    if model == "bunny":
        return build_bunny()
    name = os.path.splitext(model)[0]
    folder = os.path.join(CACHE, "%s-%s" % (name, "-".join("%s%s" % kv for kv in sorted(params.items()))))
    path = os.path.join(folder, name + ".design.json")
    if not os.path.isfile(path):
        os.makedirs(folder, exist_ok=True)
        checked = job.check_parameters(params)
        mesh, repairs = job.load(os.path.join(MODELS, model), checked)
        path = job.run(mesh, checked, folder, name, repairs=repairs)[0]
    return path


def plastic_seconds(gcode):
    """The slicer's own estimate of the print: CuraEngine's last ;TIME_ELAPSED (its ;TIME: header
    is a placeholder, 6666, when it writes to a pipe, as the plugin and the tests run it), or
    PrusaSlicer's "estimated printing time (normal mode) = 1d 2h 3m 4s"."""
    with open(gcode, "rb") as handle:
        handle.seek(max(0, os.path.getsize(gcode) - (1 << 20)))
        tail = handle.read().decode("utf-8", "replace")
    found = re.findall(r"^;TIME_ELAPSED:([0-9.]+)", tail, re.M)
    if found:
        return float(found[-1])
    from octoprint_magnetophoretic.engine.prusa import print_estimate

    return print_estimate(tail.encode("utf-8"))


def measure(gcode, design, settings):
    """{"blocks", "added_s", "phases": {phase: s}, "cell_ul", "purge_ul", "fill_min", "fill_mean"}."""
    from octoprint_magnetophoretic.engine.render import PHASES, render_block
    from octoprint_magnetophoretic.engine.rewrite import plan_file

    _, plan = plan_file(gcode, design, settings)
    phases = dict.fromkeys(PHASES, 0.0)
    added = 0.0
    for block in plan.blocks:
        got = {}
        added += render_block(block, block.layer.state, plan, settings, phases=got)[1]
        for k, v in got.items():
            phases[k] = phases.get(k, 0.0) + v
    fills = [c.fill for b in plan.blocks for c in b.cells]
    purge = sum(b.purge_ul(settings) for b in plan.blocks)
    return {"blocks": len(plan.blocks), "added_s": added, "phases": phases,
            "cell_ul": sum(c.volume for b in plan.blocks for c in b.cells), "purge_ul": purge,
            "fill_min": min(fills), "fill_mean": sum(fills) / len(fills), "cells": len(fills)}


def main(argv):
    from geometry.bundle import load_design
    from octoprint_magnetophoretic.engine.settings import Settings, load_file

    base = {}
    if "--settings" in argv:
        i = argv.index("--settings")
        base = load_file(argv[i + 1]).as_nested()
        del argv[i:i + 2]
    names = argv or list(CASES)
    unknown = sorted(set(names) - set(CASES))
    if unknown:
        raise SystemExit("unknown case(s) %s; the cases: %s" % (", ".join(unknown), ", ".join(CASES)))
    os.makedirs(CACHE, exist_ok=True)
    for name in names:
        model, params, slicer, slicing = CASES[name]
        design_path = build(model, params)
        design = load_design(design_path)
        gcode = slice_design(name, design_path, slicer, slicing, 0)
        plastic = plastic_seconds(gcode)
        print("\n%s: %s, plastic print %.0f min (%s's estimate), %d cells in the design"
              % (name, os.path.basename(gcode), plastic / 60.0,
                 "CuraEngine" if slicer == "cura" else "PrusaSlicer", len(design.cells)))
        for strategy in ("highest", "fewest_stops"):
            settings = Settings.from_mapping(dict(base, planning=dict(base.get("planning", {}), strategy=strategy)))
            t = time.time()
            m = measure(gcode, design, settings)
            share = m["added_s"] / plastic
            print("  %-12s %3d blocks, %3d cells: +%.0f min = %.0f %% of the plastic time; purged %.2f ml for %.2f ml "
                  "in the cells (%.1fx); fill min %.0f %% mean %.0f %%  [%.1f s to plan and write]"
                  % (strategy, m["blocks"], m["cells"], m["added_s"] / 60.0, 100.0 * share, m["purge_ul"] / 1000.0,
                     m["cell_ul"] / 1000.0, m["purge_ul"] / max(m["cell_ul"], 1e-9), 100.0 * m["fill_min"],
                     100.0 * m["fill_mean"], time.time() - t))
            per_block = m["added_s"] / max(m["blocks"], 1)
            print("               per block %.1f s: %s" % (per_block, ", ".join(
                "%s %.1f s (%.0f %%)" % (k, v / max(m["blocks"], 1), 100.0 * v / max(m["added_s"], 1e-9))
                for k, v in m["phases"].items() if v > 0.05)))


if __name__ == "__main__":
    main(sys.argv[1:])
