"""Plan the injections of a print as data: which cells after which layer, where, how much, in
which order, and when the syringe needs a refill. Only `render` turns a plan into G-code.
"""

import math
import re
from dataclasses import dataclass, field

import numpy as np

from geometry.injection import Injection, find_injections, injection_windows

from .clearance import MARGIN, _inside
from .forked import fork_map, workers
from .parts import brush
from .registration import register
from .scan import GcodeError


class PlanError(GcodeError):
    """The print cannot be planned with these settings; the message says which and why."""


@dataclass(frozen=True)
class Target:
    id: int
    x: float            # injection point (needle tip XY), mm, print frame
    y: float
    z: float            # top of the layer after which the cell is injected, mm
    volume: float       # µl
    layer: int          # scan layer index
    opening: float      # mm
    fill: float         # share of the cell volume injected
    thickness: float    # of that layer, mm


@dataclass
class Block:
    layer: object       # the scan.Layer after which the block runs
    top: float          # printed top when the block runs, mm
    cells: list         # [Target] in travel order
    liquid: float       # µl leaving the syringe: purge + cells
    refill: bool        # stop for a refill before this block
    syringe_before: float  # µl in the syringe when the block starts (after any refill)
    confirm: bool = False  # the print pauses before it (planning.confirm_first_block), the user watching
    purge: float = None    # µl purged into the dump area before the cells (purge_for); None: the full purge

    def purge_ul(self, settings):
        return settings["syringe.purge_ul"] if self.purge is None else self.purge


@dataclass
class Plan:
    blocks: list
    targets: list
    skipped: list                     # [(cell id, reason)]
    registration: object
    footprint: tuple                  # (minx, miny, maxx, maxy), mm
    dump_tip: tuple                   # (x, y) of the needle tip over the dump, mm
    dump_z: float = None              # fixed dump: tip Z; design dump: None (follows the tray)
    tray: tuple = None                # tray cavity (minx, miny, maxx, maxy) in the print frame
    tray_top: float = None            # tray wall top, mm
    warnings: list = field(default_factory=list)
    paper_blocks: list = None         # with fewest_stops: the blocks the paper's rule would give (to compare)

    @property
    def liquid_ul(self):
        return sum(b.liquid for b in self.blocks)


def make_plan(scan, design, settings):
    """Plan `design` (geometry.bundle.Design) in the scanned G-code with `settings`."""
    reg = register(scan, design, settings["planning.registration_tolerance"])
    warnings = list(reg.warnings)
    od = settings.needle_width  # the needle and the XY tolerance on both sides
    layers = np.array([(top, thick) for _, top, thick in reg.layers], dtype=np.float64).reshape(-1, 2)
    solids = design.cell_solids()
    min_fill = settings["planning.min_fill"]
    fewest = settings["planning.strategy"] == "fewest_stops"
    windows, skipped = {}, []
    last = len(reg.layers) - 1
    placed = [solids[cell["id"]].translate(list(reg.offset)) for cell in design.cells]
    for cell, found in zip(design.cells, _search(placed, layers, od, min_fill, fewest)):
        if not isinstance(found, list):
            skipped.append((cell["id"], found.reason))
        elif found[0].layer == last:
            skipped.append((cell["id"], "its opening is in the body's last layer, so nothing would close it"))
        else:
            windows[cell["id"]] = found

    def target(cid, found):
        return Target(cid, found.x, found.y, found.z, found.volume, reg.layers[found.layer][0].index, found.opening,
                      found.fill, layers[found.layer][1])

    chosen = fewest_stops(windows) if fewest else {cid: w[0] for cid, w in windows.items()}
    targets = [target(cid, found) for cid, found in chosen.items()]
    footprint = tuple(scan.footprint())
    lo, hi = design.body_bounds
    body_box = (lo[0] + reg.offset[0], lo[1] + reg.offset[1], hi[0] + reg.offset[0], hi[1] + reg.offset[1])
    footprint = (min(footprint[0], body_box[0]), min(footprint[1], body_box[1]),
                 max(footprint[2], body_box[2]), max(footprint[3], body_box[3]))
    tray = tray_top = dump_z = None
    if settings["dump.source"] == "design":
        if not design.dump:
            raise PlanError("the design has no dump tray: set dump.source to 'fixed' and dump.x / dump.y / dump.z "
                            "to a container's position")
        tmin = np.asarray(design.dump["min"]) + reg.offset
        tmax = np.asarray(design.dump["max"]) + reg.offset
        tray = (tmin[0], tmin[1], tmax[0], tmax[1])
        tray_top = float(tmax[2])
        dump_tip = ((tmin[0] + tmax[0]) / 2.0, (tmin[1] + tmax[1]) / 2.0)
    else:
        dump_tip = (settings["dump.x"], settings["dump.y"])
        dump_z = settings["dump.z"]
        if _inside(footprint, dump_tip[0], dump_tip[1], MARGIN):
            raise PlanError("the fixed dump position X%.1f Y%.1f lies over the print (X%.0f..%.0f, Y%.0f..%.0f): move "
                            "it off the print area" % (dump_tip + footprint[0::2] + footprint[1::2]))
    blocks = _blocks(scan, targets, dump_tip, settings)
    if blocks and settings["planning.confirm_first_block"]:
        blocks[0].confirm = True
    if tray is not None:
        _check_tray(blocks, design.dump, reg.offset, settings)
    paper = None
    if fewest:
        paper_targets = [target(cid, w[0]) for cid, w in windows.items()]
        try:
            paper = _blocks(scan, paper_targets, dump_tip, settings)
        except PlanError:
            paper = None  # the paper's rule would not fit the syringe: nothing to compare with
    return Plan(blocks=blocks, targets=targets, skipped=skipped, registration=reg, footprint=footprint,
                dump_tip=dump_tip, dump_z=dump_z, tray=tray, tray_top=tray_top, warnings=warnings,
                paper_blocks=paper)


#: Designs with at least this many cells are searched by several processes (`forked`).
SEARCH_PARALLEL_MIN = 32


def _search(solids, layers, od, min_fill, fewest):
    """For each of `solids` (in the print frame): its injection window ([Injection], only the
    paper's layer unless `fewest`) or NotInjectable. Many cells are dealt out to forked processes
    in turn (neighbouring cells cost alike)."""
    def search(part):
        found = find_injections(part, layers, od, min_fill)
        return injection_windows(part, layers, od, min_fill, found) if fewest else \
            [[f] if isinstance(f, Injection) else f for f in found]

    n = workers() if len(solids) >= SEARCH_PARALLEL_MIN else 1
    parts = fork_map(search, [solids[i::n] for i in range(n)])
    out = [None] * len(solids)
    for i, part in enumerate(parts):
        out[i::n] = part
    return out


def fewest_stops(windows):
    """{cell id: Injection}: one layer per cell from its window ({cell id: [Injection] from the
    highest layer down, contiguous}) so that the fewest distinct layers are used.

    Each window is an interval of layers; stabbing intervals with the fewest points is solved
    exactly by the greedy choice: take the windows by their highest layer, and open a new stop at
    a window's highest layer only when the current stop lies below the window. A stop at a
    window's top is the highest (fullest) layer that serves it and all windows stabbed with it.
    """
    chosen = {}
    stop = None
    for cid, window in sorted(windows.items(), key=lambda item: (item[1][0].layer, item[0])):
        top, bottom = window[0].layer, window[-1].layer
        if stop is None or stop < bottom:
            stop = top
        chosen[cid] = window[top - stop]
    return chosen


def _blocks(scan, targets, start, settings):
    by_layer = {}
    for t in targets:
        by_layer.setdefault(t.layer, []).append(t)
    capacity = settings["syringe.capacity_ml"] * 1000.0
    reserve = settings["syringe.reserve_ml"] * 1000.0
    left = settings["syringe.initial_ml"] * 1000.0
    full = settings["syringe.purge_ul"]
    blocks = []
    top = 0.0
    tops = {}
    for layer in scan.layers:
        if layer.top is not None:
            top = max(top, layer.top)
        tops[layer.index] = top
    last = None  # the layer of the block before
    end = after_cells(settings)
    for index in sorted(by_layer):
        layer = scan.layers[index]
        cells = order_cells(by_layer[index], start, end)
        volume = sum(c.volume for c in cells)
        if full + volume > capacity - reserve:
            raise PlanError("the block after layer %d needs %.1f ml, more than the syringe holds (%.1f ml less a %.1f ml "
                            "reserve)" % (layer.number, (full + volume) / 1000, capacity / 1000, reserve / 1000))
        idle = None if last is None or layer.clock is None or last.clock is None else layer.clock - last.clock
        purge = purge_for(idle, settings)
        refill = left - (purge + volume) < reserve
        if refill:
            left = capacity
            purge = full  # fresh liquid: the needle may hold air
        need = purge + volume
        blocks.append(Block(layer=layer, top=tops[index], cells=cells, liquid=need, refill=refill,
                            syringe_before=left, purge=purge))
        left -= need
        last = layer
    return blocks


def purge_for(idle_s, settings):
    """µl to purge before a block whose needle has been idle `idle_s` seconds since the block
    before (None: the first block, or the slicer gives no clock). `syringe.purge_mode` "fixed":
    always `syringe.purge_ul` (the paper's); "idle": that full amount scaled by the idle time
    over `syringe.purge_full_after_s`, at least `syringe.purge_min_ul`, at most the full amount."""
    full = settings["syringe.purge_ul"]
    if settings["syringe.purge_mode"] == "fixed" or idle_s is None:
        return full
    share = max(0.0, idle_s) / settings["syringe.purge_full_after_s"]
    return min(full, max(settings["syringe.purge_min_ul"], full * share))


def _check_tray(blocks, dump, offset, settings):
    """Refuse a plan whose purges would overflow the printed dump tray: the liquid that can stay in it
    at a block is its cavity's area times the height printed so far above its floor."""
    lo = np.asarray(dump["min"], dtype=float) + offset
    hi = np.asarray(dump["max"], dtype=float) + offset
    area = (hi[0] - lo[0]) * (hi[1] - lo[1])
    total = 0.0
    for block in blocks:
        total += block.purge_ul(settings)
        room = area * max(0.0, min(block.top, hi[2]) - lo[2])
        if total > room:
            raise PlanError("the dump tray would overflow at the block after layer %d: %.1f ml purged by then but "
                            "only %.1f ml fit below its rim at %.1f mm; lower syringe.purge_ul, or set dump.source "
                            "to 'fixed' with a larger container" % (block.layer.number, total / 1000.0, room / 1000.0,
                                                                     block.top))


def order_cells(cells, start, end=None):
    """A short travel order from `start` (x, y) over the cells and, when given, on to `end` (where
    the head goes after the last cell): nearest neighbour, then 2-opt improvements."""
    if not cells:
        return []
    pts = np.array([[c.x, c.y] for c in cells], dtype=float)
    todo = list(range(len(cells)))
    route = []
    here = np.asarray(start, dtype=float)
    while todo:
        d = np.hypot(pts[todo, 0] - here[0], pts[todo, 1] - here[1])
        k = todo.pop(int(np.argmin(d)))
        route.append(k)
        here = pts[k]
    path = [np.asarray(start, dtype=float)] + [pts[k] for k in route]
    tail = None if end is None else np.asarray(end, dtype=float)
    order = list(range(1, len(path)))
    improved, passes = True, 0
    while improved and passes < 20:
        improved = False
        passes += 1
        for i in range(0, len(order) - 1):
            for j in range(i + 1, len(order)):
                a = path[order[i - 1]] if i > 0 else path[0]
                b = path[order[i]]
                c = path[order[j]]
                d = path[order[j + 1]] if j + 1 < len(order) else tail
                before = np.hypot(*(a - b)) + (np.hypot(*(c - d)) if d is not None else 0.0)
                after = np.hypot(*(a - c)) + (np.hypot(*(b - d)) if d is not None else 0.0)
                if after < before - 1e-9:
                    order[i:j + 1] = order[i:j + 1][::-1]
                    improved = True
    return [cells[route[k - 1]] for k in order]


def after_cells(settings):
    """Needle-tip (x, y) the head goes to after a block's last cell: the fork's first X/Y move
    (the needle is raised there), else the brush."""
    xy = next(_snippet_xy(settings["injector.fork_up"]), (settings["brush.x"], settings["brush.y"]))
    return xy[0] + settings["injector.tip_offset_x"], xy[1] + settings["injector.tip_offset_y"]


def _snippet_xy(text):
    """The nozzle's (x, y) after each line of a G-code snippet of absolute moves, from the first
    line by which both X and Y are set."""
    x = y = None
    for line in text.splitlines():
        for axis, value in re.findall(r"(?i)\b([XY])(-?\d+(?:\.\d*)?)", line.split(";")[0]):
            if axis.upper() == "X":
                x = float(value)
            else:
                y = float(value)
        if x is not None and y is not None:
            yield x, y


def outside_volume(settings):
    """[(what, x, y)] of the positions every block (or refill) sends the nozzle to that lie
    outside the printer's volume: the brush and its wipes, the refill park, the fork moves'
    X/Y, a fixed dump container. Empty when they all fit."""
    (x0, y0, _), (x1, y1, _) = settings.volume
    places = [("brush.x/y", x, y) for x, y in brush.places(settings)]
    places.append(("syringe.park_x/y", settings["syringe.park_x"], settings["syringe.park_y"]))
    if settings["dump.source"] == "fixed":
        places.append(("dump.x/y", settings["dump.x"] - settings["injector.tip_offset_x"],
                       settings["dump.y"] - settings["injector.tip_offset_y"]))
    for key in ("injector.fork_down", "injector.fork_up"):
        places.extend((key, x, y) for x, y in _snippet_xy(settings[key]))
    out = []
    for what, x, y in places:
        if not (x0 - 1e-6 <= x <= x1 + 1e-6 and y0 - 1e-6 <= y <= y1 + 1e-6) and (what, x, y) not in out:
            out.append((what, x, y))
    return out
