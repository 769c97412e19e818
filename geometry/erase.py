"""Which cells the erasing magnet reaches from inside the body.

The paper erases from the back: a magnet on a stick, put into the hollow through the access
opening, passes behind each cell; "when the space at the back of any cell is smaller than the size
of a magnet ... the cells cannot be erased from the inside". Here the hollow (the model M shrunk by
the inner screen) is sampled on a lattice with M's exact signed distance; the magnet's centre may
be where the hollow has room for it (its radius from the hollow's surface) or inside the opening.
A cell is erasable when such a place within `reach` of its back (the hollow's side of its inner
screen) is reached: for a flexible stick, through free space connected to the opening; for a
straight one, along a straight line in through the opening, no longer than the stick, with room
for the magnet all along it (the magnet leads the stick in).
"""

from dataclasses import dataclass

import numpy as np

from .placement import _frame

try:
    from . import _lattice  # compiled by setup.py where a C compiler is at hand (optional)
except ImportError:  # pragma: no cover - without a compiler
    _lattice = None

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
    length: float = 150.0        # stick length, mm: from the opening's outer end to the magnet
    stick_diameter: float = 3.0  # mm; the magnet leads it, so only a thicker stick needs more room
    reach: float = 1.0           # the magnet's surface must come this close to a cell's back, mm


def erasability(mesh, feet, axes, screen, opening, eraser=Eraser(), spacing=None, surface=None):
    """Why each cell cannot be erased, or None where it can.

    mesh : the model M (trimesh.Trimesh, closed), mm, in the frame of the cells
    feet, axes : (n, 3) each: where each cell's inner end lies on M and its outward unit axis
    screen : the inner screen's thickness, mm
    opening : {"start": its outer end (3,), "axis": inward (3,), "length", "radius"}: the access
      opening (a cylinder; `design.make_design` records it), mm, or None
    surface : the SignedDistance of `mesh`, if the caller has one
    spacing : the lattice's spacing, mm (default: a quarter of the magnet, within 0.5-1 mm:
      a passage the magnet just fits through, 0.8 mm to spare, stays open)

    Returns a list of n reasons (None: erasable), one of this module's NO_..., NOT_..., ... texts.
    The same as `reasons(hollow(mesh, screen, opening, eraser, spacing, surface), feet, axes)`.
    """
    return reasons(hollow(mesh, screen, opening, eraser, spacing, surface), feet, axes)


@dataclass
class Hollow:
    """Where the eraser's magnet fits inside M, on a lattice (`hollow` makes it); `reasons` asks
    it of each cell. Of no opening or one narrower than the magnet, only `why` (the reason for
    every cell)."""
    why: str = None
    eraser: Eraser = None
    screen: float = 0.0
    free: np.ndarray = None       # (shape) bool: the magnet (and the stick behind it) fits there
    connected: np.ndarray = None  # (shape) bool: free and joined to the open air beyond the opening
    lo: np.ndarray = None         # (3,) the first node, mm
    h: float = 0.0                # the spacing, mm
    start: np.ndarray = None      # (3,) the opening's outer end, mm
    way: np.ndarray = None        # (3,) its inward unit axis
    radius: float = 0.0           # how far from the opening's axis the stick's axis may enter, mm

    @property
    def nodes(self):
        from .shell import Nodes

        return Nodes([self.lo[k] + self.h * np.arange(n) for k, n in enumerate(self.free.shape)])


def hollow(mesh, screen, opening, eraser=Eraser(), spacing=None, surface=None):
    """The `Hollow` of the model `mesh` behind an inner screen `screen` mm thick, reached through
    `opening` (see `erasability`). Needs no cells: the design makes it while it still has M's
    `surface` (SignedDistance), and asks it of the cells once they are cut."""
    from scipy import ndimage

    from .sdf import SignedDistance
    from .shell import deeper_than

    if opening is None:
        return Hollow(NO_OPENING)
    r = eraser.magnet / 2.0
    if opening["radius"] < r:
        return Hollow(NARROW_OPENING)
    start = np.asarray(opening["start"], dtype=np.float64)
    way = np.asarray(opening["axis"], dtype=np.float64) / np.linalg.norm(opening["axis"])
    depth = float(opening["length"])
    h = float(spacing or np.clip(eraser.magnet / 4.0, 0.5, 1.0))
    lo = np.minimum(np.asarray(mesh.bounds[0], dtype=np.float64), start) - 2.0 * h
    hi = np.maximum(np.asarray(mesh.bounds[1], dtype=np.float64), start) + 2.0 * h
    # a lattice line on the opening's axis where it runs along one (a narrow opening is never
    # missed between nodes)
    along = int(np.argmax(np.abs(way)))
    if abs(way[along]) > 1.0 - 1e-9:
        for k in range(3):
            if k != along:
                lo[k] = start[k] - h * np.ceil((start[k] - lo[k]) / h)
    counts = np.ceil((hi - lo) / h).astype(int) + 1
    axes_pts = [lo[k] + h * np.arange(counts[k]) for k in range(3)]
    clear = max(r, eraser.stick_diameter / 2.0)
    roomy = deeper_than(surface or SignedDistance(mesh), axes_pts, screen + clear)
    radius = float(opening["radius"])
    column, outside = _column(axes_pts, start, way, max(radius - clear, 0.0), depth + clear)
    free = roomy | column  # where the magnet (and the stick behind it) fits
    labels, _ = ndimage.label(free)
    entry = np.unique(labels[outside])  # beyond the opening's outer end: open air
    connected = np.isin(labels, entry[entry > 0])
    return Hollow(None, eraser, float(screen), free, connected, lo, h, start, way, radius - clear)


def reasons(hollow, feet, axes):
    """Why each cell (its inner end's point on M and outward unit axis: `feet`, `axes` (n, 3))
    cannot be erased from inside `hollow` (a `Hollow`), or None where it can; see `erasability`."""
    feet = np.asarray(feet, dtype=np.float64).reshape(-1, 3)
    axes = np.asarray(axes, dtype=np.float64).reshape(-1, 3)
    if hollow.why is not None:
        return [hollow.why] * len(feet)
    eraser, lo, h, free = hollow.eraser, hollow.lo, hollow.h, hollow.free
    pts = hollow.nodes
    backs = feet - axes * hollow.screen
    reach = eraser.magnet / 2.0 + eraser.reach + 0.5 * h  # (to within the lattice)
    out = []
    for back in backs:
        got = _nodes_near(back, reach, lo, h, free)
        if not len(got):
            out.append(NO_ROOM)
            continue
        places = got[hollow.connected.ravel()[got]]
        if not len(places):
            out.append(NOT_CONNECTED)
            continue
        if eraser.stick == "flexible":
            out.append(None)
            continue
        out.append(_straight(pts, places, back, free, lo, h, hollow.start, hollow.way, hollow.radius, eraser.length))
    return out


def _column(axes, start, way, radius, depth):
    """(column, outside): (shape) bool masks of the lattice with coordinates `axes` (three (k,)
    arrays): the nodes within `radius` of the opening's axis (from `start`, inward along the unit
    `way`) up to `depth` past its outer end, and those of them beyond its outer end (open air).
    Worked out only in the part of the lattice the cylinder's box covers (a full lattice of
    float64 per quantity was most of the check's memory)."""
    shape = tuple(len(a) for a in axes)
    column, outside = np.zeros(shape, dtype=bool), np.zeros(shape, dtype=bool)
    lo = np.array([a[0] for a in axes])
    span = np.array([a[-1] - a[0] for a in axes])
    far = float(np.linalg.norm(span)) + 1.0  # (past the lattice's far corner: the open air's end)
    ends = np.array([start - way * far, start + way * depth])
    h = [(a[1] - a[0]) if len(a) > 1 else 1.0 for a in axes]
    box = []
    for k in range(3):
        a0 = int(np.clip(np.floor((ends[:, k].min() - radius - lo[k]) / h[k]), 0, shape[k]))
        a1 = int(np.clip(np.ceil((ends[:, k].max() + radius - lo[k]) / h[k]) + 1, 0, shape[k]))
        box.append(slice(a0, a1))
    rel = [axes[k][box[k]] - start[k] for k in range(3)]
    t = rel[0][:, None, None] * way[0] + rel[1][None, :, None] * way[1] + rel[2][None, None, :] * way[2]
    dist2 = rel[0][:, None, None] ** 2 + rel[1][None, :, None] ** 2 + rel[2][None, None, :] ** 2 - t ** 2
    inside = (dist2 <= radius ** 2) & (t <= depth)
    column[tuple(box)] = inside
    outside[tuple(box)] = inside & (t < 0)
    return column, outside


def _nodes_near(point, reach, lo, h, free):
    """Flat indices of the `free` ((shape) bool, nodes lo + i h) lattice nodes within `reach` (mm)
    of `point` (3,), in order of index."""
    shape = np.array(free.shape)
    a0 = np.clip(np.ceil((point - reach - lo) / h), 0, shape).astype(np.int64)
    a1 = np.clip(np.floor((point + reach - lo) / h) + 1, 0, shape).astype(np.int64)
    if np.any(a1 <= a0):
        return np.zeros(0, dtype=np.int64)
    idx = np.stack(np.meshgrid(*[np.arange(a, b) for a, b in zip(a0, a1)], indexing="ij"), axis=-1).reshape(-1, 3)
    close = np.sum((lo + idx * h - point) ** 2, axis=1) <= reach ** 2
    flat = np.ravel_multi_index(tuple(idx[close].T), free.shape)
    return flat[free.ravel()[flat]]


def _straight(pts, places, back, free, lo, h, start, way, radius, length):
    """None if a straight stick through the opening (entering at its outer end `start` within
    `radius` of its axis `way`; beyond is open air) reaches one of `places` (lattice node numbers
    near the cell's `back`) with room all along it, else why not."""
    places = places[np.argsort(np.linalg.norm(pts[places] - back, axis=1), kind="stable")][:CANDIDATES]
    ring = np.linspace(0.0, 2.0 * np.pi, (ENTRIES - 1) // 2, endpoint=False)
    e1, e2 = _frame(way)
    disk = [np.zeros(3)] + [(np.outer(np.cos(ring), e1) + np.outer(np.sin(ring), e2)) * radius * f for f in (0.5, 1.0)]
    entries = start + np.vstack(disk)
    targets = pts[places]
    seg = targets[:, None, :] - entries[None, :, :]
    inside_len = np.linalg.norm(seg, axis=2)  # the stick's length counts from the opening's outer end
    # (one sample per node: the free space is eroded by the magnet's radius, so what blocks it is
    # at least a magnet thick)
    steps = int(np.ceil(np.linalg.norm(seg, axis=2).max() / h)) + 1
    open_line = _open_lines(free, lo, h, entries, targets, steps)
    if not open_line.any():
        return OUT_OF_LINE
    if not (open_line & (inside_len <= length)).any():
        return TOO_FAR
    return None


def _open_lines(free, lo, h, entries, targets, steps):
    """(t, e) bool: the straight lines from each of `entries` (e, 3) to each of `targets` (t, 3), mm,
    whose `steps` evenly spaced samples (ends included) all round to `free` nodes (the lattice's
    (shape) bool, nodes lo + i h; samples beyond it are clipped into it). In C where it was built
    (each line given up at its first blocked sample: the bunny's lines 0.19 -> 0.035 s), else numpy."""
    if _lattice is not None:
        out = np.empty((len(targets), len(entries)), dtype=np.uint8)
        free = np.ascontiguousarray(free, dtype=bool)
        _lattice.open_lines(free.view(np.uint8), tuple(int(n) for n in free.shape),
                            tuple(float(v) for v in lo), float(h), np.ascontiguousarray(entries, dtype=np.float64),
                            np.ascontiguousarray(targets, dtype=np.float64), int(steps), out)
        return out.view(bool)
    t = np.linspace(0.0, 1.0, steps)
    seg = targets[:, None, :] - entries[None, :, :]
    samples = entries[None, :, None, :] + seg[:, :, None, :] * t[None, None, :, None]
    idx = np.clip(np.rint((samples - lo) / h).astype(np.int64), 0, np.array(free.shape) - 1)
    return free[idx[..., 0], idx[..., 1], idx[..., 2]].all(axis=2)


def summary(reasons):
    """{"erasable": count, "share": 0..1, "why": {reason: count}} of `erasability`'s answer."""
    why = {}
    for reason in reasons:
        if reason is not None:
            why[reason] = why.get(reason, 0) + 1
    ok = sum(1 for reason in reasons if reason is None)
    return {"erasable": ok, "share": ok / len(reasons) if reasons else 1.0, "why": why}
