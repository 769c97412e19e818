"""A model -> a printable magnetophoretic body with closed cells.

Steps: the shell (`shell`); cell centres over M, spread evenly or on a lattice (`placement`);
per cell a convex solid from the cross-section on M' (outer end) to a tapered copy on M (inner
end), clipped to the layer between M and M'; pairs closer than the minimum wall are resolved by
tapering the outer end, then shrinking, then dropping a cell; the body is the wall minus the
cells, checked by its volume.
"""

from typing import NamedTuple

import numpy as np

from . import cells as cellgeom
from .meshes import _require_manifold, part_boxes, parts, to_manifold, to_trimesh
from .placement import _frame, place_cells
from .sdf import SignedDistance
from .shell import SPACING, make_shell
from .spacing import STEPS, resolve

#: Inner end of a cell relative to its outer end (cells converge on convex regions).
TAPER = 0.6
#: How far (mm) a cell's surface may move when its triangles are thinned: its inner end carries
#: the model's own triangulation, which the slicer would otherwise get in full.
CELL_TOLERANCE = 0.01


class _Cell(NamedTuple):
    """A cell solid before the spacing check: its foot on M, axis, the solid clipped to the layer,
    and the outline it was cut from (shape, size, the outline's x axis)."""
    foot: np.ndarray
    axis: np.ndarray
    solid: object
    shape: str
    size: float
    u: np.ndarray


class _Kept(NamedTuple):
    """A cell as kept: `adjusted` when it was tapered or shrunk to keep the minimum wall."""
    foot: np.ndarray
    axis: np.ndarray
    solid: object
    adjusted: bool


#: Heights (mm) above the model's lowest point where the access opening's footprint is looked for.
ACCESS_HEIGHTS = (0.3, 1.0, 2.0, 3.0, 4.0)


def make_design(mesh, shape="hexagon", size=4.0, gap=1.0, depth=4.0, screen=0.6, needle_gauge=14, grid=1.0,
                min_wall=cellgeom.MIN_WALL, seed=0, access=10.0, dump_tray=True, progress=None, region=None,
                fine=None, layer_height=0.2, layout="spread", eraser=None, unerasable="warn", access_at=None,
                painted=None, dump_side="front"):
    """Build the body and cells of a display from a closed mesh (trimesh.Trimesh, mm, on the bed).

    `access_at` ((3,) mm): the access opening goes in at the surface point nearest it, along the
    surface's normal (default: up through the base).
    `eraser` (erase.Eraser): which cells its magnet reaches from inside is checked (info['erase']);
    those it cannot reach are warned of (`unerasable` "warn") or left out ("drop").
    `region` limits the cells to part of the surface and `fine` gives part of it smaller cells
    (see `place_cells`), or `painted` (paint.Painted, [placement.Group]) gives painted regions
    cells of their own; the shell covers the whole model either way. A cell too close to a
    neighbour is tapered at its outer end, then shrunk, but only into a shape that stays injectable
    with the needle at layers of `layer_height` mm; otherwise it is dropped.
    `dump_tray`: a tray for the purges beside the model, on `dump_side` (panel.TRAY_SIDES).

    Returns
    -------
    body : trimesh.Trimesh
    cells : list of (id, trimesh.Trimesh, axis (3,))
    info : dict with 'shell' (deviations), 'fixes' and 'adjusted' (ids of shrunk cells), 'dropped',
      'checks', 'dump', 'model_bounds', 'warnings'
    """
    m3 = _require_manifold()
    say = progress or (lambda text: None)
    cellgeom.check_bounds(shape, size, depth, screen, gap, needle_gauge)
    if fine:
        cellgeom.check_bounds(fine.get("shape", shape), fine["size"], depth, screen, gap, needle_gauge)
    for group in (painted[1] if painted else ()):
        cellgeom.check_bounds(group.shape, group.size, depth, screen, group.gap, needle_gauge)
    extent = float(np.max(mesh.extents))
    if extent < size + 2.0 * gap:
        # (a scan stored in metres: the offsets would come out empty and say nothing of why)
        raise cellgeom.CellBoundsError("the model is %.2f mm across, too small for cells of %g mm: scale it up "
                                       "(model size)" % (extent, size))
    say("shell")
    surface = SignedDistance(mesh)  # one for the placement and the offsets
    # the cells are placed first: M' is refined only where their outer ends will be
    placed = place_cells(mesh, shape, size, gap, region=region, fine=fine, seed=seed, depth=depth, layout=layout,
                         surface=surface, painted=painted)
    if not placed:
        raise cellgeom.CellBoundsError("no cell fits the selected region")
    largest = max(p[3] for p in placed)
    ends = np.array([c + n * depth for c, n, _, _, _ in placed])
    shell = make_shell(mesh, depth=depth, screen=screen, grid=grid, surface=surface,
                       cells=(ends, largest + 2.0 * grid))
    side = _side_opening(surface, access_at, access, depth, screen) if access_at is not None and access > 0 else None
    say("cells")
    model = to_manifold(mesh)
    why = {"outside the wall": 0, "too close": 0, "access opening": 0, "buried": 0, "not erasable": 0}
    if shell.overlap:
        placed = _unburied(placed, mesh, depth, why)
    hole = (side if side is not None else _access_hole(shell, model, access, screen)) if access > 0 else None
    hollow = None
    if eraser is not None:
        from . import erase

        # where the magnet fits needs no cells: made while M's search is at hand (after the
        # cells it needed a search of its own, 0.04 s on the bunny)
        hollow = erase.hollow(mesh, screen, hole[1] if hole is not None else None, eraser, surface=surface)
    del surface  # (its search structures: 40 MB on the bunny, not needed from here on)
    # (the layer between M and M' is never made whole: the cells are cut from M' and then M)
    candidates = _cut(placed, depth, shell.outer, model, why)
    shell.outer = None  # (M' no longer needed)
    if painted is not None:
        candidates = _shallower(candidates, painted, depth, why)
    widest = max([gap] + [g.gap for g in (painted[1] if painted else ())])
    kept, shrunk = _spaced(candidates, largest + widest, min_wall, depth,
                           _injectable(shell.wall, layer_height, needle_gauge), why)
    wall, kept, opening = _with_access(shell, kept, why, hole)
    # (the solids of M and of the wall as it was: 45 MB on the bunny, not needed from here on)
    model, shell.wall = None, None
    erased = None
    if hollow is not None and kept:
        # (the hollow in this process, not in a forked child beside the cells' booleans: that was
        # 0.4 s sooner on the bunny, but what the parent frees while a child runs stays resident:
        # 290-320 MB in all)
        say("erasing")
        reasons = erase.reasons(hollow, [k.foot for k in kept], [k.axis for k in kept])
        if unerasable == "drop":
            why["not erasable"] = sum(r is not None for r in reasons)
            kept = [k for k, r in zip(kept, reasons) if r is None]
            reasons = [None] * len(kept)
            if not kept:
                raise cellgeom.CellBoundsError("the eraser reaches no cell from inside: keep them (unerasable: warn), "
                                               "use a flexible stick or a smaller magnet")
        erased = dict(erase.summary(reasons), cells=reasons)
    say("body")
    placement = _on_bed(wall)
    model_bounds, dump, tray = placement[1], None, None
    if dump_tray:
        from .panel import tray, tray_origin

        x0, y0 = tray_origin(dump_side, model_bounds[0], model_bounds[1])
        tray, dump = tray(float(x0), float(y0), float(model_bounds[1][2]))
    body, checks = _body(m3, wall, [k.solid for k in kept], placement, tray)
    del wall
    shift = placement[0]
    out = [(i, _moved(to_trimesh(k.solid), shift), tuple(float(v) for v in k.axis)) for i, k in enumerate(kept)]
    info = {"shell": shell.deviation, "fixes": len(shrunk), "tapered": sum(1 for s in shrunk.values() if s[0] == 1.0),
            "adjusted": [i for i, k in enumerate(kept) if k.adjusted], "dropped": sum(why.values()),
            "dropped_why": why, "checks": checks, "grid": grid,
            "dump": dump, "model_bounds": model_bounds.tolist(), "warnings": _warnings(shell, screen, why),
            "shift": shift, "opening": _opening_moved(opening, shift),
            "feet": [[float(v) for v in k.foot] for k in kept]}
    if erased is not None:
        info["erase"] = erased
        if erased["why"]:
            info["warnings"].append("%d of %d cells cannot be erased from inside (%s)" % (
                len(kept) - erased["erasable"], len(kept),
                "; ".join("%d %s" % (n, reason) for reason, n in sorted(erased["why"].items()))))
    return _moved(to_trimesh(body), shift), out, info


def _moved(mesh, shift):
    mesh.apply_translation(shift)
    return mesh


def _unburied(placed, mesh, depth, why):
    """The placed cells whose foot lies outside the model: where parts of the model overlap, a cell
    on a face buried in another part would be a pocket inside the print."""
    from .winding import point_winding

    feet = np.array([c + n * min(0.3, depth / 4.0) for c, n, _, _, _ in placed])
    buried = point_winding(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64),
                           feet) > 0
    why["buried"] = int(buried.sum())
    placed = [p for p, b in zip(placed, buried) if not b]
    if not placed:
        raise cellgeom.CellBoundsError("no cell fits the selected region")
    return placed


def _cut(placed, depth, outer, model, why):
    """Each placed cell's solid in the layer between M (`model`) and M' (`outer`), as `_Cell`s;
    the ones with nothing inside it counted out."""
    candidates = []
    for (c, n, shp, sz, u), cell in zip(placed, _cells(placed, depth, outer, model)):
        if cell is None or cell.volume() <= 1e-6:
            why["outside the wall"] += 1
            continue
        candidates.append(_Cell(c, n, cell, shp, sz, u))
    return candidates


def _shallower(candidates, painted, depth, why):
    """The candidates of painted regions with a depth of their own (placement.Group.depth, less
    than the design's `depth`): each cell's bottom raised to that depth below M' (the outer screen
    stays as it is; the inner one is thicker there). A cell left with nothing is counted out."""
    groups = [g for g in painted[1] if g.depth is not None and g.depth < depth]
    if not groups or not candidates:
        return candidates
    region = painted[0].region_at(np.array([x.foot for x in candidates]))
    out = []
    for cand, r in zip(candidates, region):
        g = next((g for g in groups if r in g.regions), None)
        if g is None:
            out.append(cand)
            continue
        n = np.asarray(cand.axis, dtype=np.float64)
        solid = cand.solid.trim_by_plane(n.tolist(), float(n @ np.asarray(cand.foot) + depth - g.depth))
        if solid.volume() <= 1e-6:
            why["outside the wall"] += 1
            continue
        out.append(cand._replace(solid=_thin(solid)))
    return out


def _injectable(wall, layer_height, needle_gauge):
    """A test of a cell solid: can the needle fill it at the layers a slicer prints this body at
    once it stands on the bed (its lowest point is the outer screen's)?"""
    from . import needle
    from .injection import injectable, printed_layers

    box = wall.bounding_box()
    layers = printed_layers(box[2], box[5], layer_height)
    od = needle.outer_diameter(needle_gauge)
    return lambda cell: injectable(cell, layers, od) is True


def _spaced(candidates, spacing, min_wall, depth, injectable, why):
    """Neighbours closer than the minimum wall: the later cell tapered at its outer end, then shrunk
    about its axis (only into a shape that stays `injectable`), then dropped. Returns the `_Kept`
    cells and {index in `candidates`: the step (outer scale, size scale)} of those adjusted."""
    from scipy.spatial import cKDTree

    kept = {}  # index in `candidates` -> the solid as kept (maybe shrunk); absent if dropped
    tree = cKDTree(np.array([x.foot for x in candidates]))
    radius = 2.0 * spacing + min_wall
    near = {}

    def attempt(i, step):
        cand = candidates[i]
        if i not in near:
            near[i] = [j for j in tree.query_ball_point(cand.foot, radius) if j < i]
        # (a smaller cell lies within the hull of the whole one: clipped to that cell, not the layer)
        solid = cand.solid if step == STEPS[0] else _clip(
            _hull(cand.shape, cand.size * step[0], cand.foot, cand.axis, depth, step[1], cand.u), cand.solid)
        if solid is None:
            return None
        if not all(other is None or solid.min_gap(other, min_wall) >= min_wall
                   for other in (kept.get(j) for j in near[i])):
            return False
        if step != STEPS[0] and not injectable(solid):
            return False  # a fix that leaves the cell empty is no fix: try the next, or drop it
        if solid.volume() > 1e-6:
            kept[i] = solid
        return True

    chosen = resolve(len(candidates), attempt)
    shrunk = {i: step for i, step in enumerate(chosen) if step not in (None, STEPS[0])}
    why["too close"] += len(candidates) - len(kept)
    return [_Kept(x.foot, x.axis, kept[i], i in shrunk) for i, x in enumerate(candidates) if i in kept], shrunk


def _with_access(shell, kept, why, hole):
    """The wall with the access opening `hole` ((Manifold, its place) from `_access_hole` or
    `_side_opening`, or None) cut into the hollow, for the erasing magnet; the cells it does not
    cut; and the opening's place ({"start": its outer end (3,), "axis": inward (3,), "length",
    "radius"}, mm) or None."""
    wall, opening = shell.wall, None
    if hole is not None:
        hole, opening = hole
        wall = wall - hole
        before = len(kept)
        kept = [k for k in kept if (k.solid ^ hole).volume() <= 1e-9]
        why["access opening"] += before - len(kept)
    return wall, kept, opening


def _side_opening(surface, point, diameter, depth, screen):
    """A cylinder into the hollow at the surface point of M nearest `point` ((3,) mm), along its
    inward normal, from outside the wall to a millimetre into the hollow, and its place (see
    `_with_access`); its radius shrinks (to 1 mm at least, else None) until its inner end lies
    inside the model, a screen deep."""
    m3 = _require_manifold()
    q, face = surface.closest(np.asarray(point, dtype=np.float64).reshape(1, 3))
    q, n = q[0], surface.fn[face[0]]
    outer, inner = q + n * (depth + 2.0 * screen + 1.0), q - n * (screen + 1.0)
    e1, e2 = _frame(n)
    ring = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    r = diameter / 2.0
    while r >= 1.0:
        rim = inner + r * (np.outer(np.cos(ring), e1) + np.outer(np.sin(ring), e2))
        if np.all(surface(rim) >= screen):
            break
        r *= 0.8
    else:
        return None
    length = float(np.linalg.norm(outer - inner))
    frame = np.column_stack([e1, -e2, -n, outer])  # the cylinder's +z inward, from the outer end
    hole = m3.Manifold.cylinder(length, r, r, 48).transform(frame.astype(np.float64))
    return hole, {"start": [float(v) for v in outer], "axis": [float(v) for v in -n], "length": length,
                  "radius": float(r)}


def _opening_moved(opening, shift):
    """The opening's place (see `_with_access`) moved by `shift` (3,) mm, or None."""
    if opening is None:
        return None
    return dict(opening, start=[float(a + b) for a, b in zip(opening["start"], shift)])


def _on_bed(wall):
    """(the move (3,) that stands the body on the bed, its bounds there (2, 3)), mm: the wall's
    (the outer screen reaches below the model, and the cells lie inside the wall)."""
    bb = wall.bounding_box()
    shift = [0.0, 0.0, -bb[2]]
    return shift, np.array([bb[:3], bb[3:]]) + np.array(shift)


def _body(m3, wall, cells, placement, tray=None):
    """The wall minus the cells (plus the dump `tray`, placed on the bed), and the volume check.
    The body stays where the wall is: it is moved onto the bed (`placement`, `_on_bed`) as a
    triangle mesh, so no copy of the solid is made to move it."""
    body = m3.Manifold.batch_boolean([wall] + cells, m3.OpType.Subtract)
    expected = wall.volume() - sum(c.volume() for c in cells)
    checks = {"volume_error_mm3": float(body.volume() - expected), "status": body.status().name,
              "cavities": len(cells)}
    if tray is not None:
        body = body + tray.translate([-v for v in placement[0]])
    return body, checks


def _warnings(shell, screen, why):
    """What the user should know of the shell: overlapping parts, screens thinner than asked, and
    surfaces farther from their offsets than the lattice resolves.

    A surface off its offset the harmless way (a screen thicker than asked: where a flat face cuts
    across a crease of the inner offset or bulges out over one of the outer screen) is what the
    lattice gives, up to a step of it (0.3-0.4 mm on the bunny at grid 1.0, whose thinnest screens
    are 0.56 mm of 0.6): it is told of only beyond that step. The harmful way is told of whenever
    it thins a screen, by how thin (`deviation["screens"]`, measured where the cells are)."""
    warnings = []
    worst = max(shell.deviation["wall"]["max"], shell.deviation["outer"]["max"])
    thinnest = min(shell.deviation["screens"].values())
    if shell.overlap:
        warnings.append("parts of the model overlap (its surface passes through itself): the shell follows their "
                        "outer surface, %d cells on buried faces were left out, and the hollow keeps a wall around "
                        "the buried faces" % why["buried"])
    if thinnest < 0.9 * screen:
        # flat faces cut the creases of the offsets (where two parts of the model are equally
        # near), or the inner offset keeps its distance to a buried face of overlapping parts
        warnings.append("the thinnest screen is %.2f mm (asked: %.2f mm), in creases of the offsets%s; a finer grid "
                        "(--grid) makes it thicker" % (thinnest, screen,
                                                       " or where parts of the model overlap" if shell.overlap else ""))
    if worst > SPACING * shell.grid:
        warnings.append("the shell strays up to %.2f mm from the requested offsets (99 %% within %.2f mm), more than "
                        "its grid resolves: repair self-intersections of the model, or use a finer grid"
                        % (worst, shell.deviation["wall"]["p99"]))
    return warnings


def _access_hole(shell, model, diameter, screen):
    """A vertical cylinder from below the body into the model's inside, at the widest point of the
    model's footprint, and its place (see `_with_access`); None when the model has no room for it.

    The footprint is the model's section at the lowest of `ACCESS_HEIGHTS` that takes the whole
    opening (else the widest of them): a scan's base is often uneven, so its first tenths of a
    millimetre hold only scraps (the bunny's, 0.3 mm up, took a 3.7 mm opening; 3 mm up, 10 mm). The
    cylinder reaches a screen and a millimetre above that section, into the hollow."""
    from shapely.geometry import Point

    from .injection import inscribed_circle
    from .meshes import section_polygons

    m3 = _require_manifold()
    bb = model.bounding_box()
    best = None
    for rise in ACCESS_HEIGHTS:
        section = section_polygons(model, bb[2] + rise)
        inner = section.buffer(-(shell.grid + 1.0)) if not section.is_empty else section  # clear of the screen
        if inner.is_empty:
            continue
        centre, r = inscribed_circle(inner if inner.geom_type == "Polygon" else max(inner.geoms, key=lambda g: g.area),
                                     0.05)
        # the opening ends inside the model, a screen below its top there (never through a thin base)
        above = section_polygons(model, bb[2] + rise + 2.0 * screen + 1.0)
        if above.is_empty or not above.contains(Point(centre).buffer(min(r, diameter / 2.0))):
            continue
        if best is None or r > best[2]:
            best = (rise, centre, r)
        if r >= diameter / 2.0:
            break
    if best is None:
        return None
    rise, (cx, cy), r = best
    r = min(diameter / 2.0, r)
    if r < 1.0:
        return None
    low, top = shell.wall.bounding_box()[2] - 1.0, bb[2] + rise + screen + 1.0
    return (m3.Manifold.cylinder(top - low, r, r, 48).translate([cx, cy, low]),
            {"start": [float(cx), float(cy), float(low)], "axis": [0.0, 0.0, 1.0], "length": float(top - low),
             "radius": float(r)})


def _hull(shape, size, c, n, depth, outer_scale=1.0, u=None):
    """The convex prism of a cell at foot point `c` (on M) along normal `n`, its outline's x axis
    along `u` (default: `_frame`), reaching past M and M' (the clip to the layer makes its ends);
    its outer end is `outer_scale` times the full cross-section."""
    m3 = _require_manifold()
    outline = np.asarray(cellgeom.outline(shape, size, (0.0, 0.0), segments=24).exterior.coords)[:-1]
    u, v = _frame(n) if u is None else (u, np.cross(n, u))
    if isinstance(shape, cellgeom.Outline):
        return _prism(m3, outline, c, n, u, v, depth, outer_scale)
    ring = outline[:, :1] * u + outline[:, 1:2] * v
    outer = c + n * (depth + 0.5) + ring * outer_scale
    inner = c - n * 0.5 + ring * TAPER
    return m3.Manifold.hull_points(np.vstack([outer, inner]).astype(np.float64))


#: Turns (degrees) of an own outline tried for cells whose axis lies level.
TURNS = tuple(range(0, 360, 15))


def upright(outline, size, depth, needle_gauge=14, layer_height=0.2):
    """`outline` (cells.Outline) turned about its centre so the needle fits best into cells of
    `size` and `depth` mm whose axis lies level, the outline's +y up (as the spread placement
    orients them): a concave cross-section narrows somewhere (a star's points, a houndstooth's
    hooks), and a narrow part on top leaves the needle only a layer with too little of the cell
    below. Each turn's level cell is tried with the injection search; the one with the most liquid
    below its injection wins, the outline as drawn on a tie (within 2 %)."""
    from . import needle
    from .injection import Injection, find_injection, printed_layers

    m3 = _require_manifold()
    od = needle.outer_diameter(needle_gauge)
    n, c = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, size])
    u, v = _frame(n)
    layers = printed_layers(0.0, 2.0 * size, layer_height)
    box = m3.Manifold.cube([depth, 2.0 * size, 2.0 * size]).translate([0.0, -size, 0.0])
    best, chosen = -1.0, outline
    for turn in TURNS:
        shape = outline.turned(np.radians(turn))
        ring = np.asarray(shape.polygon(size).exterior.coords)[:-1]
        cell = _prism(m3, ring, c, n, u, v, depth, 1.0) ^ box  # from M to M' on a flat wall
        found = find_injection(cell, layers, od)
        fill = found.fill if isinstance(found, Injection) else 0.0
        if fill > best * 1.02:
            best, chosen = fill, shape
    return chosen


def _prism(m3, outline, c, n, u, v, depth, outer_scale):
    """`_hull` for an own outline, which may be concave (a star, a houndstooth): its cross-section
    extruded along `n` from 0.5 mm inside M (at TAPER) to 0.5 mm past M' (at `outer_scale`)."""
    section = m3.CrossSection([(outline * TAPER).tolist()])
    height = depth + 1.0
    prism = m3.Manifold.extrude(section, height, scale_top=(outer_scale / TAPER, outer_scale / TAPER))
    base = c - n * 0.5
    frame = np.column_stack([u, v, n, base])  # local x, y, z -> u, v, n; the origin onto `base`
    return prism.transform(frame.astype(np.float64))


def _clip(hull, solid):
    """A cell's hull clipped to `solid` (the layer, or a piece of it): the piece around its axis (a
    clip can cut off slivers elsewhere), thinned, or None."""
    pieces = parts(hull ^ solid)
    return _thin(max(pieces, key=lambda p: p.volume())) if pieces else None


def _thin(cell):
    return cell.simplify(CELL_TOLERANCE)


def _cells(placed, depth, outer, model):
    """The cells of every placed (c, n, shape, size, u): `_hull`s clipped to the layer between M
    (`model`) and M' (`outer`) (`_clip`). The hulls that touch no other are clipped in one
    intersection and split back apart (one boolean on the layer instead of one per cell); the rest
    one by one, within the layer's piece inside all of them. The layer itself is not made: M' cut
    to the hulls and then M taken away is the same solid, and the hulls' share of M' is small (on
    the bunny 0.4 s instead of 0.5 s)."""
    m3 = _require_manifold()
    hulls = [_hull(shp, sz, c, n, depth, u=u) for c, n, shp, sz, u in placed]
    boxes = np.array([h.bounding_box() for h in hulls])
    union = m3.Manifold.batch_boolean(hulls, m3.OpType.Add)
    # a hull that touches no other is a part of the union of its own, with its own box and volume
    alone = np.zeros(len(hulls), dtype=bool)
    for box, volume in zip(*part_boxes(union)):
        # (to within float32, in which the union's vertices come back)
        match = np.nonzero(np.all(np.abs(boxes - box) < 1e-3, axis=1))[0]
        if len(match) == 1 and abs(volume - hulls[match[0]].volume()) < 1e-4 * volume:
            alone[match[0]] = True
    pieces = {}
    if alone.any():
        clipped = (m3.Manifold.batch_boolean([hulls[i] for i in np.nonzero(alone)[0]], m3.OpType.Add) ^ outer) - model
        axes = np.array([c + n * depth / 2.0 for c, n, _, _, _ in placed])
        for piece in parts(clipped):
            bb = np.array(piece.bounding_box())
            inside = np.nonzero(alone & np.all(bb[:3] >= boxes[:, :3] - 1e-3, axis=1)
                                & np.all(bb[3:] <= boxes[:, 3:] + 1e-3, axis=1))[0]
            if not len(inside):
                continue
            owner = inside[np.argmin(np.linalg.norm(axes[inside] - (bb[:3] + bb[3:]) / 2.0, axis=1))]
            if owner not in pieces or piece.volume() > pieces[owner].volume():
                pieces[owner] = piece
    # the hulls that touch others, each clipped to the layer within all of them (one boolean on
    # the layer for all, then one small one each; hull ^ (layer ^ union) is hull ^ layer)
    touching = [i for i in range(len(hulls)) if not alone[i]]
    near = (m3.Manifold.batch_boolean([hulls[i] for i in touching], m3.OpType.Add) ^ outer) - model if touching else None
    return [_clip(hulls[i], near) if not alone[i] else _thin(pieces[i]) if i in pieces else None
            for i in range(len(hulls))]
