"""Which cells the erasing magnet reaches from inside the body.

The paper erases from the back: a magnet on a stick, put into the hollow through the access
opening, passes behind each cell; "when the space at the back of any cell is smaller than the size
of a magnet ... the cells cannot be erased from the inside". Here the hollow (the model M shrunk by
the inner screen) is sampled on a lattice with M's exact signed distance; the magnet's centre may
be where the hollow has room for it (its radius from the hollow's surface) or inside the opening.
A cell is erasable when such a place within `reach` of its back (the hollow's side of its inner
screen) is reached: for a flexible stick, through free space connected to the opening; for a
straight one, along a straight line from below the opening, no longer than the stick, with room
for the magnet all along it (the magnet leads the stick in).
"""

from dataclasses import dataclass

import numpy as np

#: Why a cell cannot be erased, as the report and the editor say it.
NO_OPENING = "no access opening"
NARROW_OPENING = "the access opening is narrower than the magnet"
NO_ROOM = "no room for the magnet behind it"
NOT_CONNECTED = "not connected to the access opening"
OUT_OF_LINE = "out of the straight stick's line"
TOO_FAR = "beyond the stick's length"
#: Places tried per cell and entry points across the opening (the straight stick).
CANDIDATES = 12
ENTRIES = 13


@dataclass
class Eraser:
    magnet: float = 3.0          # magnet diameter, mm
    stick: str = "straight"      # "straight" or "flexible"
    length: float = 150.0        # stick length, mm: from the body's underside to the magnet
    stick_diameter: float = 3.0  # mm; the magnet leads it, so only a thicker stick needs more room
    reach: float = 1.0           # the magnet's surface must come this close to a cell's back, mm


def erasability(mesh, feet, axes, screen, opening, eraser=Eraser(), spacing=None, surface=None):
    """Why each cell cannot be erased, or None where it can.

    mesh : the model M (trimesh.Trimesh, closed), mm, in the frame of the cells
    feet, axes : (n, 3) each: where each cell's inner end lies on M and its outward unit axis
    screen : the inner screen's thickness, mm
    opening : {"centre": (x, y), "radius": r, "z": (bottom, top)}: the vertical access opening
      through the base (a cylinder), mm, or None
    surface : the SignedDistance of `mesh`, if the caller has one
    spacing : the lattice's spacing, mm (default: a quarter of the magnet, within 0.5-1 mm:
      a passage the magnet just fits through, 0.8 mm to spare, stays open)

    Returns a list of n reasons (None: erasable), one of this module's NO_..., NOT_..., ... texts.
    """
    from scipy import ndimage
    from scipy.spatial import cKDTree

    from .sdf import SignedDistance
    from .shell import Nodes, deeper_than

    feet = np.asarray(feet, dtype=np.float64).reshape(-1, 3)
    axes = np.asarray(axes, dtype=np.float64).reshape(-1, 3)
    n = len(feet)
    if opening is None:
        return [NO_OPENING] * n
    r = eraser.magnet / 2.0
    if opening["radius"] < r:
        return [NARROW_OPENING] * n
    h = float(spacing or np.clip(eraser.magnet / 4.0, 0.5, 1.0))
    lo = np.asarray(mesh.bounds[0], dtype=np.float64) - 2.0 * h
    lo[2] = min(lo[2], float(opening["z"][0]) - h)  # the lattice's lowest layer lies below the opening
    centre = np.asarray(opening["centre"], dtype=np.float64)
    lo[:2] = centre - h * np.ceil((centre - lo[:2]) / h)  # a lattice column on the opening's axis
    counts = np.ceil((np.asarray(mesh.bounds[1]) + 2.0 * h - lo) / h).astype(int) + 1
    axes_pts = [lo[k] + h * np.arange(counts[k]) for k in range(3)]
    pts = Nodes(axes_pts)
    clear = max(r, eraser.stick_diameter / 2.0)
    roomy = deeper_than(surface or SignedDistance(mesh), axes_pts, screen + clear)
    radius = float(opening["radius"])
    # in the opening the magnet is free up to a radius above its top (which lies in the hollow)
    across = np.hypot(axes_pts[0][:, None] - centre[0], axes_pts[1][None, :] - centre[1])
    column = (across <= radius - clear)[:, :, None] & (axes_pts[2] <= float(opening["z"][1]) + clear)[None, None, :]
    free = roomy | column  # where the magnet (and the stick behind it) fits
    backs = feet - axes * screen
    ids = np.flatnonzero(free.ravel())
    tree = cKDTree(pts[ids])
    near = tree.query_ball_point(backs, r + eraser.reach + 0.5 * h)  # (to within the lattice)
    labels, _ = ndimage.label(free)
    entry = np.unique(labels[:, :, 0][column[:, :, 0]])  # the lowest layer: outside, below the opening
    connected = np.isin(labels, entry[entry > 0]).ravel()
    reasons = []
    for i in range(n):
        got = np.asarray(near[i], dtype=np.int64)
        if not len(got):
            reasons.append(NO_ROOM)
            continue
        places = ids[got][connected[ids[got]]]
        if not len(places):
            reasons.append(NOT_CONNECTED)
            continue
        if eraser.stick == "flexible":
            reasons.append(None)
            continue
        reasons.append(_straight(pts, places, backs[i], free, lo, h, centre, radius - clear,
                                 float(opening["z"][0]), eraser.length))
    return reasons


def _straight(pts, places, back, free, lo, h, centre, radius, bottom, length):
    """None if a straight stick through the opening (entering its bottom, at `bottom` mm, within
    `radius` of its `centre`; below is open air) reaches one of `places` (lattice node numbers near
    the cell's `back`) with room all along it, else why not."""
    places = places[np.argsort(np.linalg.norm(pts[places] - back, axis=1))][:CANDIDATES]
    ring = np.linspace(0.0, 2.0 * np.pi, (ENTRIES - 1) // 2, endpoint=False)
    offsets = np.vstack([[0.0, 0.0]] + [np.column_stack([np.cos(ring), np.sin(ring)]) * radius * f for f in (0.5, 1.0)])
    entries = np.column_stack([centre + offsets, np.full(len(offsets), bottom)])
    targets = pts[places]
    seg = targets[:, None, :] - entries[None, :, :]
    inside_len = np.linalg.norm(seg, axis=2)  # the stick's length counts from the body's underside
    # (one sample per node: the free space is eroded by the magnet's radius, so what blocks it is
    # at least a magnet thick)
    steps = int(np.ceil(np.linalg.norm(seg, axis=2).max() / h)) + 1
    t = np.linspace(0.0, 1.0, steps)
    samples = entries[None, :, None, :] + seg[:, :, None, :] * t[None, None, :, None]
    idx = np.clip(np.rint((samples - lo) / h).astype(np.int64), 0, np.array(free.shape) - 1)
    open_line = free[idx[..., 0], idx[..., 1], idx[..., 2]].all(axis=2)
    if not open_line.any():
        return OUT_OF_LINE
    if not (open_line & (inside_len <= length)).any():
        return TOO_FAR
    return None


def summary(reasons):
    """{"erasable": count, "share": 0..1, "why": {reason: count}} of `erasability`'s answer."""
    why = {}
    for reason in reasons:
        if reason is not None:
            why[reason] = why.get(reason, 0) + 1
    ok = sum(1 for reason in reasons if reason is None)
    return {"erasable": ok, "share": ok / len(reasons) if reasons else 1.0, "why": why}
