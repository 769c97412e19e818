"""Painted regions: which part of a model's surface each region covers.

A painting is stored per triangle of the loaded model in PrusaSlicer's TriangleSelector encoding,
the one its 3MF files carry as `slic3rpe:mmu_segmentation` (OrcaSlicer's `paint_color` is the
same): a hexadecimal string per painted triangle, read from its last character, whose nibbles
describe a tree of splits (a triangle cut into 2, 3 or 4 by its edges' midpoints) with a state at
each leaf (0 unpainted, 1.. the painted colour, here the region's number). So a brush edge across
a big triangle paints part of it without changing the mesh.

`decode` turns one string into its leaves (barycentric corners, region); `Painted` holds the
leaves of a whole model in millimetres and answers which region a surface point lies in and
whether a cell of some radius keeps clear of the others (placement's question).
"""

import numpy as np

#: Regions a painting can name (PrusaSlicer's states go to 16; the editor offers 4).
MAX_REGION = 15
#: Splits below a root triangle (4**12 leaves: far finer than any brush; a longer string is refused).
MAX_DEPTH = 12
#: Characters of one triangle's string, and leaves of a whole painting, accepted (a big triangle
#: scribbled over at a fine brush takes thousands of nibbles; the request's size bounds the rest).
MAX_CODE = 1_000_000
MAX_LEAVES = 2_000_000

_HEX = {c: i for i, c in enumerate("0123456789ABCDEF")}
_HEX.update({c.lower(): i for c, i in list(_HEX.items()) if c.isalpha()})


class PaintError(ValueError):
    """A painting that cannot be read; the message says which triangle and why."""


def _children(corners, splits, special):
    """The children of a triangle with `corners` (3, 3) cut by `splits` of its sides, in the order
    TriangleSelector numbers them: corners turned so the special side's vertex comes first."""
    a, b, c = corners[special], corners[(special + 1) % 3], corners[(special + 2) % 3]
    if splits == 1:
        m = (b + c) / 2.0
        return [(a, b, m), (m, c, a)]
    ab, ac = (a + b) / 2.0, (a + c) / 2.0
    if splits == 2:
        return [(a, ab, ac), (ab, b, ac), (b, c, ac)]
    bc = (b + c) / 2.0
    return [(a, ab, ac), (ab, b, bc), (bc, c, ac), (ab, bc, ac)]


def decode(code, corners=True):
    """The leaves of one triangle's painting: [(corners (3, 3) barycentric, region int)]; without
    `corners` only their regions ([(None, region)]: the check of a request, which draws nothing).

    `code` is the triangle's hexadecimal string (TriangleSelector's: nibbles read from the last
    character; per node the low two bits count the split sides, 0 for a leaf; a split node's high
    bits are its special side, its children follow in reverse order; a leaf's high bits are its
    state, 0b11 meaning the state less 3 is in the next nibble). Raises PaintError.
    """
    if not isinstance(code, str) or not code or len(code) > MAX_CODE:
        raise PaintError("a painted triangle's code must be 1 to %d hexadecimal digits" % MAX_CODE)
    try:
        nibbles = [_HEX[ch] for ch in reversed(code)]
    except KeyError:
        raise PaintError("a painted triangle's code holds a character that is not a hexadecimal digit") from None
    pos = 0
    leaves = []
    # (corners, depth) still to read; a node's children are read last child first
    stack = [(np.eye(3) if corners else None, 0)]
    while stack:
        at, depth = stack.pop()
        if pos >= len(nibbles):
            raise PaintError("a painted triangle's code ends in the middle of its tree")
        nib = nibbles[pos]
        pos += 1
        splits = nib & 0b11
        if splits == 0:
            if nib & 0b1100 == 0b1100:
                if pos >= len(nibbles):
                    raise PaintError("a painted triangle's code ends in the middle of a state")
                state = nibbles[pos] + 3
                pos += 1
            else:
                state = nib >> 2
            if state > MAX_REGION:
                raise PaintError("a painted triangle names region %d, more than %d" % (state, MAX_REGION))
            leaves.append((at, state))
            continue
        special = nib >> 2
        if depth >= MAX_DEPTH or special > 2 or (splits == 3 and special != 0):
            raise PaintError("a painted triangle's code splits deeper than %d levels or names no side" % MAX_DEPTH)
        children = [np.array(ch) for ch in _children(at, splits, special)] if corners else [None] * (splits + 1)
        # child k is read before child k-1: push in order so the last child pops first
        for child in children:
            stack.append((child, depth + 1))
    if pos != len(nibbles):
        raise PaintError("a painted triangle's code goes on after its tree is complete")
    return leaves


def whole(region):
    """The code of a triangle painted all over with `region` (0..MAX_REGION)."""
    region = int(region)
    if not 0 <= region <= MAX_REGION:
        raise PaintError("regions are numbered 0 to %d, not %d" % (MAX_REGION, region))
    if region < 3:
        return "%X" % (region << 2)
    return "%XC" % (region - 3)


#: The code of each triangle painted whole -> its region (upper and lower case).
_WHOLE = {code: r for r in range(MAX_REGION + 1) for code in (whole(r), whole(r).lower())}


def check(paint, faces=None):
    """A painting as parameters carry it, checked: {"faces": count of the model's triangles,
    "codes": {triangle index (str): code}} with every code readable; `faces` (the loaded model's
    count), when given, must match. Raises PaintError."""
    if paint is None:
        return None
    if not isinstance(paint, dict) or set(paint) - {"faces", "codes"}:
        raise PaintError("a painting must be {\"faces\": n, \"codes\": {triangle: code}}")
    try:
        count = int(paint.get("faces"))
    except (TypeError, ValueError):
        raise PaintError("a painting must say how many triangles its model has (faces)") from None
    codes = paint.get("codes") or {}
    if not isinstance(codes, dict):
        raise PaintError("a painting's codes must map triangle numbers to codes")
    if count <= 0 or len(codes) > count:
        raise PaintError("a painting's model must have triangles, and no more codes than triangles")
    if faces is not None and count != int(faces):
        raise PaintError("the painting is of a model with %d triangles, this one has %d: paint it again"
                         % (count, int(faces)))
    out, leaves = {}, 0
    for key, code in codes.items():
        try:
            index = int(key)
        except (TypeError, ValueError):
            raise PaintError("a painting's triangle numbers must be whole numbers, not %.20r" % (key,)) from None
        if not 0 <= index < count:
            raise PaintError("a painting names triangle %d of a model with %d" % (index, count))
        leaves += 1 if isinstance(code, str) and code in _WHOLE else len(decode(code, corners=False))
        if leaves > MAX_LEAVES:
            raise PaintError("a painting of more than %d pieces is refused" % MAX_LEAVES)
        out[str(index)] = code.upper()
    return {"faces": count, "codes": out}


class Painted:
    """A painted surface: leaf triangles `triangles` (k, 3, 3) mm and their regions (k,) int
    (0: unpainted). Unpainted triangles of the model are leaves of region 0."""

    def __init__(self, triangles, regions):
        self.triangles = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
        self.regions = np.asarray(regions, dtype=np.int64).reshape(-1)
        self._samples = self._tree = None

    @classmethod
    def from_codes(cls, vertices, faces, codes):
        """The painting `codes` ({triangle index: code}) on the mesh (vertices (n, 3), faces (m, 3))."""
        vertices = np.asarray(vertices, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64)
        region = np.zeros(len(faces), dtype=np.int64)   # of a triangle painted whole (most of them)
        whole = np.ones(len(faces), dtype=bool)
        tris, regs = [], []
        for key, code in codes.items():
            state = _WHOLE.get(code)
            if state is not None:
                region[int(key)] = state
                continue
            whole[int(key)] = False
            corners = vertices[faces[int(key)]]
            for bary, r in decode(code):
                tris.append(bary @ corners)
                regs.append(r)
        triangles = np.concatenate([vertices[faces[whole]], np.array(tris).reshape(-1, 3, 3)])
        regions = np.concatenate([region[whole], np.array(regs, dtype=np.int64)])
        return cls(triangles, regions)

    def transformed(self, matrix):
        """The same painting moved by the 4x4 `matrix` (as the model was)."""
        m = np.asarray(matrix, dtype=np.float64)
        flat = self.triangles.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
        return Painted(flat.reshape(-1, 3, 3), self.regions)

    @property
    def areas(self):
        """The leaves' areas (k,), mm²."""
        t = self.triangles
        return np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1) / 2.0

    @property
    def used(self):
        """The regions painted somewhere (sorted, without 0)."""
        return sorted(int(r) for r in np.unique(self.regions) if r)

    def samples(self, spacing):
        """Points (s, 3), unit normals (s, 3) and regions (s,) about `spacing` mm apart over the
        painted surface (every leaf gets at least its centroid, so a small painted piece counts)."""
        if self._samples is not None and self._samples[0] <= spacing:
            return self._samples[1:]
        t = self.triangles
        cross = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        area = self.areas
        normals = cross / np.maximum(2.0 * area, 1e-12)[:, None]
        rng = np.random.default_rng(0)
        count = int(area.sum() / spacing ** 2) + 1
        pick = rng.choice(len(t), size=count, p=area / area.sum()) if area.sum() > 0 else np.zeros(0, dtype=int)
        r1, r2 = np.sqrt(rng.random(count)), rng.random(count)
        w = np.column_stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2])
        pts = np.einsum("ij,ijk->ik", w, t[pick])
        points = np.concatenate([t.mean(axis=1), pts])
        index = np.concatenate([np.arange(len(t)), pick])
        self._samples = (spacing, points, normals[index], self.regions[index])
        return self._samples[1:]

    def region_at(self, points, spacing=0.5):
        """The region (n,) of the surface nearest each of `points` (n, 3)."""
        from scipy.spatial import cKDTree

        pts, _, regs = self.samples(spacing)
        if self._tree is None or self._tree[0] is not pts:
            self._tree = (pts, cKDTree(pts))
        _, nearest = self._tree[1].query(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        return regs[nearest]

    def inside(self, points, normals, regions, radius, spacing=0.5):
        """Boolean (n,): whether a disc of `radius` mm about each of `points` (n, 3) on the surface
        lies in `regions` (region numbers) alone: no surface of another region within `radius` that
        faces the same side (normals within 90° of `normals` (n, 3): the far side of a thin part
        does not count)."""
        from scipy.spatial import cKDTree

        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        pts, nrm, regs = self.samples(spacing)
        wanted = np.asarray(sorted(regions), dtype=np.int64)
        keep = np.isin(self.region_at(points, spacing), wanted)
        other = ~np.isin(regs, wanted)
        if not other.any():
            return keep
        tree = cKDTree(pts[other])
        others = np.vstack([nrm[other], np.zeros((1, 3))])  # (a missing neighbour's index is len(others) - 1)
        ask = np.nonzero(keep)[0]
        if len(ask):
            # the 16 nearest samples of other regions within the radius: one facing this side is enough
            _, near = tree.query(points[ask], k=16, distance_upper_bound=float(radius))
            facing = np.einsum("ikj,ij->ik", others[np.minimum(near, len(others) - 1)], normals[ask]) > 0.0
            keep[ask[np.any(facing & (near < len(others) - 1), axis=1)]] = False
        return keep


#: A painted 3MF's model parts, uncompressed, and the nesting of components, accepted.
MAX_3MF_PART = 512 << 20
MAX_NESTING = 8
#: The triangle attributes that carry a painting: PrusaSlicer's (namespaced) and OrcaSlicer's.
PAINT_ATTRIBUTES = ("mmu_segmentation", "paint_color")


def read_3mf(path, max_faces=3_000_000):
    """(vertices (n, 3), faces (m, 3), Painted in the file's frame) of a 3MF painted in PrusaSlicer
    or OrcaSlicer (multi-material painting), or None when no triangle carries a painting.

    The build items' and components' transforms are applied as a 3MF reader must (components in
    other model parts, OrcaSlicer's and Bambu's layout, included). The XML is read by expat without
    a document type: a declaration (entities) is refused, nothing outside the file is read.
    Raises PaintError for a file that cannot be read.
    """
    import zipfile
    from xml.parsers import expat

    try:
        with zipfile.ZipFile(path) as z:
            names = {n.lower().lstrip("/"): n for n in z.namelist()}
            models = {}

            def model(part):
                key = part.lower().lstrip("/")
                if key not in models:
                    if key not in names:
                        raise PaintError("the 3MF refers to a part it does not hold")
                    with z.open(names[key]) as handle:
                        data = handle.read(MAX_3MF_PART + 1)
                    if len(data) > MAX_3MF_PART:
                        raise PaintError("the 3MF's model unpacks to more than %d MB" % (MAX_3MF_PART >> 20))
                    models[key] = _parse_painted(data)
                return models[key]

            root = next((n for n in ("3d/3dmodel.model",) if n in names), None) or next(
                (n for n in names if n.endswith(".model") and n.startswith("3d/")), None)
            if root is None:
                raise PaintError("the 3MF holds no 3D model")
            objects, items = model(root)
            if not _any_painted(model, objects, root):
                return None
            verts, faces, tris, regs = [], [], [], []
            count = [0, 0]

            def emit(part, oid, matrix, depth):
                objs, _ = model(part)
                entry = objs.get(oid)
                if entry is None or depth > MAX_NESTING:
                    raise PaintError("the 3MF's build names an object it does not hold, or nests too deep")
                if entry[0] == "components":
                    for ref_part, ref_id, t in entry[1]:
                        emit(ref_part or part, ref_id, matrix @ t, depth + 1)
                    return
                _, (v, f), codes = entry
                count[1] += len(f)
                if count[1] > max_faces:
                    raise PaintError("the 3MF has more than %d triangles: simplify it first" % max_faces)
                w = v @ matrix[:3, :3].T + matrix[:3, 3]
                verts.append(w)
                faces.append(f + count[0])
                count[0] += len(w)
                painted = Painted.from_codes(w, f, codes)
                tris.append(painted.triangles)
                regs.append(painted.regions)

            for oid, matrix in items:
                emit(root, oid, matrix, 0)
    except PaintError:
        raise
    except (OSError, zipfile.BadZipFile, expat.ExpatError, NotImplementedError, EOFError, KeyError) as exc:
        raise PaintError("cannot read the 3MF's painting: %s" % str(exc)[:200]) from None
    except (TypeError, ValueError, IndexError) as exc:
        raise PaintError("cannot read the 3MF's painting: %s" % str(exc)[:200]) from None
    if not faces:
        raise PaintError("the 3MF's build holds no triangles")
    return (np.concatenate(verts), np.concatenate(faces),
            Painted(np.concatenate(tris), np.concatenate(regs)))


def _any_painted(model, objects, root):
    """Whether an object reached from `objects` (through components in other parts) is painted."""
    seen = set()
    todo = [(root, oid) for oid in objects]
    while todo:
        part, oid = todo.pop()
        if (part, oid) in seen or len(seen) > 10000:
            continue
        seen.add((part, oid))
        entry = model(part)[0].get(oid)
        if entry is None:
            continue
        if entry[0] == "mesh" and entry[2]:
            return True
        if entry[0] == "components":
            todo += [(p or part, i) for p, i, _ in entry[1]]
    return False


def _matrix(text):
    """A 3MF transform ("m00 m01 m02 m10 ... m32", rows applied to row vectors) as a 4x4 matrix
    acting on column vectors."""
    if not text:
        return np.eye(4)
    t = np.array([float(v) for v in text.split()], dtype=np.float64)
    if t.shape != (12,) or not np.all(np.isfinite(t)):
        raise PaintError("the 3MF has a transform that is not 12 finite numbers")
    m = np.eye(4)
    m[:3, :3] = t[:9].reshape(3, 3).T
    m[:3, 3] = t[9:]
    return m


def _parse_painted(data):
    """({object id: ("mesh", (vertices, faces), {triangle: code}) or ("components", [(part or None,
    object id, matrix)], None)}, [(object id, matrix)]) of one 3MF model part, by expat."""
    from xml.parsers import expat

    objects, items = {}, []
    state = {"id": None, "verts": [], "faces": [], "codes": {}, "components": []}

    def close():
        oid = state["id"]
        if oid is None:
            return
        if state["components"]:
            objects[oid] = ("components", list(state["components"]), None)
        else:
            v = np.array(state["verts"], dtype=np.float64).reshape(-1, 3)
            f = np.array(state["faces"], dtype=np.int64).reshape(-1, 3)
            if not np.isfinite(v).all() or (len(f) and (f.min() < 0 or f.max() >= len(v))):
                raise PaintError("a 3MF object has vertices that are not numbers or triangles without vertices")
            objects[oid] = ("mesh", (v, f), dict(state["codes"]))
        state.update(id=None, verts=[], faces=[], codes={}, components=[])

    def start(name, attrs):
        tag = name[name.rfind(" ") + 1:]
        a = {k[k.rfind(" ") + 1:]: v for k, v in zip(attrs[0::2], attrs[1::2])}
        if tag == "vertex":
            state["verts"].extend((a["x"], a["y"], a["z"]))
        elif tag == "triangle":
            state["faces"].extend((a["v1"], a["v2"], a["v3"]))
            for key in PAINT_ATTRIBUTES:
                if a.get(key):
                    state["codes"][str(len(state["faces"]) // 3 - 1)] = a[key]
                    break
        elif tag == "object":
            close()
            state["id"] = a.get("id")
        elif tag == "component":
            state["components"].append((a.get("path"), a.get("objectid"), _matrix(a.get("transform"))))
        elif tag == "item":
            items.append((a.get("objectid"), _matrix(a.get("transform"))))

    def refuse(*_):
        raise PaintError("the 3MF's model declares a document type (entities), which is not read")

    parser = expat.ParserCreate(namespace_separator=" ")
    parser.ordered_attributes = True
    parser.StartDoctypeDeclHandler = refuse
    parser.EntityDeclHandler = refuse
    parser.StartElementHandler = start
    parser.Parse(data, True)
    close()
    return objects, items


#: The settings a region can have of its own (the design's own otherwise).
REGION_KEYS = ("region", "name", "cells", "shape", "size", "gap", "depth")
MAX_REGIONS = 4


def check_regions(value, shapes):
    """Region settings as parameters carry them, checked for form (the bounds are the design's):
    [{"region": 0 (the unpainted surface) .. MAX_REGION, "name": text, "cells": bool, "shape": one of `shapes` or None,
    "size": mm or None, "gap": mm or None, "depth": mm or None}], at most MAX_REGIONS + 1 (the
    unpainted surface too), one entry per region. Missing
    keys take the design's own. Raises PaintError."""
    import math

    if value is None:
        return []
    if not isinstance(value, (list, tuple)) or len(value) > MAX_REGIONS + 1:
        raise PaintError("regions must be a list of at most %d regions' settings" % MAX_REGIONS)
    out, seen = [], set()
    for entry in value:
        if not isinstance(entry, dict) or set(entry) - set(REGION_KEYS):
            raise PaintError("a region's settings are %s" % ", ".join(REGION_KEYS))
        try:
            number = int(entry.get("region"))
        except (TypeError, ValueError):
            raise PaintError("a region's settings must say which painted region they are for (region: 0 for "
                             "the unpainted surface, 1..%d)" % MAX_REGION) from None
        if not 0 <= number <= MAX_REGION or number in seen:
            raise PaintError("region %d is not 0..%d or is set twice" % (number, MAX_REGION))
        seen.add(number)
        name = entry.get("name") or str(number)
        if not isinstance(name, str) or len(name) > 40 or any(ord(ch) < 32 or ch in "<>&\"'" for ch in name):
            raise PaintError("region %d's name must be up to 40 characters, without markup or control characters"
                             % number)
        cells = entry.get("cells", True)
        if not isinstance(cells, bool):
            raise PaintError("region %d's cells must be true or false" % number)
        shape = entry.get("shape")
        if shape is not None and shape not in shapes:
            raise PaintError("region %d's shape must be one of %s" % (number, ", ".join(shapes)))
        numbers = {}
        for key in ("size", "gap", "depth"):
            v = entry.get(key)
            if v is not None:
                if isinstance(v, bool):
                    raise PaintError("region %d's %s must be a number" % (number, key))
                try:
                    v = float(v)
                except (TypeError, ValueError):
                    raise PaintError("region %d's %s must be a number" % (number, key)) from None
                if not math.isfinite(v):
                    raise PaintError("region %d's %s must be a finite number" % (number, key))
            numbers[key] = v
        out.append({"region": number, "name": name, "cells": cells, "shape": shape, **numbers})
    return sorted(out, key=lambda r: r["region"])
