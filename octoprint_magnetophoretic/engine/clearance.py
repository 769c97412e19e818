"""Where the tool head may go during an injection block without touching the print.

A conservative height field over the bed: everything inside the printed footprint (plus a margin)
stands as high as the printed top; the dump tray's cavity stands only as high as the tray. Every
move the renderer writes is checked against it, for the nozzle and for the needle tip.
"""

from dataclasses import dataclass

import numpy as np

#: Extra width around the printed footprint that counts as printed, mm.
MARGIN = 3.0
#: Segment sampling step of the checks, mm.
STEP = 1.0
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
        passes below the print."""
        start = np.asarray(start, dtype=float)
        end = np.asarray(end, dtype=float)
        n = max(1, int(np.ceil(np.linalg.norm(end[:2] - start[:2]) / STEP)))
        for t in np.linspace(0.0, 1.0, n + 1):
            x, y, z = start + (end - start) * t
            h = self.height(x, y)
            if z < h - EPS:
                raise ClearanceError("%s: the %s would pass %.2f mm below the print at X%.1f Y%.1f (print top "
                                     "%.2f mm there)" % (label, what, h - z, x, y, h))


def _inside(box, x, y, margin):
    return box[0] - margin <= x <= box[2] + margin and box[1] - margin <= y <= box[3] + margin
