"""The printer draws a picture: a magnet on the print head visits every cell that turns dark.

Planning (`plan_drawing`, here) and writing (`render_drawing`, the magnet's part `parts.magnet`)
are apart, as for injections; the print's extent and the cells' surface points come from
`geometry.reach`. The part is
still on the bed where it was printed (the registration of its G-code gives where); the magnet's
face is at `magnet.offset_*` from the nozzle tip and faces `magnet.direction`. A dark cell is
drawn by bringing the face to `working_distance` from the cell's outer surface along the
direction, holding it there and leaving the same way; between cells the face stays farther than
`reach` from every cell, and the nozzle and the magnet clear the print (its height field, and for
a side magnet its extent along the direction) by `clearance`.

Units: mm, mm/s, ms; positions in printer coordinates.
"""

from dataclasses import dataclass

import numpy as np

from geometry import picture
from geometry.atomic import replacing
from geometry.picture import PictureError  # noqa: F401 (this module's API)
from geometry.reach import cell_axes, extent_field, surface_points
from geometry.schema import N_, Field, coerce_rows

from . import mark
from .parts.magnet import NOZZLE_RADIUS, render_drawing  # noqa: F401 (render_drawing: this module's API)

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


class DrawError(ValueError):
    """A drawing cannot be planned with these settings."""


def check_fit(values, error=ValueError):
    """plan_drawing's keyword arguments from `values` (FIT's keys; a missing one takes its default),
    each checked by its row; `error` for a bad one."""
    got = coerce_rows(FIT, values, error)
    return {"threshold": got["threshold"], "dither": got["dither"], "scale": got["scale"], "rotate": got["rotate"],
            "shift": (got["shift_u"], got["shift_v"])}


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
    height: object = None        # reach.Field2D of the print's height
    path: np.ndarray = None      # (n, 3) the magnet face's positions, printer frame, as rendered
    uv: np.ndarray = None        # (n, 2) each cell's place in the picture's plane, mm (design.cells order)
    box: tuple = None            # (u0, v0, u1, v1) the picture's box over the reachable cells, mm

    def summary(self):
        on = [p for p in self.pixels if p.on]
        return {"cells": len(self.pixels), "facing": sum(1 for p in self.pixels if p.why != "faces away"),
                "reachable": sum(1 for p in self.pixels if p.reachable), "dark": len(on),
                "drawn": len(self.order), "dark_unreachable": sum(1 for p in on if not p.reachable)}


def _blocked(surface, d, s, height, along, direction):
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
    for p in (nozzle, approach):
        if not s.contains(p):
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
        w, off = ("faces away", 0.0) if not faces[i] else _blocked(surface, d, s, height, along, direction)
        why.append(w)
        standoff.append(off)
    ok = np.array([w == "" for w in why])
    if not ok.any():
        raise DrawError("the magnet (facing %s) reaches none of the %d cells" % (direction, len(surfaces)))
    uv = picture.plane_coords(surfaces, direction)
    radius = 0.5 * picture.pitch(uv[ok]) if ok.sum() > 1 else s["magnet.diameter"]
    lo, hi = uv[ok].min(axis=0) - radius, uv[ok].max(axis=0) + radius
    box = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
    dark = np.zeros(len(surfaces))
    dark[ok] = picture.sample(darkness, uv[ok], radius, scale=scale, rotate=rotate, offset=shift, box=box)
    on = np.zeros(len(surfaces), dtype=bool)
    on[ok] = picture.pixels(dark[ok], uv[ok], threshold=threshold, dither=dither)
    pixels = [Pixel(int(c["id"]), surfaces[i], bool(on[i]), bool(ok[i]), why[i], standoff[i])
              for i, c in enumerate(design.cells)]
    order = _order([p for p in pixels if p.on], surfaces, u, v)
    top = float(tri[..., 2].max())
    return Drawing(pixels, order, direction, offset, top, height, uv=uv, box=box)


def picture_over_cells(drawing, darkness, size=96, scale=1.0, rotate=0.0, shift=(0.0, 0.0), **_):
    """The picture as it lies over the drawing's box of cells (fit as the cells sample it): an
    (h, w) uint8 darkness image, its longer side `size` pixels, top row at the box's highest v."""
    u0, v0, u1, v1 = drawing.box
    ratio = (v1 - v0) / max(u1 - u0, 1e-9)
    w, h = (size, max(1, int(round(size * ratio)))) if ratio <= 1 else (max(1, int(round(size / ratio))), size)
    u = u0 + (np.arange(w) + 0.5) * (u1 - u0) / w
    v = v1 - (np.arange(h) + 0.5) * (v1 - v0) / h
    grid = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
    values = picture.sample(darkness, grid, 1e-6, scale=scale, rotate=rotate, offset=shift, box=drawing.box)
    return np.clip(np.round(values * 255.0), 0, 255).astype(np.uint8).reshape(h, w)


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
    import base64

    drawing, _, seconds = _drawing_of(design, darkness, settings, gcode_path, fit)
    report = drawing_report(drawing, seconds)
    # the two thumbnails beside the cells: the picture where it lies, the cells where they are
    image = picture_over_cells(drawing, darkness, **fit)
    report["picture"] = {"width": int(image.shape[1]), "height": int(image.shape[0]),
                         "data": base64.b64encode(image.tobytes()).decode("ascii")}
    report["box"] = [round(c, 3) for c in drawing.box]
    report["uv"] = np.round(drawing.uv, 3).tolist()
    return report


def draw_file(design, darkness, settings, gcode_path, out_path, append=False, **fit):
    """Plan and write a drawing of `darkness` onto `design` as printed by `gcode_path`; the report
    (dict). `append`: the output is the print's G-code followed by the drawing (after its end
    G-code: the hotend is off by then, the part has not moved on the bed, and the drawing homes X
    and Y again since the end G-code may have turned their motors off). `fit`: plan_drawing's
    scale, rotate, shift, threshold, dither."""
    import shutil

    drawing, lines, seconds = _drawing_of(design, darkness, settings, gcode_path, fit)
    text = ("\n".join(lines) + "\n").encode("ascii")
    with replacing(out_path, binary=True) as out:
        if append:
            with open(gcode_path, "rb") as src:
                head = src.read(mark.HEAD)
                src.seek(0)
                shutil.copyfileobj(src, out)
            out.seek(max(0, out.tell() - 1))
            if out.read(1) != b"\n":
                out.write(b"\n")
            out.write(text)
            where = mark.span(head)
            if where is not None and mark.sealed(gcode_path):
                # the engine's print with the engine's drawing: sealed anew, never a file it did not seal
                mark.reseal(out, where)
        else:
            out.write(text)
    return drawing_report(drawing, seconds)
