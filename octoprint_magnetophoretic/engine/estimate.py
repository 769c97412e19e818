"""What injections will cost before any G-code exists: blocks, liquid and added print time.

For the design editor's figures. `render` measures the real duration of each block it writes;
this estimate walks the same steps with assumed distances (the head's position at a layer change
and the exact travel order are unknown before slicing), so it is a guide, not a promise.
"""

import math

from .render import SNIPPET_LINE_S, TOOL_CHANGE_S

#: Bed centre the model is assumed to stand at (Cura's default placement on a 220 mm bed), mm.
BED_CENTRE = (110.0, 110.0)
#: Travel between the model and its dump tray and back, mm.
DUMP_TRAVEL = 60.0


def block_heights(tops, layer_height):
    """Heights (mm) of the injection blocks: cells whose tops fall in the same layer share one.

    `tops` : iterable of float, the height (mm) of each cell's top above the bed.
    """
    layers = sorted({int(math.floor(t / layer_height + 1e-9)) for t in tops})
    return [(k + 1) * layer_height for k in layers]


def added_seconds(heights, cell_volumes_ul, cell_spacing, settings):
    """Estimated seconds that injection blocks at `heights` (mm) add to a print.

    `cell_volumes_ul` : the volume of each injected cell, µl; `cell_spacing` : typical distance
    between neighbouring cells, mm; `settings` : engine.settings.Settings.
    """
    s = settings
    travel, zs = s["injector.travel_speed"], s["injector.z_speed"]
    lift = s["injector.tip_drop"] + s["injector.travel_clearance"] + 1.0
    dwell = s["syringe.dwell_ms"] / 1000.0
    snippet = SNIPPET_LINE_S * (len(s["injector.fork_down"].splitlines()) + len(s["injector.fork_up"].splitlines()))
    brush = 2.0 * math.hypot(s["brush.x"] - BED_CENTRE[0], s["brush.y"] - BED_CENTRE[1])
    per_block = (2 * TOOL_CHANGE_S + snippet
                 + (DUMP_TRAVEL + brush) / travel
                 + 6.0 * lift / zs
                 + (s["syringe.purge_ul"] + s["syringe.retract_ul"]) / s["syringe.inject_speed"] + dwell
                 + s["syringe.retract_ul"] / s["syringe.retract_speed"]
                 + 2.0 * s["filament.over_retract"] / s["filament.retract_speed"]
                 + (s["filament.over_retract"] + s["filament.purge"]) / s["filament.purge_speed"]
                 + s["brush.wipes"] * s["brush.wipe_length"] / s["brush.wipe_speed"])
    per_cell = (cell_spacing / travel + 2.0 * (s["injector.clearance"] + 1.0) / zs + dwell
                + s["syringe.retract_ul"] / s["syringe.inject_speed"]
                + s["syringe.retract_ul"] / s["syringe.retract_speed"])
    # the brush sits at a fixed height: the head goes down to it and back up from each block
    brush_z = sum(2.0 * abs(h + lift - s["brush.z"]) for h in heights) / zs
    volumes = list(cell_volumes_ul)
    return (len(heights) * per_block + brush_z + len(volumes) * per_cell
            + sum(volumes) / s["syringe.inject_speed"])
