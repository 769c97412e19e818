"""End-to-end assertions on processed G-code: the output contract and the simulator's invariants."""

import numpy as np
import shapely

from geometry import needle
from geometry.bundle import load_design
from geometry.meshes import section_polygons
from marlin_sim import Hardware, Marlin, strip_blocks


def hardware(settings):
    return Hardware(
        steps_per_ml=settings["syringe.steps_per_ml"],
        firmware_e1_steps=settings["syringe.firmware_steps_per_unit"],
        extrude_maxlength=settings.e_move_limit,
        tip_offset=(settings["injector.tip_offset_x"], settings["injector.tip_offset_y"]),
        tip_drop=settings["injector.tip_drop"],
        needle_od=needle.outer_diameter(settings["injector.needle_gauge"]),
        heaterless_e1=settings["injector.cold_extrusion"] == "block",
        syringe_ml=settings["syringe.initial_ml"],
        capacity_ml=settings["syringe.capacity_ml"],
        firmware=settings["firmware.flavor"],
        steps_per_rotation=settings["firmware.klipper_steps_per_rotation"],
    )


def process(src, design_path, folder, settings=None):
    """Inject `src` for the design into `folder`/out.mag.gcode and check it all (verify_processed):
    (report, output path)."""
    import os

    from octoprint_magnetophoretic.engine import inject_file
    from octoprint_magnetophoretic.engine.settings import Settings

    settings = settings or Settings()
    out = os.path.join(str(folder), "out.mag.gcode")
    report = inject_file(src, load_design(design_path), settings, out)
    verify_processed(src, out, design_path, settings, report)
    return report, out


def body_path(design_path):
    """The body STL of a design bundle."""
    import os

    design = load_design(design_path)
    return os.path.join(design.folder, design.body_file)


def verify_processed(src, out, design_path, settings, report):
    """Assert everything a user relies on for one processed file; return the simulator result."""
    with open(src, "rb") as f:
        original = f.read().decode("utf-8")
    with open(out, "rb") as f:
        processed = f.read().decode("utf-8")
    # every input line unchanged and in order, plus blocks
    assert strip_blocks(processed) == original
    design = load_design(design_path)
    offset = np.array(report["registration"]["offset"])
    sim = Marlin(hardware(settings))
    if settings["dump.source"] == "design":
        lo = np.array(design.dump["min"]) + offset
        hi = np.array(design.dump["max"]) + offset
        sim.dump_zone = (lo[0], lo[1], hi[0], hi[1])
    else:
        x, y = settings["dump.x"], settings["dump.y"]
        sim.dump_zone = (x - 0.5, y - 0.5, x + 0.5, y + 0.5)
    result = sim.run(processed.splitlines())
    assert not sim.in_block, "the file ends inside a block"
    planned = {c["id"]: c for c in report["cells"]}
    skipped = {c["id"] for c in report["not_injectable"]}
    assert set(planned) | skipped == {c["id"] for c in design.cells}
    assert not set(planned) & skipped
    assert set(result.injected) == set(planned), "cells injected differ from the plan"
    od = needle.outer_diameter(settings["injector.needle_gauge"])
    solids = design.cell_solids()
    for cid, cell in planned.items():
        got = result.injected[cid]
        assert abs(got.volume - cell["volume_ul"]) <= 0.005 * cell["volume_ul"] + 0.01, (cid, got.volume, cell)
        assert abs(got.planned - cell["volume_ul"]) <= 0.01
        assert abs(got.z - (cell["z"] + settings["injector.clearance"])) < 1e-3, (cid, got.z, cell["z"])
        solid = solids[cid].translate(list(offset))
        opening = section_polygons(solid, cell["z"] - cell["layer_thickness"] / 2.0)
        needle_disc = shapely.Point(got.x, got.y).buffer(od / 2.0 - 0.02)
        assert opening.contains(needle_disc), "cell %d: the needle at (%.2f, %.2f) is not inside its opening" % (
            cid, got.x, got.y)
        assert abs(solid.volume() * cell["fill"] - cell["volume_ul"]) < 0.01 * cell["volume_ul"] + 0.01
    assert result.blocks == report["totals"]["blocks"]
    assert result.refills == report["totals"]["refills"]
    assert result.min_syringe_ul >= -1e-6
    return result
