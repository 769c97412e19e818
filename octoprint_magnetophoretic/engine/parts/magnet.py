"""The magnet on the print head: the drawing's G-code, written through a `MagnetWriter` whose
checks are the magnet's (the nozzle inside the printer's volume, the face never within reach of
a light cell), as a block's are the needle's.

A dark cell is drawn by bringing the face to its standoff from the cell's outer surface along the
magnet's direction, holding it there and leaving the same way; between cells the face stays
farther than `magnet.reach` from every light cell and the head clears the print.

Units: mm, mm/s, ms; positions in printer coordinates.
"""

import numpy as np

from geometry import picture
from geometry.reach import GRID

from ..writer import RenderError, Writer, num

#: The part of the head around the nozzle tip that must clear the print, mm.
NOZZLE_RADIUS = 1.0
#: Samples along a move for the light-cell check, mm apart.
CHECK_STEP = 0.25


class MagnetWriter(Writer):
    """The drawing's writer: every move is checked for the nozzle inside `settings.volume` and the
    magnet's face (nozzle + `face_offset`) farther than `magnet.reach` from each light cell's
    surface point ((k, 3), printer frame); `path` keeps the nozzle at each move's end."""

    def __init__(self, settings, light):
        super().__init__(settings, marks=True, label="drawing")
        from scipy.spatial import cKDTree

        self.face_offset = np.array([settings["magnet.offset_x"], settings["magnet.offset_y"],
                                     settings["magnet.offset_z"]])
        self.light = cKDTree(np.asarray(light, dtype=float)) if len(light) else None
        self.path = []

    @property
    def at(self):
        """The nozzle ((3,), mm) or None while an axis is unknown."""
        return None if None in (self.x, self.y, self.z) else np.array([self.x, self.y, self.z], dtype=float)

    def check(self, start, end, why):
        if not self.s.contains(end):
            raise RenderError("the drawing would move the nozzle to X%s Y%s Z%s, outside the printer's volume"
                              % tuple("?" if c is None else num(c, 1) for c in end))
        if None in start or None in end or self.light is None:
            return
        a, b = np.array(start, dtype=float), np.array(end, dtype=float)
        for t in np.linspace(0.0, 1.0, max(2, int(float(np.linalg.norm(b - a)) / CHECK_STEP) + 2)):
            if self.light.query_ball_point(a + (b - a) * t + self.face_offset, self.s["magnet.reach"]):
                raise RenderError("the drawing would pass the magnet within reach of a light cell")

    def move(self, x=None, y=None, z=None, speed=None, why="travel"):
        count = len(self.lines)
        super().move(x, y, z, speed, why)
        if len(self.lines) > count and self.at is not None:
            self.path.append(self.at)

    def to(self, point, speed, why="travel"):
        self.move(*(float(c) for c in point), speed=speed, why=why)


def _clear(w, drawing, s, a, b, level):
    """Whether the nozzle may go from above `a` to above `b` at height `level` without the nozzle or
    the magnet coming closer to the print than the clearance plus the reach (a downward magnet)."""
    if drawing.direction != "down" or drawing.height is None:
        return False
    a = np.array([a[0], a[1], level])
    b = np.array([b[0], b[1], level])
    gap = s["magnet.clearance"] + s["magnet.reach"]
    r = s["magnet.diameter"] / 2.0
    for t in np.linspace(0.0, 1.0, max(2, int(np.linalg.norm(b - a) / GRID) + 2)):
        p = a + (b - a) * t
        face = p + w.face_offset
        if drawing.height.max_near(p[:2], NOZZLE_RADIUS) > p[2] - s["magnet.clearance"]:
            return False
        if drawing.height.max_near(face[:2], r) > face[2] - gap + 1e-9:
            return False
    return True


def _start(w, s, drawing, standalone, design_name):
    """The lines before the first cell: the hotend off and cooled (a hot magnet loses its strength
    for good), homing when standalone, the head at the safe height (above the print, the magnet
    hanging below the nozzle, its reach and the clearance), the magnet's on G-code. Returns the
    safe height."""
    reach, clear = s["magnet.reach"], s["magnet.clearance"]
    summary = drawing.summary()
    w.mark("DRAW design=%s direction=%s dark=%d drawn=%d unreachable_dark=%d"
           % (design_name, drawing.direction, summary["dark"], summary["drawn"], summary["dark_unreachable"]))
    w.emit("M104 S0")
    w.emit("M140 S%s" % num(s["magnet.bed_temp"], 0))
    hot = num(s["magnet.max_hotend_temp"], 0)
    if s.klipper:
        w.emit("TEMPERATURE_WAIT SENSOR=extruder MAXIMUM=%s" % hot)
    else:
        w.emit("M109 R%s ; wait until the hotend has cooled" % hot)
    w.emit("G90")
    safe = drawing.top + clear + reach + max(0.0, -s["magnet.offset_z"]) + s["magnet.diameter"]
    if safe > s.volume[1][2]:
        raise RenderError("the print is too tall for the magnet to pass above it (Z %s mm)" % num(safe, 1))
    if standalone:
        w.emit("G91")
        w.emit("G0 Z%s F600 ; clear of the print before homing" % num(clear + reach, 1))
        w.emit("G90")
        if s["magnet.home"] == "xy":
            w.emit("G28 X Y")
        elif s["magnet.home"] == "xyz":
            w.emit("G28")
    w.move(z=safe, speed=10.0, why="up to the safe height")
    w.path.clear()  # the path starts over the first cell
    for line in s["magnet.on_gcode"].splitlines():
        if line.strip():
            w.emit(line.strip())
    return safe


def _visit(w, s, drawing, pixel, safe):
    """One dark cell: across to above it (at the higher of the two cells' approach heights where
    nothing stands between, else over the safe height), down to its standoff, the dwell, back up."""
    d = picture.view_axes(drawing.direction)[0]
    reach, clear = s["magnet.reach"], s["magnet.clearance"]
    fast, slow = s["magnet.travel_speed"], s["magnet.approach_speed"]
    nozzle = pixel.surface - d * pixel.standoff - w.face_offset
    away = nozzle - d * (reach + clear)
    high = np.array([away[0], away[1], max(safe, away[2])])
    here = w.at
    if w.x is None:
        w.move(x=float(high[0]), y=float(high[1]), speed=fast, why="to the first cell")
    elif _clear(w, drawing, s, here, away, max(here[2], away[2])):
        level = max(here[2], away[2])
        w.to([here[0], here[1], level], slow, "across to the next cell")
        w.to([away[0], away[1], level], fast, "across to the next cell")
    else:
        w.to([here[0], here[1], max(safe, here[2])], slow, "up to the safe height")
        w.to(high, fast, "to the next cell")
    w.mark("PIXEL cell=%d x=%s y=%s z=%s standoff=%s" % (pixel.id, num(pixel.surface[0]), num(pixel.surface[1]),
                                                        num(pixel.surface[2]), num(pixel.standoff)))
    w.to(away, slow, "towards the cell")
    w.to(nozzle, slow, "to the cell")
    w.dwell(s["magnet.dwell_ms"])
    w.to(away, slow, "away from the cell")


def render_drawing(drawing, settings, standalone=True, design_name="design"):
    """G-code lines (str) of the drawing and its duration, s; `drawing.path` gets the face's path.
    Standalone: hotend off and cooled, homing per `magnet.home`, then the cells; otherwise only
    the part that goes before a print's end G-code (the caller keeps the print's state around it)."""
    s = settings
    w = MagnetWriter(s, [p.surface for p in drawing.pixels if not p.on])
    safe = _start(w, s, drawing, standalone, design_name)
    by_id = {p.id: p for p in drawing.pixels}
    for cid in drawing.order:
        _visit(w, s, drawing, by_id[cid], safe)
    if w.x is not None:
        w.move(z=float(safe), speed=s["magnet.approach_speed"], why="up to the safe height")
    for line in s["magnet.off_gcode"].splitlines():
        if line.strip():
            w.emit(line.strip())
    w.mark("DRAW_END")
    drawing.path = np.array(w.path).reshape(-1, 3) + w.face_offset
    return w.lines, w.seconds
