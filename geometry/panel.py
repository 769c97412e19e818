"""Flat test panels: a W x H plate whose top is a grid of cells (the paper's 40 x 40 mm samples).

The plate lies on the bed: bottom screen, cells of the given depth, top screen (the display side,
printed over the cells as bridges). A dump tray can be placed beside it.
"""

import math

import numpy as np

from . import cells as cellgeom
from .meshes import _require_manifold, prism, to_trimesh

#: Dump tray: outer size, wall and floor thickness, gap to the model (mm).
TRAY_SIZE = 30.0  # 26.8 mm square cavity: 0.7 ml per mm of height
TRAY_WALL = 1.6
TRAY_FLOOR = 1.0
TRAY_GAP = 5.0


def grid_centres(shape, size, gap, width, height, margin):
    """(n, 2) float cell centres (mm) filling [margin, width - margin] x [margin, height - margin]."""
    if shape == "hexagon":
        flats = cellgeom.opening("hexagon", size)
        dx = flats + gap
        dy = dx * math.sqrt(3.0) / 2.0
        half_w, half_h = flats / 2.0, size / 2.0
    else:
        dx = dy = size + gap
        half_w = half_h = size / 2.0
    x0, x1 = margin + half_w, width - margin - half_w
    y0, y1 = margin + half_h, height - margin - half_h
    if x1 < x0 or y1 < y0:
        return np.zeros((0, 2))
    rows = int(math.floor((y1 - y0) / dy + 1e-9)) + 1
    pts = []
    for r in range(rows):
        shift = dx / 2.0 if shape == "hexagon" and r % 2 else 0.0
        cols = int(math.floor((x1 - x0 - shift) / dx + 1e-9)) + 1
        used_w = (cols - 1) * dx + shift
        for c in range(cols):
            pts.append((x0 + (x1 - x0 - used_w) / 2.0 + shift + c * dx, y0 + (y1 - y0 - (rows - 1) * dy) / 2.0 + r * dy))
    return np.array(pts, dtype=np.float64)


#: Where the dump tray may stand beside a design's model (`tray_origin`).
TRAY_SIDES = ("front", "back", "left", "right")


def tray_origin(side, lo, hi):
    """(x0, y0) of the tray's outer corner on `side` of the XY box `lo`..`hi` (mm): TRAY_GAP away,
    at the box's front or left end (front, as designs always had it: the front left)."""
    if side == "back":
        return lo[0], hi[1] + TRAY_GAP
    if side == "left":
        return lo[0] - TRAY_GAP - TRAY_SIZE, lo[1]
    if side == "right":
        return hi[0] + TRAY_GAP, lo[1]
    return lo[0], lo[1] - TRAY_GAP - TRAY_SIZE


def tray(x0, y0, height):
    """Manifold of an open dump tray with its outer corner at (x0, y0) and its inner cavity bounds."""
    m3 = _require_manifold()
    outer = m3.Manifold.cube([TRAY_SIZE, TRAY_SIZE, height]).translate([x0, y0, 0.0])
    inner_size = TRAY_SIZE - 2 * TRAY_WALL
    inner = m3.Manifold.cube([inner_size, inner_size, height]).translate(
        [x0 + TRAY_WALL, y0 + TRAY_WALL, TRAY_FLOOR])
    cavity = {"min": [x0 + TRAY_WALL, y0 + TRAY_WALL, TRAY_FLOOR],
              "max": [x0 + TRAY_WALL + inner_size, y0 + TRAY_WALL + inner_size, height]}
    return outer - inner, cavity


def make_panel(width=40.0, height=40.0, shape="square", size=4.0, gap=1.0, depth=3.0, screen=0.6,
               margin=2.0, needle_gauge=14, dump_tray=True):
    """Build a panel.

    Returns
    -------
    body : trimesh.Trimesh
      Plate minus cells (plus the tray), mm, bottom at z = 0.
    cells : list of (id, trimesh.Trimesh, axis)
    info : dict
      'dump' (tray cavity or None), 'model_bounds', 'parameters'.
    """
    cellgeom.check_bounds(shape, size, depth, screen, gap, needle_gauge)
    if width <= 0 or height <= 0 or width > 500 or height > 500:
        raise cellgeom.CellBoundsError("panel size %.1f x %.1f mm is outside 0..500 mm" % (width, height))
    m3 = _require_manifold()
    thickness = 2 * screen + depth
    plate = m3.Manifold.cube([width, height, thickness])
    centres = grid_centres(shape, size, gap, width, height, margin)
    if len(centres) == 0:
        raise cellgeom.CellBoundsError("no %s of %.1f mm fits a %.0f x %.0f mm panel with a %.1f mm margin"
                                       % (shape, size, width, height, margin))
    solids = [prism(cellgeom.outline(shape, size, c), screen, screen + depth) for c in centres]
    body = m3.Manifold.batch_boolean([plate] + solids, m3.OpType.Subtract)
    model_bounds = [[0.0, 0.0, 0.0], [width, height, thickness]]
    dump = None
    if dump_tray:
        t, dump = tray(0.0, -TRAY_GAP - TRAY_SIZE, thickness)
        body = body + t
    cells = [(i, to_trimesh(s), (0.0, 0.0, 1.0)) for i, s in enumerate(solids)]
    params = {"kind": "panel", "width": width, "height": height, "shape": shape, "size": size, "gap": gap,
              "depth": depth, "screen": screen, "margin": margin, "needle_gauge": needle_gauge}
    return to_trimesh(body), cells, {"dump": dump, "model_bounds": model_bounds, "parameters": params}
