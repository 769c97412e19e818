"""A model -> a printable magnetophoretic body with closed cells.

Steps: the shell (`shell`); cell centres over M, spread evenly or on a lattice (`placement`);
per cell a convex solid from the cross-section on M' (outer end) to a tapered copy on M (inner
end), clipped to the layer between M and M'; pairs closer than the minimum wall are resolved by
tapering the outer end, then shrinking, then dropping a cell; the body is the wall minus the
cells, checked by its volume.
"""

import numpy as np

from . import cells as cellgeom
from .meshes import _require_manifold, parts, to_manifold, to_trimesh
from .placement import _frame, place_cells
from .sdf import SignedDistance
from .shell import make_shell
from .spacing import STEPS, resolve

#: Inner end of a cell relative to its outer end (cells converge on convex regions).
TAPER = 0.6
#: How far (mm) a cell's surface may move when its triangles are thinned: its inner end carries
#: the model's own triangulation, which the slicer would otherwise get in full.
CELL_TOLERANCE = 0.01


def make_design(mesh, shape="hexagon", size=4.0, gap=1.0, depth=4.0, screen=0.6, needle_gauge=14, grid=1.0,
                min_wall=cellgeom.MIN_WALL, seed=0, access=10.0, dump_tray=True, progress=None, region=None,
                fine=None, layer_height=0.2, layout="spread"):
    """Build the body and cells of a display from a closed mesh (trimesh.Trimesh, mm, on the bed).

    `region` limits the cells to part of the surface and `fine` gives part of it smaller cells
    (see `place_cells`); the shell covers the whole model either way. A cell too close to a
    neighbour is tapered at its outer end, then shrunk, but only into a shape that stays injectable
    with the needle at layers of `layer_height` mm; otherwise it is dropped.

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
    say("shell")
    surface = SignedDistance(mesh)  # one for the placement and the offsets
    # the cells are placed first: M' is refined only where their outer ends will be
    placed = place_cells(mesh, shape, size, gap, region=region, fine=fine, seed=seed, depth=depth, layout=layout,
                         surface=surface)
    if not placed:
        raise cellgeom.CellBoundsError("no cell fits the selected region")
    largest = max(p[3] for p in placed)
    ends = np.array([c + n * depth for c, n, _, _, _ in placed])
    shell = make_shell(mesh, depth=depth, screen=screen, grid=grid, surface=surface,
                       cells=(ends, largest + 2.0 * grid))
    say("cells")
    model = to_manifold(mesh)
    layer = shell.outer - model  # where cells may be: between M and M'
    spacing = largest + gap
    from . import needle
    from .injection import injectable as injectable_at, printed_layers

    # layers as a slicer will print them once the body stands on the bed (its lowest point is the
    # outer screen's)
    box = shell.wall.bounding_box()
    layers = printed_layers(box[2], box[5], layer_height)
    od = needle.outer_diameter(needle_gauge)

    def injectable(cell):
        return injectable_at(cell, layers, od) is True

    solids, fixes, dropped, tapered = [], 0, 0, 0
    why = {"outside the wall": 0, "too close": 0, "access opening": 0, "buried": 0}
    if shell.overlap:
        # parts of the model overlap: a cell on a face buried in another part would be a pocket
        # inside the print, so cells whose foot lies inside the model are left out
        from .winding import point_winding

        feet = np.array([c + n * min(0.3, depth / 4.0) for c, n, _, _, _ in placed])
        buried = point_winding(surface.v, surface.f, feet) > 0
        why["buried"] = int(buried.sum())
        dropped += why["buried"]
        placed = [p for p, b in zip(placed, buried) if not b]
        if not placed:
            raise cellgeom.CellBoundsError("no cell fits the selected region")
    for (c, n, shp, sz, u), cell in zip(placed, _cells(placed, depth, layer)):
        if cell is None or cell.volume() <= 1e-6:
            dropped += 1
            why["outside the wall"] += 1
            continue
        solids.append((c, n, cell, shp, sz, u))
    # neighbours closer than the minimum wall: taper, then shrink the later cell about its axis, then drop it
    solids_kept = {}  # index in `solids` -> the cell as kept (maybe shrunk); absent if dropped
    from scipy.spatial import cKDTree

    tree = cKDTree(np.array([x[0] for x in solids]))
    radius = 2.0 * spacing + min_wall
    near = {}

    def attempt(i, step):
        c, n, whole, shp, sz, u = solids[i]
        if i not in near:
            near[i] = [j for j in tree.query_ball_point(c, radius) if j < i]
        # (a smaller cell lies within the hull of the whole one: clipped to that cell, not the layer)
        candidate = whole if step == STEPS[0] else _clip(_hull(shp, sz * step[0], c, n, depth, step[1], u), whole)
        if candidate is None:
            return None
        if not all(kept is None or candidate.min_gap(kept, min_wall) >= min_wall
                   for kept in (solids_kept.get(j) for j in near[i])):
            return False
        if step != STEPS[0] and not injectable(candidate):
            return False  # a fix that leaves the cell empty is no fix: try the next, or drop it
        if candidate.volume() > 1e-6:
            solids_kept[i] = candidate
        return True

    chosen = resolve(len(solids), attempt)
    shrunk = {i for i, step in enumerate(chosen) if step not in (None, STEPS[0])}
    fixes = len(shrunk)
    tapered = sum(1 for i in shrunk if chosen[i][0] == 1.0)
    dropped += len(solids) - len(solids_kept)
    why["too close"] += len(solids) - len(solids_kept)
    kept = [(x[0], x[1], solids_kept[i], i in shrunk) for i, x in enumerate(solids) if i in solids_kept]
    wall = shell.wall
    if access > 0:
        # an opening through the base into the hollow, for the erasing magnet; cells it would cut go
        hole = _access_hole(shell, model, access)
        if hole is not None:
            wall = wall - hole
            before = len(kept)
            kept = [k for k in kept if (k[2] ^ hole).volume() <= 1e-9]
            dropped += before - len(kept)
            why["access opening"] += before - len(kept)
    say("body")
    cells = [k[2] for k in kept]
    body = m3.Manifold.batch_boolean([wall] + cells, m3.OpType.Subtract)
    expected = wall.volume() - sum(c.volume() for c in cells)
    checks = {"volume_error_mm3": float(body.volume() - expected), "status": body.status().name,
              "cavities": len(cells)}
    # stand the body on the bed (the outer screen reaches below the model)
    bb = body.bounding_box()
    shift = [0.0, 0.0, -bb[2]]
    body = body.translate(shift)
    cells = [c.translate(shift) for c in cells]
    model_bounds = np.array([bb[:3], bb[3:]]) + np.array(shift)
    dump = None
    if dump_tray:
        from .panel import TRAY_GAP, TRAY_SIZE, tray

        height = float(model_bounds[1][2])
        t, dump = tray(float(model_bounds[0][0]), float(model_bounds[0][1]) - TRAY_GAP - TRAY_SIZE, height)
        body = body + t
    out = [(i, to_trimesh(cell), tuple(float(v) for v in k[1])) for i, (k, cell) in enumerate(zip(kept, cells))]
    adjusted = [i for i, k in enumerate(kept) if k[3]]
    warnings = []
    worst = max(shell.deviation["wall"]["max"], shell.deviation["outer"]["max"])
    thinnest = min(shell.deviation["screens"].values())
    if shell.overlap:
        warnings.append("parts of the model overlap (its surface passes through itself): the shell follows their "
                        "outer surface, %d cells on buried faces were left out, and the hollow keeps a wall around "
                        "the buried faces" % why["buried"])
    if worst > screen / 2.0:
        # either the grid is too coarse or parts of the model overlap (the inner offset keeps its
        # distance to the buried faces)
        warnings.append("the shell deviates up to %.2f mm from the requested offsets (99 %% within %.2f mm): use a "
                        "finer grid, or repair self-intersections of the model" % (worst, shell.deviation["wall"]["p99"]))
    elif thinnest < 0.9 * screen:
        # flat faces cut the creases of the offsets (where two parts of the model are equally near)
        warnings.append("the thinnest screen is %.2f mm (asked: %.2f mm), in creases of the offsets; a finer grid "
                        "(--grid) makes it thicker" % (thinnest, screen))
    info = {"shell": shell.deviation, "fixes": fixes, "tapered": tapered, "adjusted": adjusted, "dropped": dropped,
            "dropped_why": why, "checks": checks, "grid": grid,
            "dump": dump, "model_bounds": model_bounds.tolist(), "warnings": warnings, "shift": shift}
    return to_trimesh(body), out, info


def _access_hole(shell, model, diameter):
    """A vertical cylinder from below the body into the model's inside, at the widest point of the
    model's footprint, or None when the model has no room for it."""
    from .injection import inscribed_circle
    from .meshes import section_polygons

    m3 = _require_manifold()
    bb = model.bounding_box()
    section = section_polygons(model, bb[2] + 0.3)
    if section.is_empty:
        return None
    inner = section.buffer(-(shell.grid + 1.0))  # stay clear of the screen
    if inner.is_empty:
        return None
    (cx, cy), r = inscribed_circle(inner if inner.geom_type == "Polygon" else max(inner.geoms, key=lambda g: g.area),
                                   0.05)
    r = min(diameter / 2.0, r)
    if r < 1.0:
        return None
    low = shell.wall.bounding_box()[2] - 1.0
    return m3.Manifold.cylinder(bb[2] + 2.0 - low, r, r, 48).translate([cx, cy, low])


def _hull(shape, size, c, n, depth, outer_scale=1.0, u=None):
    """The convex prism of a cell at foot point `c` (on M) along normal `n`, its outline's x axis
    along `u` (default: `_frame`), reaching past M and M' (the clip to the layer makes its ends);
    its outer end is `outer_scale` times the full cross-section."""
    m3 = _require_manifold()
    outline = np.asarray(cellgeom.outline(shape, size, (0.0, 0.0), segments=24).exterior.coords)[:-1]
    u, v = _frame(n) if u is None else (u, np.cross(n, u))
    ring = outline[:, :1] * u + outline[:, 1:2] * v
    outer = c + n * (depth + 0.5) + ring * outer_scale
    inner = c - n * 0.5 + ring * TAPER
    return m3.Manifold.hull_points(np.vstack([outer, inner]).astype(np.float64))


def _clip(hull, solid):
    """A cell's hull clipped to `solid` (the layer, or a piece of it): the piece around its axis (a
    clip can cut off slivers elsewhere), thinned, or None."""
    pieces = parts(hull ^ solid)
    return _thin(max(pieces, key=lambda p: p.volume())) if pieces else None


def _thin(cell):
    return cell.simplify(CELL_TOLERANCE)


def _cells(placed, depth, layer):
    """The cells of every placed (c, n, shape, size, u): `_hull`s clipped to the layer (`_clip`).
    The hulls that touch no other are clipped in one intersection and split back apart (one
    boolean on the layer instead of one per cell); the rest one by one, within the layer's piece
    inside all of them."""
    m3 = _require_manifold()
    hulls = [_hull(shp, sz, c, n, depth, u=u) for c, n, shp, sz, u in placed]
    boxes = np.array([h.bounding_box() for h in hulls])
    union = m3.Manifold.batch_boolean(hulls, m3.OpType.Add)
    # a hull that touches no other is a part of the union of its own, with its own box and volume
    alone = np.zeros(len(hulls), dtype=bool)
    for part in parts(union):
        # (to within float32, in which the union's vertices come back)
        match = np.nonzero(np.all(np.abs(boxes - np.array(part.bounding_box())) < 1e-3, axis=1))[0]
        if len(match) == 1 and abs(part.volume() - hulls[match[0]].volume()) < 1e-4 * part.volume():
            alone[match[0]] = True
    pieces = {}
    if alone.any():
        clipped = m3.Manifold.batch_boolean([hulls[i] for i in np.nonzero(alone)[0]], m3.OpType.Add) ^ layer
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
    near = layer ^ m3.Manifold.batch_boolean([hulls[i] for i in touching], m3.OpType.Add) if touching else None
    return [_clip(hulls[i], near) if not alone[i] else _thin(pieces[i]) if i in pieces else None
            for i in range(len(hulls))]
