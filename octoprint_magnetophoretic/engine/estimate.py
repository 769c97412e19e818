"""What injections will cost before any G-code exists: blocks, liquid and added print time.

For the design editor's figures. The time runs the very phases `render` writes (`write_block`) on
a writer that only counts, with assumed positions: the head's position at a layer change and the
travel order are unknown before slicing, so it is a guide, not a promise.
"""

import math
from types import SimpleNamespace

from . import mixture
from .plan import Block, Target
from .render import write_block
from .state import State
from .writer import Writer

#: Bed centre the model is assumed to stand at (Cura's default placement on a 220 mm bed), mm.
BED_CENTRE = (110.0, 110.0)
#: Distance from the model's cells to its dump tray, mm (the tray is printed in front of the model).
DUMP_DISTANCE = 30.0


def groups(tops, layer_height):
    """{layer index: [cell index]}: cells whose tops fall in the same layer share one block.

    `tops` : sequence of float, the height (mm) of each cell's top above the bed.
    """
    out = {}
    for i, top in enumerate(tops):
        out.setdefault(int(math.floor(top / layer_height + 1e-9)), []).append(i)
    return dict(sorted(out.items()))


def block_heights(tops, layer_height):
    """Heights (mm) of the injection blocks, in print order."""
    return [(k + 1) * layer_height for k in groups(tops, layer_height)]


def added_seconds(tops, volumes_ul, layer_height, cell_spacing, settings):
    """Estimated seconds the injection blocks add to a print: every block's phases on a counting
    writer, its cells in a row `cell_spacing` mm apart at the bed centre.

    `tops` (mm) and `volumes_ul` (µl): one per injected cell; `settings`: engine Settings.
    """
    cx, cy = BED_CENTRE
    plan = SimpleNamespace(dump_tip=(cx, cy - DUMP_DISTANCE), dump_z=None, tray_top=math.inf)
    total = 0.0
    for k, members in groups(tops, layer_height).items():
        top = (k + 1) * layer_height
        plan.tray_top = top  # the tray is at most as high as what is printed
        start = cx - cell_spacing * (len(members) - 1) / 2.0
        cells = [Target(i, start + n * cell_spacing, cy, top, float(volumes_ul[i]), k, 0.0, 1.0, layer_height)
                 for n, i in enumerate(members)]
        block = Block(layer=SimpleNamespace(number=k), top=top, cells=cells, liquid=0.0, refill=False,
                      syringe_before=0.0)
        w = Writer(settings, cx, cy, top, record=False)
        write_block(w, block, State(x=cx, y=cy, z=top, e=0.0), plan, settings)
        total += w.seconds
    return total


def figures(tops, volumes_ul, layer_height, cell_spacing, settings):
    """The editor's figures for the injectable cells (`tops` mm, `volumes_ul` µl, one per cell):
    blocks, liquid in the cells and purged, the mixture to weigh out, the added time."""
    blocks = len(groups(tops, layer_height))
    cell_ml = float(sum(volumes_ul)) / 1000.0
    purge_ml = blocks * settings["syringe.purge_ul"] / 1000.0
    return {"blocks": blocks, "cell_ml": round(cell_ml, 2), "purge_ml": round(purge_ml, 2),
            "mixture_g": {k: round(v, 1) for k, v in mixture.grams(cell_ml + purge_ml).items()},
            "added_s": round(added_seconds(tops, volumes_ul, layer_height, cell_spacing, settings))}
