"""What injections will cost before any G-code exists: blocks, liquid and added print time.

For the design editor's figures. The time runs the very phases `render` writes (`write_block`) on
a writer that only counts, in the plan's travel order; the head's position at a layer change and
the layers' real tops are unknown before slicing, so it is a guide, not a promise.
"""

import math
from types import SimpleNamespace

import numpy as np

from geometry.panel import TRAY_SIZE, tray_origin

from . import mixture
from .plan import Block, Target, after_cells, order_cells
from .render import write_block
from .state import State
from .writer import Writer

#: Bed centre the model is assumed to stand at (Cura's default placement on a 220 mm bed), mm.
BED_CENTRE = (110.0, 110.0)


def groups(tops, layer_height):
    """{layer index: [cell index]}: cells whose tops fall in the same layer share one block.

    `tops` : sequence of float, the height (mm) of each cell's top above the bed.
    """
    out = {}
    for i, top in enumerate(tops):
        out.setdefault(int(math.floor(top / layer_height + 1e-9)), []).append(i)
    return dict(sorted(out.items()))


def added_seconds(tops, volumes_ul, layer_height, settings, xy=None, cell_spacing=5.0, dump_side="front"):
    """Estimated seconds the injection blocks add to a print: every block's phases on a counting
    writer, its cells in the plan's travel order (`plan.order_cells`).

    `tops` (mm) and `volumes_ul` (µl): one per injected cell; `xy` (n, 2) mm: the cells' centres in
    the model's frame (the model stands at the bed centre, its dump tray on `dump_side` as a design
    places it), or None for cells in a row `cell_spacing` mm apart; `settings`: engine Settings.
    """
    cx, cy = BED_CENTRE
    n = len(tops)
    if xy is None or n == 0:
        xy = np.column_stack([(np.arange(n) - (n - 1) / 2.0) * cell_spacing, np.zeros(n)])
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if n:
        xy = xy - (xy.min(axis=0) + xy.max(axis=0)) / 2.0 + (cx, cy)
        x0, y0 = tray_origin(dump_side, xy.min(axis=0), xy.max(axis=0))
        dump_tip = (x0 + TRAY_SIZE / 2.0, y0 + TRAY_SIZE / 2.0)
    else:
        dump_tip = (cx, cy)
    plan = SimpleNamespace(dump_tip=dump_tip, dump_z=None, tray_top=math.inf)
    total = 0.0
    end = after_cells(settings)
    for k, members in groups(tops, layer_height).items():
        top = (k + 1) * layer_height
        plan.tray_top = top  # the tray is at most as high as what is printed
        cells = [Target(i, xy[i, 0], xy[i, 1], top, float(volumes_ul[i]), k, 0.0, 1.0, layer_height)
                 for i in members]
        layer = SimpleNamespace(number=k, clock=None, moves_s=None)  # no slicer's clock in an estimate
        block = Block(layer=layer, top=top, cells=order_cells(cells, dump_tip, end), liquid=0.0,
                      refill=False, syringe_before=0.0)
        w = Writer(settings, cx, cy, top, record=False)
        write_block(w, block, State(x=cx, y=cy, z=top, e=0.0), plan, settings)
        total += w.seconds
    return total


def figures(tops, volumes_ul, layer_height, settings, xy=None, dump_side="front"):
    """The editor's figures for the injectable cells (`tops` mm, `volumes_ul` µl, `xy` (n, 2) mm:
    one per cell): blocks, liquid in the cells and purged, the mixture to weigh out, the added time."""
    blocks = len(groups(tops, layer_height))
    cell_ml = float(sum(volumes_ul)) / 1000.0
    purge_ml = blocks * settings["syringe.purge_ul"] / 1000.0
    liquid = settings["syringe.mixture"]
    # without the slicer's clock the purge scaled by idle time is not known: the full purge is its bound
    return {"blocks": blocks, "cell_ml": round(cell_ml, 2), "purge_ml": round(purge_ml, 2),
            "purge_at_most": settings["syringe.purge_mode"] != "fixed",
            "mixture_g": {k: round(v, 1) for k, v in mixture.grams(cell_ml + purge_ml, liquid).items()},
            "mixture": liquid, "mixture_ratio": mixture.ratio_text(liquid),
            "added_time_s": round(added_seconds(tops, volumes_ul, layer_height, settings, xy,
                                                         dump_side=dump_side), 1)}


def strategy(blocks, seconds, fills, settings, purge_ul=None):
    """One planning strategy's figures, as the report of a processed file and the editor both give
    them: its `blocks` (count), the time they add (`seconds`), the liquid purged before them (ml:
    `purge_ul` in all, or the full purge before each block) and the cells' fill (`fills`:
    fractions of each cell's volume below its injection)."""
    purged = blocks * settings["syringe.purge_ul"] if purge_ul is None else purge_ul
    return {"blocks": blocks, "added_time_s": round(seconds, 1),
            "purge_ml": round(purged / 1000.0, 3),
            "fill_min": round(min(fills), 4) if fills else None, "fill_max": round(max(fills), 4) if fills else None,
            "fill_mean": round(sum(fills) / len(fills), 4) if fills else None}
