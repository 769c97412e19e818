"""The printer draws a picture: a magnet on the print head visits every cell that turns dark.

Planning (`plan_drawing`) and writing (`render_drawing`) are apart, as for injections. The part is
still on the bed where it was printed (the registration of its G-code gives where); the magnet's
face is at `magnet.offset_*` from the nozzle tip and faces `magnet.direction`. A dark cell is
drawn by bringing the face to `working_distance` from the cell's outer surface along the
direction, holding it there and leaving the same way; between cells the face stays farther than
`reach` from every cell, and the nozzle and the magnet clear the print (its height field, and for
a side magnet its extent along the direction) by `clearance`.

Units: mm, mm/s, ms; positions in printer coordinates.
"""

import math
import os
from dataclasses import dataclass

import numpy as np

from geometry import picture
from geometry.picture import PictureError  # noqa: F401 (this module's API)
from geometry.schema import N_, Field, coerce_rows

from . import mark
from .writer import MARK, RenderError, num

#: How a picture is fit onto the cells (the CLI's options and the plugin's /draw fields).
FIT = (
    Field("threshold", 0.5, "float", 0.0, 1.0, help="darkness from which a cell turns dark", step=0.05,
          label=N_("Threshold"), hint=N_("A cell turns dark where the picture is at least this dark")),
    Field("dither", False, "bool", help="error diffusion over the cells (greyscale pictures)",
          label=N_("Dither"), hint=N_("Greys as a pattern of dark and light cells")),
    Field("scale", 1.0, "float", 0.01, 100.0, help="the picture's size, 1 = fit to the drawable cells", step=0.05,
          label=N_("Picture size"), hint=N_("1 fits the picture to the cells the magnet can reach")),
    Field("rotate", 0.0, "float", -360.0, 360.0, "°", help="counter-clockwise", step=5.0,
          label=N_("Rotate picture"), hint=N_("Counter-clockwise")),
    Field("shift_u", 0.0, "float", -1000.0, 1000.0, "mm", help="the picture moved right", step=1.0,
          label=N_("Move right"), hint=N_("As seen from the magnet")),
    Field("shift_v", 0.0, "float", -1000.0, 1000.0, "mm", help="the picture moved up", step=1.0,
          label=N_("Move up"), hint=N_("As seen from the magnet")),
)
GRID = 0.5            # the print's height fields, mm per cell
NOZZLE_RADIUS = 1.0   # the part of the head around the nozzle tip that must clear the print, mm


class DrawError(ValueError):
    """A drawing cannot be planned with these settings."""


def check_fit(values, error=ValueError):
    """plan_drawing's keyword arguments from `values` (FIT's keys; a missing one takes its default),
    each checked by its row; `error` for a bad one."""
    got = coerce_rows(FIT, values, error)
    return {"threshold": got["threshold"], "dither": got["dither"], "scale": got["scale"], "rotate": got["rotate"],
            "shift": (got["shift_u"], got["shift_v"])}


@dataclass
class Field2D:
    """The print's extent along one direction: for each (u, v) grid cell the largest `value` of the
    print's surface there (for "down": its height), -inf where there is none. Conservative: each
    (small) triangle's highest value over every grid cell its footprint touches."""

    lo: np.ndarray      # (2,) u, v of grid cell (0, 0)'s corner
    values: np.ndarray  # (nu, nv) float

    def max_near(self, uv, radius):
        """The largest value within `radius` of (u, v) (a square window), -inf for none."""
        i0, j0 = np.floor((np.asarray(uv) - radius - self.lo) / GRID).astype(int)
        i1, j1 = np.floor((np.asarray(uv) + radius - self.lo) / GRID).astype(int)
        nu, nv = self.values.shape
        i0, j0, i1, j1 = max(i0, 0), max(j0, 0), min(i1, nu - 1), min(j1, nv - 1)
        if i0 > i1 or j0 > j1:
            return -math.inf
        return float(self.values[i0:i1 + 1, j0:j1 + 1].max())


def extent_field(triangles, direction):
    """Field2D of (m, 3, 3) print-frame triangles seen along `direction` (value: -p·d, how far the
    print comes towards a viewer looking that way; for "down" its height). Each triangle is
    sampled at the grid points inside it and along its edges (walls seen edge-on), then every
    grid cell takes the largest value of its neighbours too, so the field errs on the high side."""
    from scipy.ndimage import maximum_filter

    d, u, v = picture.view_axes(direction)
    tri = np.asarray(triangles, dtype=float).reshape(-1, 3, 3)
    uv = np.stack([tri @ u, tri @ v], axis=-1)                # (m, 3, 2)
    w = tri @ -d                                              # (m, 3)
    lo = uv.reshape(-1, 2).min(axis=0) - 2 * GRID
    hi = uv.reshape(-1, 2).max(axis=0) + 2 * GRID
    shape = tuple(np.ceil((hi - lo) / GRID).astype(int) + 1)
    grid = np.full(shape, -np.inf)
    # edges: points every half grid cell, each the value interpolated along the edge
    for a, b in ((0, 1), (1, 2), (2, 0)):
        length = np.linalg.norm(uv[:, b] - uv[:, a], axis=1)
        n = np.maximum(1, np.ceil(length / (GRID / 2)).astype(int))
        idx = np.repeat(np.arange(len(tri)), n + 1)
        t = (np.arange(len(idx)) - np.repeat(np.cumsum(n + 1) - (n + 1), n + 1)) / np.repeat(n, n + 1)
        p = uv[idx, a] + (uv[idx, b] - uv[idx, a]) * t[:, None]
        val = w[idx, a] + (w[idx, b] - w[idx, a]) * t
        ij = np.floor((p - lo) / GRID).astype(int)
        np.maximum.at(grid, (ij[:, 0], ij[:, 1]), val)
    # insides: the grid points in each triangle's box, barycentric
    i0 = np.floor((uv.min(axis=1) - lo) / GRID).astype(int)
    i1 = np.floor((uv.max(axis=1) - lo) / GRID).astype(int)
    counts = (i1[:, 0] - i0[:, 0] + 1) * (i1[:, 1] - i0[:, 1] + 1)
    for chunk in np.array_split(np.arange(len(tri)), max(1, int(counts.sum() // 2_000_000) + 1)):
        c = counts[chunk]
        idx = np.repeat(chunk, c)
        k = np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c)
        width = (i1[idx, 1] - i0[idx, 1] + 1)
        gi, gj = i0[idx, 0] + k // width, i0[idx, 1] + k % width
        pu, pv = lo[0] + (gi + 0.5) * GRID, lo[1] + (gj + 0.5) * GRID
        (x0, y0), (x1, y1), (x2, y2) = (uv[idx, 0].T, uv[idx, 1].T, uv[idx, 2].T)
        den = (y1 - y2) * (x0 - x2) + (x2 - x1) * (y0 - y2)
        safe = np.where(np.abs(den) > 1e-12, den, 1.0)
        l0 = ((y1 - y2) * (pu - x2) + (x2 - x1) * (pv - y2)) / safe
        l1 = ((y2 - y0) * (pu - x2) + (x0 - x2) * (pv - y2)) / safe
        l2 = 1.0 - l0 - l1
        inside = (np.abs(den) > 1e-12) & (l0 >= -1e-9) & (l1 >= -1e-9) & (l2 >= -1e-9)
        val = l0 * w[idx, 0] + l1 * w[idx, 1] + l2 * w[idx, 2]
        np.maximum.at(grid, (gi[inside], gj[inside]), val[inside])
    return Field2D(lo, maximum_filter(grid, size=3, mode="constant", cval=-np.inf))


def ray_distances(origin, direction, triangles):
    """(k,) sorted distances t > 0 at which the ray origin + t * direction crosses `triangles`
    ((m, 3, 3); Möller–Trumbore over all of them)."""
    v0, e1, e2 = triangles[:, 0], triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = origin - v0
    a = np.einsum("ij,ij->i", tv, p) * inv
    q = np.cross(tv, e1)
    b = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (a >= -1e-9) & (b >= -1e-9) & (a + b <= 1 + 1e-9) & (t > 1e-6)
    t = np.sort(t[hit])
    # a ray through an edge or a vertex meets each triangle there: one crossing
    return t[np.concatenate([[True], np.diff(t) > 1e-6])] if len(t) else t


def cell_axes(design):
    """(n, 3) unit outward axis of each cell (design.cells order); +Z for a cell without one."""
    axes = np.array([c["axis"] if c.get("axis") is not None else (0.0, 0.0, 1.0) for c in design.cells], dtype=float)
    return axes / np.maximum(np.linalg.norm(axes, axis=1), 1e-12)[:, None]


def surface_points(design, offset):
    """(n, 3) the outer surface point of each cell (design.cells order) in the print frame: where a
    ray from the cell's centre along its axis leaves the body (its second crossing: the cavity's
    ceiling, then the screen's outside); the centre pushed out by depth/2 + screen if it misses."""
    from scipy.spatial import cKDTree

    tri = np.asarray(design.body_triangles(), dtype=float).reshape(-1, 3, 3)
    centres = np.array([c["centre"] for c in design.cells], dtype=float)
    axes = cell_axes(design)
    p = design.parameters or {}
    depth, screen = float(p.get("depth", 3.0)), float(p.get("screen", 0.6))
    out = centres + axes * (depth / 2.0 + screen)
    reach = depth + 2 * screen + 2.0
    centroid = tri.mean(axis=1)
    size = np.linalg.norm(tri - centroid[:, None, :], axis=2).max(axis=1) if len(tri) else np.zeros(0)
    # small triangles found near each cell by their centres; the few large ones always tried
    small = size <= 2.0
    big = tri[~small]
    tri_small = tri[small]
    tree = cKDTree(centroid[small]) if small.any() else None
    for i in range(len(centres)):
        near = tri_small[tree.query_ball_point(centres[i], reach + 2.0)] if tree is not None else tri_small
        t = ray_distances(centres[i], axes[i], np.concatenate([near, big]) if len(big) else near)
        t = t[t < reach]
        if len(t) >= 2:
            out[i] = centres[i] + axes[i] * t[1]
    return out + np.asarray(offset, dtype=float)


@dataclass
class Pixel:
    id: int
    surface: np.ndarray          # (3,) the cell's outer surface point
    on: bool
    reachable: bool
    why: str = ""                # why it cannot be reached
    standoff: float = 0.0        # the face's distance from the surface while drawing it, mm

    @property
    def state(self):
        """What the cell will be, as the editor colours it: dark (drawn), light, or out of reach
        while the picture wants it dark (unreachable_dark) or light (unreachable)."""
        if self.reachable:
            return "dark" if self.on else "light"
        return "unreachable_dark" if self.on else "unreachable"


@dataclass
class Drawing:
    pixels: list                 # [Pixel], design.cells order
    order: list                  # ids of the dark reachable cells in drawing order
    direction: str
    offset: np.ndarray
    top: float                   # the print's highest point, mm
    height: object = None        # Field2D of the print's height
    path: np.ndarray = None      # (n, 3) the magnet face's positions, printer frame, as rendered

    def summary(self):
        on = [p for p in self.pixels if p.on]
        return {"cells": len(self.pixels), "facing": sum(1 for p in self.pixels if p.why != "faces away"),
                "reachable": sum(1 for p in self.pixels if p.reachable), "dark": len(on),
                "drawn": len(self.order), "dark_unreachable": sum(1 for p in on if not p.reachable)}


def _blocked(surface, d, s, height, along, direction, volume):
    """(why the magnet cannot draw at `surface`, empty when it can; the face's distance from the
    surface there, mm). The flat face stops `working_distance` from the cell, or farther where the
    surface around the cell comes closer to the magnet (a curved or tilted face), as long as that
    stays within the magnet's reach."""
    r = s["magnet.diameter"] / 2.0
    clear = s["magnet.clearance"]
    _, u, v = picture.view_axes(direction)
    # nothing of the print between the magnet and the cell; a surface turning towards the magnet
    # keeps the face farther off
    seen = along.max_near(np.array([surface @ u, surface @ v]), r * 0.999) - float(surface @ -d)
    standoff = max(s["magnet.working_distance"], seen + 0.1)
    if standoff > 0.8 * s["magnet.reach"]:
        if seen > 0.8 * s["magnet.reach"] + 1.0:
            return "the print is in the magnet's way", standoff
        return "the surface around it turns away from the magnet's flat face", standoff
    face = surface - d * standoff
    nozzle = face - np.array([s["magnet.offset_x"], s["magnet.offset_y"], s["magnet.offset_z"]])
    approach = nozzle - d * (s["magnet.reach"] + clear)
    lo, hi = volume
    for p in (nozzle, approach):
        if not all(a - 1e-6 <= x <= b + 1e-6 for x, a, b in zip(p, lo, hi)):
            return "the nozzle would leave the printer's volume", standoff
    # the head around the nozzle, above the print
    if height.max_near(nozzle[:2], NOZZLE_RADIUS) > nozzle[2] - clear:
        return "the nozzle would touch the print", standoff
    if direction != "down":
        # a side magnet: its body behind the face, and the mount rising from it to the head, clear
        # what lies under them (an overhang above the cell blocks it)
        behind = face[:2] - d[:2] * (r + clear)
        if height.max_near(behind, r) > face[2] - r - clear:
            return "the print is in the way of the magnet's mount", standoff
    return "", standoff


def plan_drawing(design, offset, darkness, settings, scale=1.0, rotate=0.0, shift=(0.0, 0.0),
                 threshold=0.5, dither=False):
    """Which cells turn dark and the order the magnet visits them: a Drawing.

    `offset` (3,): print = design + offset (the registration's); `darkness` (H, W) in [0, 1]; the
    nozzle stays inside `settings.volume` ((x0, y0, z0), (x1, y1, z1))."""
    s = settings
    volume = settings.volume
    direction = s["magnet.direction"]
    d, u, v = picture.view_axes(direction)
    offset = np.asarray(offset, dtype=float)
    tri = design.body_triangles().reshape(-1, 3, 3) + offset
    height = extent_field(tri, "down")
    along = height if direction == "down" else extent_field(tri, direction)
    surfaces = surface_points(design, offset)
    faces = picture.facing(cell_axes(design), direction, s["magnet.max_angle"])
    why, standoff = [], []
    for i, surface in enumerate(surfaces):
        w, off = ("faces away", 0.0) if not faces[i] else _blocked(surface, d, s, height, along, direction, volume)
        why.append(w)
        standoff.append(off)
    ok = np.array([w == "" for w in why])
    if not ok.any():
        raise DrawError("the magnet (facing %s) reaches none of the %d cells" % (direction, len(surfaces)))
    uv = picture.plane_coords(surfaces, direction)
    radius = 0.5 * picture.pitch(uv[ok]) if ok.sum() > 1 else s["magnet.diameter"]
    dark = np.zeros(len(surfaces))
    dark[ok] = picture.sample(darkness, uv[ok], radius, scale=scale, rotate=rotate, offset=shift)
    on = np.zeros(len(surfaces), dtype=bool)
    on[ok] = picture.pixels(dark[ok], uv[ok], threshold=threshold, dither=dither)
    pixels = [Pixel(int(c["id"]), surfaces[i], bool(on[i]), bool(ok[i]), why[i], standoff[i])
              for i, c in enumerate(design.cells)]
    order = _order([p for p in pixels if p.on], surfaces, u, v)
    top = float(tri[..., 2].max())
    return Drawing(pixels, order, direction, offset, top, height)


def _order(dark, surfaces, u, v):
    """A short visiting order (nearest neighbour, then 2-opt) over the dark cells' picture positions."""
    from .plan import order_cells

    @dataclass
    class _P:
        id: int
        x: float
        y: float

    if not dark:
        return []
    pts = [_P(p.id, float(p.surface @ u), float(p.surface @ v)) for p in dark]
    start = (min(p.x for p in pts), max(p.y for p in pts))
    return [p.id for p in order_cells(pts, start)]


class _Path:
    """G0 lines of the nozzle, each checked: the nozzle and the face inside the volume, the face
    farther than `reach` from every light cell, except the cell being drawn."""

    def __init__(self, s, drawing, volume):
        from scipy.spatial import cKDTree

        self.s = s
        self.lines = []
        self.seconds = 0.0
        self.pos = None
        self.o = np.array([s["magnet.offset_x"], s["magnet.offset_y"], s["magnet.offset_z"]])
        self.volume = volume
        self.points = []  # the nozzle at each move's end
        light = [p.surface for p in drawing.pixels if not p.on]
        self.light = cKDTree(np.array(light)) if light else None

    def move(self, nozzle, speed):
        nozzle = np.asarray(nozzle, dtype=float)
        lo, hi = self.volume
        if not all(a - 1e-6 <= x <= b + 1e-6 for x, a, b in zip(nozzle, lo, hi)):
            raise RenderError("the drawing would move the nozzle to X%s Y%s Z%s, outside the printer's volume"
                              % tuple(num(c, 1) for c in nozzle))
        if self.pos is not None and self.light is not None:
            length = float(np.linalg.norm(nozzle - self.pos))
            for t in np.linspace(0.0, 1.0, max(2, int(length / 0.25) + 2)):
                face = self.pos + (nozzle - self.pos) * t + self.o
                near = self.light.query_ball_point(face, self.s["magnet.reach"])
                if near:
                    raise RenderError("the drawing would pass the magnet within reach of a light cell")
        words = ["G0"] + ["%s%s" % (a, num(c)) for a, c, old in zip("XYZ", nozzle, self.pos if self.pos is not None
                                                                   else (None,) * 3)
                          if old is None or abs(c - old) > 1e-9]
        if len(words) > 1:
            dist = float(np.linalg.norm(nozzle - self.pos)) if self.pos is not None else 0.0
            self.lines.append(" ".join(words) + " F%s" % num(speed * 60.0, 1))
            self.seconds += dist / speed
            self.points.append(nozzle)
        self.pos = nozzle


def _clear(path, drawing, s, a, b, level):
    """Whether the nozzle may go from above `a` to above `b` at height `level` without the
    nozzle or the magnet coming closer to the print than the clearance plus the reach."""
    if drawing.direction != "down" or drawing.height is None:
        return False
    a = np.array([a[0], a[1], level])
    b = np.array([b[0], b[1], level])
    gap = s["magnet.clearance"] + s["magnet.reach"]
    r = s["magnet.diameter"] / 2.0
    for t in np.linspace(0.0, 1.0, max(2, int(np.linalg.norm(b - a) / GRID) + 2)):
        p = a + (b - a) * t
        face = p + path.o
        if drawing.height.max_near(p[:2], NOZZLE_RADIUS) > p[2] - s["magnet.clearance"]:
            return False
        if drawing.height.max_near(face[:2], r) > face[2] - gap + 1e-9:
            return False
    return True


def render_drawing(drawing, settings, standalone=True, design_name="design"):
    """G-code lines (str) of the drawing and its duration, s; `drawing.path` gets the face's path.
    Standalone: hotend off and cooled, homing per `magnet.home`, then the cells; otherwise only
    the part that goes before a print's end G-code (the caller keeps the print's state around it)."""
    s = settings
    volume = settings.volume
    d = picture.view_axes(drawing.direction)[0]
    path = _Path(s, drawing, volume)
    w = path.lines
    reach, clear = s["magnet.reach"], s["magnet.clearance"]
    fast, slow = s["magnet.travel_speed"], s["magnet.approach_speed"]
    summary = drawing.summary()
    w.append("%s DRAW design=%s direction=%s dark=%d drawn=%d unreachable_dark=%d"
             % (MARK, design_name, drawing.direction, summary["dark"], summary["drawn"], summary["dark_unreachable"]))
    # the magnet loses strength for good when hot: the hotend off and cooled first
    w.append("M104 S0")
    w.append("M140 S%s" % num(s["magnet.bed_temp"], 0))
    hot = num(s["magnet.max_hotend_temp"], 0)
    if s.klipper:
        w.append("TEMPERATURE_WAIT SENSOR=extruder MAXIMUM=%s" % hot)
    else:
        w.append("M109 R%s ; wait until the hotend has cooled" % hot)
    w.append("G90")
    # above everything: the highest point of the print, the magnet hanging below the nozzle, reach
    safe = drawing.top + clear + reach + max(0.0, -s["magnet.offset_z"]) + s["magnet.diameter"]
    lo, hi = volume
    if safe > hi[2]:
        raise RenderError("the print is too tall for the magnet to pass above it (Z %s mm)" % num(safe, 1))
    if standalone:
        w.append("G91")
        w.append("G0 Z%s F600 ; clear of the print before homing" % num(clear + reach, 1))
        w.append("G90")
        if s["magnet.home"] == "xy":
            w.append("G28 X Y")
        elif s["magnet.home"] == "xyz":
            w.append("G28")
    w.append("G0 Z%s F600" % num(safe))
    path.pos = None
    for line in s["magnet.on_gcode"].splitlines():
        if line.strip():
            w.append(line.strip())
    by_id = {p.id: p for p in drawing.pixels}
    for cid in drawing.order:
        p = by_id[cid]
        face = p.surface - d * p.standoff
        nozzle = face - path.o
        away = nozzle - d * (reach + clear)
        high = np.array([away[0], away[1], max(safe, away[2])])
        if path.pos is None:
            w.append("G0 X%s Y%s F%s" % (num(high[0]), num(high[1]), num(fast * 60.0, 1)))
            path.pos = high
            path.points.append(high)
        else:
            level = max(path.pos[2], away[2])
            if _clear(path, drawing, s, path.pos, away, level):
                # the next cell is near and nothing stands between: across at the higher of the two
                path.move([path.pos[0], path.pos[1], level], slow)
                path.move([away[0], away[1], level], fast)
            else:
                path.move([path.pos[0], path.pos[1], max(safe, path.pos[2])], slow)
                path.move(high, fast)
        w.append("%s PIXEL cell=%d x=%s y=%s z=%s standoff=%s" % (MARK, cid, num(p.surface[0]), num(p.surface[1]),
                                                                  num(p.surface[2]), num(p.standoff)))
        path.move(away, slow)
        path.move(nozzle, slow)
        w.append("G4 P%d" % s["magnet.dwell_ms"])
        path.seconds += s["magnet.dwell_ms"] / 1000.0
        path.move(away, slow)
    if path.pos is not None:
        path.move([path.pos[0], path.pos[1], safe], slow)
    for line in s["magnet.off_gcode"].splitlines():
        if line.strip():
            w.append(line.strip())
    w.append("%s DRAW_END" % MARK)
    drawing.path = np.array(path.points).reshape(-1, 3) + path.o
    return w, path.seconds


def registration_offset(gcode_path, design, settings):
    """Where the design stands in the printer frame (print = design + offset) from the G-code it was
    printed from (as sliced or as processed)."""
    from .registration import register
    from .scan import scan_file

    scan = scan_file(gcode_path)
    return register(scan, design, tolerance=settings["planning.registration_tolerance"]).offset


def drawing_report(drawing, seconds):
    """What a drawing will do, as the CLI's --report and the plugin's answers give it: the summary's
    counts, the time, the registration offset, each cell's state and reason (design order) and the
    magnet face's path in the design's frame (mm, rendered drawings)."""
    report = drawing.summary()
    if drawing.path is not None:
        report["path"] = np.round(drawing.path - drawing.offset, 3).tolist()
    report.update(seconds=round(seconds, 1), offset=[round(float(c), 4) for c in drawing.offset],
                  unreachable=[{"id": p.id, "why": p.why} for p in drawing.pixels if not p.reachable],
                  dark_cells=[p.id for p in drawing.pixels if p.on],
                  pixels=[[p.id, p.state, p.why] for p in drawing.pixels])
    return report


def _drawing_of(design, darkness, settings, gcode_path, fit):
    """(Drawing, its G-code lines, seconds) of `darkness` onto `design` as printed by `gcode_path`."""
    offset = registration_offset(gcode_path, design, settings)
    drawing = plan_drawing(design, offset, darkness, settings, **fit)
    lines, seconds = render_drawing(drawing, settings, design_name=design.name)
    return drawing, lines, seconds


def preview_file(design, darkness, settings, gcode_path, **fit):
    """The report of a drawing of `darkness` onto `design` as printed by `gcode_path`, nothing
    written (the editor's preview)."""
    drawing, _, seconds = _drawing_of(design, darkness, settings, gcode_path, fit)
    return drawing_report(drawing, seconds)


def draw_file(design, darkness, settings, gcode_path, out_path, append=False, **fit):
    """Plan and write a drawing of `darkness` onto `design` as printed by `gcode_path`; the report
    (dict). `append`: the output is the print's G-code followed by the drawing (after its end
    G-code: the hotend is off by then, the part has not moved on the bed, and the drawing homes X
    and Y again since the end G-code may have turned their motors off). `fit`: plan_drawing's
    scale, rotate, shift, threshold, dither."""
    import shutil

    drawing, lines, seconds = _drawing_of(design, darkness, settings, gcode_path, fit)
    tmp = out_path + ".part"
    try:
        if append:
            was_sealed = mark.sealed(gcode_path)
            shutil.copyfile(gcode_path, tmp)
            with open(tmp, "rb") as f:
                f.seek(max(0, os.path.getsize(tmp) - 2))
                ending = b"" if f.read().endswith(b"\n") else b"\n"
            with open(tmp, "ab") as f:
                f.write(ending + ("\n".join(lines) + "\n").encode("ascii"))
            if was_sealed:  # the engine's print with the engine's drawing: sealed anew, never a file it did not seal
                mark.seal(tmp)
        else:
            with open(tmp, "w", encoding="ascii", newline="\n") as f:
                f.write("\n".join(lines) + "\n")
        os.replace(tmp, out_path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return drawing_report(drawing, seconds)
