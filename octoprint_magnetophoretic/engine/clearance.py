"""Where the tool head may go during an injection block without touching the print.

A conservative height field over the bed: everything inside the printed footprint (plus a margin)
stands as high as the printed top; the dump tray's cavity stands only as high as the tray. Every
move the renderer writes is checked against it, for the nozzle and for the needle tip.
"""

from dataclasses import dataclass

#: Extra width around the printed footprint that counts as printed, mm.
MARGIN = 3.0
#: Rounding slack of the checks, mm.
EPS = 1e-6


class ClearanceError(ValueError):
    """A move would touch the print; the message names the move and the setting to change."""


@dataclass
class Obstacles:
    footprint: tuple          # (minx, miny, maxx, maxy) of everything printed, mm
    top: float                # printed top at this point of the print, mm
    tray: tuple = None        # (minx, miny, maxx, maxy) of the dump tray's cavity, or None
    tray_top: float = None    # printed top of the tray walls, mm

    def height(self, x, y):
        """Highest printed point under (x, y), conservatively; 0.0 (the bed) outside the print."""
        if self.tray is not None and _inside(self.tray, x, y, 0.0):
            return self.tray_top
        if _inside(self.footprint, x, y, MARGIN):
            return self.top
        return 0.0

    def check(self, label, start, end, what):
        """Raise ClearanceError if the straight move of point `what` from `start` to `end` (x, y, z)
        passes below the print.

        Exact for the piecewise-constant field: for each region the segment crosses, its lowest
        point inside the region (Z is linear along the segment) is compared with the region's height.
        """
        (x0, y0, z0), (x1, y1, z1) = start, end
        fp = (self.footprint[0] - MARGIN, self.footprint[1] - MARGIN,
              self.footprint[2] + MARGIN, self.footprint[3] + MARGIN)
        spans = []
        inner = _clip(self.tray, x0, y0, x1, y1) if self.tray is not None else None
        if inner is not None:
            spans.append((inner, self.tray_top))
        outer = _clip(fp, x0, y0, x1, y1)
        if outer is not None:
            spans += [(piece, self.top) for piece in _minus(outer, inner)]
        for (a, b), h in spans:
            for t in (a, b):
                z = z0 + (z1 - z0) * t
                if z < h - EPS:
                    x, y = x0 + (x1 - x0) * t, y0 + (y1 - y0) * t
                    raise ClearanceError("%s: the %s would pass %.2f mm below the print at X%.1f Y%.1f (print top "
                                         "%.2f mm there)" % (label, what, h - z, x, y, h))


def _minus(span, hole):
    """The parts of interval `span` outside interval `hole`."""
    if hole is None:
        return [span]
    a, b = span
    c, d = hole
    parts = []
    if c > a:
        parts.append((a, min(b, c)))
    if d < b:
        parts.append((max(a, d), b))
    return [p for p in parts if p[0] <= p[1]]


def _clip(box, x0, y0, x1, y1):
    """Parameter interval (t0, t1) of the segment inside `box` (Liang-Barsky), or None."""
    t0, t1 = 0.0, 1.0
    dx, dy = x1 - x0, y1 - y0
    for p, q in ((-dx, x0 - box[0]), (dx, box[2] - x0), (-dy, y0 - box[1]), (dy, box[3] - y0)):
        if abs(p) < 1e-12:
            if q < 0:
                return None
            continue
        r = q / p
        if p < 0:
            t0 = max(t0, r)
        else:
            t1 = min(t1, r)
        if t0 > t1:
            return None
    return (t0, t1)


def _inside(box, x, y, margin):
    return box[0] - margin <= x <= box[2] + margin and box[1] - margin <= y <= box[3] + margin
