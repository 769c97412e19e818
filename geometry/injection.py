"""Where and how much to inject into one cell, for the layers a slicer really printed.

The paper's rule: from the top down, the highest layer whose opening (the cell's cross-section in
that layer) has a largest inscribed circle wider than the needle's outer diameter; give up once
less than `min_fill` of the cell's volume lies below. The point is the circle's centre at the
layer top; the volume is the cell's volume below the layer top.

The opening of a layer is taken at the layer's slicing plane (its middle), which is where Cura
cut the outline it printed. `injection_window` lists every layer below the paper's that would do
as well (the opening still wide enough, enough volume below), for plans with fewer stops.
"""

from dataclasses import dataclass

import numpy as np
from shapely.ops import polylabel

from .meshes import section_polygons

#: Tolerance of the inscribed-circle search, mm.
CIRCLE_TOLERANCE = 0.01


@dataclass(frozen=True)
class Injection:
    layer: int          # index into the `layers` sequence given to `find_injection`
    x: float            # mm, print frame
    y: float
    z: float            # layer top, mm
    volume: float       # µl (= mm³) below the layer top
    opening: float      # diameter of the largest inscribed circle, mm
    fill: float         # volume / cell volume


@dataclass(frozen=True)
class NotInjectable:
    reason: str


def printed_layers(z0, z1, layer_height):
    """(n, 2) float: (top, thickness) mm of the layers a slicer prints from `z0` up past `z1`."""
    tops = z0 + np.arange(1, int((z1 - z0) / layer_height) + 2) * layer_height
    return np.column_stack([tops, np.full(len(tops), layer_height)])


def injectable(cell, layers, needle_od, min_fill=0.8):
    """True if `find_injection` finds a layer for `cell`, else the reason (str) it does not."""
    found = find_injection(cell, layers, needle_od, min_fill)
    return True if isinstance(found, Injection) else found.reason


def find_injection(cell, layers, needle_od, min_fill=0.8):
    """Plan one cell.

    Parameters
    ----------
    cell : manifold3d.Manifold
      The cell cavity in the print frame, mm.
    layers : (n, 2) float
      Layer tops and thicknesses in mm, in print order (ascending tops).
    needle_od : float
      Needle outer diameter, mm.
    min_fill : float
      Least share of the cell's volume that must lie below the opening.

    Returns
    -------
    Injection or NotInjectable
    """
    total = cell.volume()
    if total <= 0:
        return NotInjectable("the cell has no volume")
    bbox = cell.bounding_box()
    zmin, zmax = bbox[2], bbox[5]
    layers = np.asarray(layers, dtype=np.float64).reshape(-1, 2)
    mids = layers[:, 0] - layers[:, 1] / 2.0
    candidates = np.nonzero((mids > zmin) & (mids < zmax))[0]
    if len(candidates) == 0:
        return NotInjectable("no printed layer cuts the cell (%.2f..%.2f mm)" % (zmin, zmax))
    order = candidates[np.argsort(-layers[candidates, 0], kind="stable")]
    threshold = min_fill * total

    def below(k):
        """The cell's volume below the top of the k-th layer of `order`."""
        top = float(layers[order[k], 0])
        return cell.trim_by_plane([0.0, 0.0, -1.0], -top).volume() if top < zmax else total

    # Top down to the first opening wider than the needle. The volume below only shrinks going
    # down, so it is taken where an opening is wide enough (and every CHECK_EVERY layers, to stop
    # early) instead of at every layer; and a section whose area could not hold the needle's
    # circle (diameter <= 2 sqrt(A / pi)) is not searched for one. Same plan as looking at each.
    skipped = []  # (k, slicing height) of sections only bounded, searched if the reason needs them
    for k, i in enumerate(order):
        top, thick = float(layers[i, 0]), float(layers[i, 1])
        if k and k % CHECK_EVERY == 0 and below(k) < threshold:
            return _not_injectable(cell, order, k, below, threshold, skipped, needle_od, min_fill)
        mid = top - thick / 2.0
        if 2.0 * np.sqrt(max(cell.slice(mid).area(), 0.0) / np.pi) <= needle_od:
            skipped.append((k, mid))
            continue
        centre, diameter = _inscribed(section_polygons(cell, mid))
        if diameter > needle_od:
            volume = below(k)
            if volume < threshold:
                return _not_injectable(cell, order, k, below, threshold, skipped, needle_od, min_fill)
            return Injection(layer=int(i), x=centre[0], y=centre[1], z=top, volume=volume, opening=diameter,
                             fill=volume / total)
        skipped.append((k, mid, diameter))
    return _not_injectable(cell, order, len(order), below, threshold, skipped, needle_od, min_fill)


#: How many layers the search goes down between looks at the volume below.
CHECK_EVERY = 8


def injection_window(cell, layers, needle_od, min_fill=0.8, highest=None):
    """Every layer `cell` can be injected after, from the paper's (highest) down: [Injection], the
    contiguous run of layers below the paper's whose opening stays wider than the needle while at
    least `min_fill` of the volume lies below. NotInjectable when the paper's rule finds none.

    `highest`: `find_injection`'s answer for these arguments, if the caller has it.
    """
    found = highest if highest is not None else find_injection(cell, layers, needle_od, min_fill)
    if not isinstance(found, Injection):
        return found
    layers = np.asarray(layers, dtype=np.float64).reshape(-1, 2)
    total = cell.volume()
    threshold = min_fill * total
    window = [found]
    bottom = cell.bounding_box()[2]
    i = found.layer - 1  # layers are in print order: the next one down
    while i >= 0:
        top, thick = float(layers[i, 0]), float(layers[i, 1])
        mid = top - thick / 2.0
        if mid <= bottom or 2.0 * np.sqrt(max(cell.slice(mid).area(), 0.0) / np.pi) <= needle_od:
            break
        centre, diameter = _inscribed(section_polygons(cell, mid))
        if diameter <= needle_od:
            break
        volume = cell.trim_by_plane([0.0, 0.0, -1.0], -top).volume()
        if volume < threshold:
            break
        window.append(Injection(layer=i, x=centre[0], y=centre[1], z=top, volume=volume, opening=diameter,
                                fill=volume / total))
        i -= 1
    return window


def _not_injectable(cell, order, stop, below, threshold, seen, needle_od, min_fill):
    """The reason for a cell whose search ended at the `stop`-th layer of `order` without a wide
    enough opening while `threshold` of its volume lay below: the widest opening over the layers
    that still have it below (the first layer without it found by bisection)."""
    lo, hi = 0, stop  # the search ended at `stop`: the layers from there down lack the volume (or end)
    while lo < hi:
        mid = (lo + hi) // 2
        if below(mid) >= threshold:
            lo = mid + 1
        else:
            hi = mid
    widest = 0.0
    for entry in seen:
        if entry[0] < lo:
            widest = max(widest, entry[2] if len(entry) > 2 else _inscribed(section_polygons(cell, entry[1]))[1])
    return NotInjectable("no opening is wider than the needle (%.2f mm) while %d %% of the cell lies below; "
                         "the widest is %.2f mm" % (needle_od, round(min_fill * 100), widest))


def _inscribed(area):
    """Centre (x, y) and diameter of the largest circle inside the shapely `area`."""
    if area.is_empty:
        return (0.0, 0.0), 0.0
    best = ((0.0, 0.0), 0.0)
    for poly in getattr(area, "geoms", [area]):
        if poly.is_empty or poly.area <= 0:
            continue
        centre, radius = inscribed_circle(poly, CIRCLE_TOLERANCE)
        if 2.0 * radius > best[1]:
            best = (centre, 2.0 * radius)
    return best


def inscribed_circle(poly, tolerance):
    """Centre (x, y) and radius (mm) of the largest circle inside the shapely Polygon `poly`,
    within `tolerance` (mm).

    shapely.ops.polylabel is GEOS' maximum inscribed circle from shapely 2.1 on and its own
    search before; shapely.maximum_inscribed_circle only exists from 2.1, which needs Python 3.10
    (OctoPi 1.0 has 3.9)."""
    centre = polylabel(poly, tolerance)
    return (centre.x, centre.y), poly.boundary.distance(centre)
