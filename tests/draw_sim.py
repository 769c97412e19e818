"""Replays a drawing (the magnet on the head) against the printed part, written apart from the
engine (it imports nothing of it): the nozzle's moves followed through G90/G91, the magnet's face
at its offset, the part as its body mesh where the registration put it.

Checks: no point of the nozzle and the magnet's face comes closer to the part than `min_gap`
(distance to points sampled on the part's surface at most `spacing` apart), everything stays
inside the printer's volume, and which cells turn dark: a cell does when the face's centre comes within `reach` of its outer
surface point (found here by a ray from outside along the magnet's direction). A dark cell must
also be held at the working distance for the dwell."""

import math
import re
from dataclasses import dataclass, field

import numpy as np

FACES = {"down": (0.0, 0.0, -1.0), "y+": (0.0, 1.0, 0.0), "y-": (0.0, -1.0, 0.0), "x+": (1.0, 0.0, 0.0),
         "x-": (-1.0, 0.0, 0.0)}


class DrawSimError(AssertionError):
    pass


@dataclass
class DrawResult:
    darkened: set = field(default_factory=set)      # cell ids the face came within reach of
    held: dict = field(default_factory=dict)         # cell id -> seconds held at the working distance
    min_gap: float = math.inf                       # the closest the face or nozzle came to the part, mm
    seconds: float = 0.0


def first_hit(triangles, point, d):
    """The first point of the part on the line through `point` along the axis direction `d`
    beyond it (triangles projected across the axis, barycentric), or None."""
    k = int(np.argmax(np.abs(d)))
    a, b = [i for i in range(3) if i != k]
    tri = triangles
    lo, hi = tri[..., [a, b]].min(axis=1), tri[..., [a, b]].max(axis=1)
    cand = tri[(lo[:, 0] <= point[a]) & (hi[:, 0] >= point[a]) & (lo[:, 1] <= point[b]) & (hi[:, 1] >= point[b])]
    best = None
    for t in cand:
        (x0, y0), (x1, y1), (x2, y2) = t[:, [a, b]]
        den = (y1 - y2) * (x0 - x2) + (x2 - x1) * (y0 - y2)
        if abs(den) < 1e-12:
            continue
        l0 = ((y1 - y2) * (point[a] - x2) + (x2 - x1) * (point[b] - y2)) / den
        l1 = ((y2 - y0) * (point[a] - x2) + (x0 - x2) * (point[b] - y2)) / den
        l2 = 1.0 - l0 - l1
        if min(l0, l1, l2) < -1e-9:
            continue
        hit = np.array(point, dtype=float)
        hit[k] = l0 * t[0, k] + l1 * t[1, k] + l2 * t[2, k]
        if (hit - point) @ d > -1e-9 and (best is None or (hit @ d) < (best @ d)):
            best = hit
    return best


def outer_points(triangles, cells, direction):
    """{cell id: the outer surface point seen along `direction`} for cells facing it: the first
    crossing of the part by a line along the direction from outside through the cell's centre."""
    d = np.array(FACES[direction])
    tri = np.asarray(triangles, dtype=float)
    out = {}
    for c in cells:
        p = np.asarray(c["centre"], dtype=float)
        best = first_hit(tri, p - d * 200.0, d)
        # the first crossing must be this cell's own screen (within a few mm of its centre)
        if best is not None and np.linalg.norm(best - p) < 6.0:
            out[c["id"]] = best
    return out


def surface_samples(tri, spacing):
    """Points on every triangle no farther than `spacing` apart along and across it: rows parallel
    to the triangle's longest edge, so a sliver gets points along its length, not length squared."""
    tri = np.asarray(tri, dtype=float)
    e = np.stack([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 1], tri[:, 0] - tri[:, 2]], axis=1)
    ln = np.linalg.norm(e, axis=2)
    k = np.argmax(ln, axis=1)
    idx = np.arange(len(tri))
    a = tri[idx, k]; b = tri[idx, (k + 1) % 3]; c = tri[idx, (k + 2) % 3]
    base = ln[idx, k]
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    height = np.where(base > 0, area2 / np.maximum(base, 1e-12), 0.0)
    rows = np.ceil(height / spacing).astype(int) + 1
    cols = np.ceil(base / spacing).astype(int) + 1
    out = [tri.reshape(-1, 3)]
    for r, q in set(zip(rows.tolist(), cols.tolist())):
        sel = (rows == r) & (cols == q)
        v = np.linspace(0.0, 1.0, r)[:, None] if r > 1 else np.zeros((1, 1))
        u = np.linspace(0.0, 1.0, q)[None, :]
        # row v runs from a+(c-a)v to b+(c-b)v
        uu, vv = np.broadcast_arrays(u, v)
        uu, vv = uu.ravel(), vv.ravel()
        A, B, C = a[sel], b[sel], c[sel]
        p = (A[:, None] * ((1 - uu) * (1 - vv))[None, :, None] + B[:, None] * (uu * (1 - vv))[None, :, None]
             + C[:, None] * vv[None, :, None])
        out.append(p.reshape(-1, 3))
    return np.concatenate(out)


def replay(lines, triangles, cells, settings, volume, start, spacing=0.25):
    """Follow the drawing `lines` (str); a DrawResult. Raises DrawSimError for a collision or a
    move outside `volume`. `settings`: a mapping with the magnet.* keys; `start`: the nozzle at
    the first line (where the print's end G-code left it). G28 X Y homes to X0 Y0."""
    from scipy.spatial import cKDTree

    s = settings
    d = np.array(FACES[s["magnet.direction"]])
    offset = np.array([s["magnet.offset_x"], s["magnet.offset_y"], s["magnet.offset_z"]])
    surface = cKDTree(surface_samples(triangles, spacing))
    points = outer_points(triangles, cells, s["magnet.direction"])
    ids = list(points)
    cell_tree = cKDTree(np.array([points[i] for i in ids])) if ids else None
    res = DrawResult()
    pos = np.array(start, dtype=float)
    absolute = True
    lo, hi = volume
    standoff = {}
    for number, raw in enumerate(lines, 1):
        if raw.startswith(";MAGNETOPHORETIC PIXEL"):
            m = dict(re.findall(r"(\w+)=([-\d.]+)", raw))
            standoff[int(m["cell"])] = float(m["standoff"])
        code = raw.split(";", 1)[0].strip()
        if not code:
            continue
        word = code.split()[0].upper()
        if word == "G90":
            absolute = True
        elif word == "G91":
            absolute = False
        elif word == "G28":
            axes = [a for a in "XYZ" if a in code.upper()[3:]] or list("XYZ")
            if "Z" in axes:
                raise DrawSimError("line %d: homing Z with the part on the bed" % number)
            for a in axes:
                pos["XYZ".index(a)] = 0.0
        elif word in ("G0", "G1"):
            target = pos.copy()
            for axis, value in re.findall(r"([XYZ])(-?\d+(?:\.\d*)?)", code.upper()):
                k = "XYZ".index(axis)
                target[k] = float(value) if absolute else target[k] + float(value)
            if not all(a - 1e-6 <= x <= b + 1e-6 for x, a, b in zip(target, lo, hi)):
                raise DrawSimError("line %d: the nozzle leaves the printer's volume at %s" % (number, target))
            start = pos
            f = re.search(r"F(\d+(?:\.\d*)?)", code.upper())
            length = float(np.linalg.norm(target - start))
            if f:
                res.seconds += length / (float(f.group(1)) / 60.0)
            for t in np.linspace(0.0, 1.0, max(2, int(length / spacing) + 2)):
                nozzle = start + (target - start) * t
                face = nozzle + offset
                gap = min(surface.query(face)[0], surface.query(nozzle)[0])
                res.min_gap = min(res.min_gap, gap)
                if cell_tree is not None:
                    for k in cell_tree.query_ball_point(face, s["magnet.reach"]):
                        res.darkened.add(ids[k])
            pos = target
        elif word == "G4":
            m = re.search(r"P(\d+)", code.upper())
            ms = int(m.group(1)) if m else 0
            res.seconds += ms / 1000.0
            if cell_tree is not None:
                face = pos + offset
                dist, k = cell_tree.query(face)
                cid = ids[k]
                hit = first_hit(np.asarray(triangles, dtype=float), face, d)
                along = float((hit - face) @ d) if hit is not None else math.inf
                # held where the drawing said (the working distance, or farther on a tilted face)
                # and within the magnet's reach
                want = standoff.get(cid, s["magnet.working_distance"])
                if abs(along - want) < 0.05 and want >= s["magnet.working_distance"] - 1e-9 and \
                        dist < s["magnet.reach"]:
                    res.held[cid] = res.held.get(cid, 0.0) + ms / 1000.0
    return res
