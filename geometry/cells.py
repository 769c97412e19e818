"""Cell cross-sections and the paper's bounds on cell geometry.

Sizes, mm: a circle's diameter, a square's side, a regular hexagon's width across corners, an own
outline's (`Outline`) smallest enclosing circle's diameter. The *opening* of a cell is the diameter
of the largest circle inside its cross-section.
"""

import math
from dataclasses import dataclass, field

import numpy as np
import shapely

from . import needle

SHAPES = ("circle", "square", "hexagon")

#: Largest opening that the printer closes reliably (7 mm overhang), mm.
MAX_OPENING = 6.5
#: Smallest opening the paper prints, mm (must also exceed the needle).
MIN_OPENING = 2.5
SCREEN_RANGE = (0.6, 1.0)
MAX_DEPTH = 5.0
MIN_WALL = 0.4


class CellBoundsError(ValueError):
    """Cell parameters outside what the paper found printable."""


#: Most corners an own outline may have (after its curves are flattened).
MAX_OUTLINE_POINTS = 2000


@dataclass(frozen=True)
class Outline:
    """An own cell cross-section (a houndstooth, a star): a simple polygon of unit size, its
    smallest enclosing circle of diameter 1 centred on the origin, counter-clockwise. It stands in
    for a shape's name wherever one is taken; `size` then is that circle's diameter in mm."""
    points: tuple                      # ((x, y), ...), unit size
    opening_per_size: float = field(default=0.0, compare=False)  # inscribed diameter at size 1

    @classmethod
    def from_points(cls, points, name="the outline"):
        """The Outline of (k, 2) points (any scale and place, either winding), or CellBoundsError
        saying why they are no cell outline (too few or too many corners, crossing itself, no area)."""
        from shapely.geometry.polygon import orient
        from shapely.validation import explain_validity

        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
            raise CellBoundsError("%s must be a list of finite (x, y) points" % name)
        if len(pts) > 1 and np.allclose(pts[0], pts[-1]):
            pts = pts[:-1]
        if not 3 <= len(pts) <= MAX_OUTLINE_POINTS:
            raise CellBoundsError("%s has %d corners: an outline takes 3 to %d" % (name, len(pts), MAX_OUTLINE_POINTS))
        poly = shapely.Polygon(pts)
        if not poly.is_valid:
            raise CellBoundsError("%s is not a simple outline (%s): draw it without crossing itself"
                                  % (name, explain_validity(poly)))
        if poly.area <= 0:
            raise CellBoundsError("%s encloses no area" % name)
        circle = shapely.minimum_bounding_circle(poly)
        centre = np.asarray(circle.centroid.coords[0])
        radius = shapely.minimum_bounding_radius(poly)
        unit = orient(shapely.Polygon((pts - centre) / (2.0 * radius)), 1.0)
        coords = tuple((round(float(x), 6), round(float(y), 6)) for x, y in np.asarray(unit.exterior.coords)[:-1])
        from .injection import inscribed_circle

        return cls(coords, 2.0 * inscribed_circle(shapely.Polygon(coords), 0.002)[1])

    def corners(self, size=1.0, angle=0.0):
        """(k, 2) corners at `size` mm, turned by `angle` (radians) about the centre."""
        c, s = math.cos(angle), math.sin(angle)
        return np.asarray(self.points) * float(size) @ np.array([[c, s], [-s, c]])

    def polygon(self, size, centre=(0.0, 0.0), angle=0.0):
        """shapely Polygon at `size` mm, centred at `centre`, rotated by `angle` (radians)."""
        return shapely.Polygon(self.corners(size, angle) + np.asarray(centre, dtype=np.float64))

    def turned(self, angle):
        """The same outline turned by `angle` (radians) about its centre."""
        return Outline(tuple((round(float(x), 6), round(float(y), 6)) for x, y in self.corners(angle=angle)),
                       self.opening_per_size)

    def __str__(self):
        return "custom outline"


def opening(shape, size):
    """Inscribed diameter (mm) of a cell cross-section of `shape` and `size` (mm)."""
    if isinstance(shape, Outline):
        return shape.opening_per_size * float(size)
    if shape == "circle" or shape == "square":
        return float(size)
    if shape == "hexagon":
        return float(size) * math.sqrt(3.0) / 2.0
    raise CellBoundsError("cell shape must be one of %s, not %r" % (", ".join(SHAPES), shape))


def outline(shape, size, centre=(0.0, 0.0), angle=0.0, segments=48):
    """shapely Polygon of the cross-section, centred at `centre`, rotated by `angle` (radians)."""
    if isinstance(shape, Outline):
        return shape.polygon(size, centre, angle)
    cx, cy = centre
    if shape == "circle":
        r = size / 2.0
        pts = [(cx + r * math.cos(2 * math.pi * i / segments + angle),
                cy + r * math.sin(2 * math.pi * i / segments + angle)) for i in range(segments)]
    elif shape == "square":
        h = size / 2.0 * math.sqrt(2.0)
        pts = [(cx + h * math.cos(math.pi / 4 + i * math.pi / 2 + angle),
                cy + h * math.sin(math.pi / 4 + i * math.pi / 2 + angle)) for i in range(4)]
    elif shape == "hexagon":
        r = size / 2.0
        pts = [(cx + r * math.cos(math.pi / 2 + i * math.pi / 3 + angle),
                cy + r * math.sin(math.pi / 2 + i * math.pi / 3 + angle)) for i in range(6)]
    else:
        raise CellBoundsError("cell shape must be one of %s, not %r" % (", ".join(SHAPES), shape))
    return shapely.Polygon(pts)


def check_bounds(shape, size, depth, screen, gap, needle_gauge=14):
    """Raise CellBoundsError with the limit and the fix when a parameter is out of bounds."""
    d = opening(shape, size)
    od = needle.outer_diameter(needle_gauge)
    if d <= od:
        raise CellBoundsError("a %s of %.2f mm has an opening of %.2f mm, not wider than the %d Ga needle "
                              "(%.2f mm): make the cells larger" % (shape, size, d, needle_gauge, od))
    if d < MIN_OPENING:
        raise CellBoundsError("a %s of %.2f mm has an opening of %.2f mm, below the %.1f mm the paper prints"
                              % (shape, size, d, MIN_OPENING))
    if d > MAX_OPENING:
        raise CellBoundsError("a %s of %.2f mm has an opening of %.2f mm, wider than %.1f mm cannot be closed "
                              "reliably: make the cells smaller" % (shape, size, d, MAX_OPENING))
    if not SCREEN_RANGE[0] <= screen <= SCREEN_RANGE[1]:
        raise CellBoundsError("screen %.2f mm is outside %.1f..%.1f mm (2-3 layers seal and stay clear)"
                              % (screen, SCREEN_RANGE[0], SCREEN_RANGE[1]))
    if not 0 < depth <= MAX_DEPTH:
        raise CellBoundsError("cell depth %.2f mm is outside 0..%.1f mm (the powder must cross the cell)"
                              % (depth, MAX_DEPTH))
    if gap < MIN_WALL:
        raise CellBoundsError("gap %.2f mm between cells is below the %.1f mm minimum wall" % (gap, MIN_WALL))
