"""One design job, as the CLI and the plugin's editor both run it: parameters in, bundle out.

`PARAMETERS` is the one description of a design's parameters (`schema.Field` rows: defaults, the
paper's bounds, units, a one-line help, the editor's label and hint); `check` turns what a user typed into typed, bounded values or a CellBoundsError
that names the parameter; `run` loads the model, builds the design and writes the bundle.
"""

import functools

from . import cells as cellgeom
from . import needle
from .panel import TRAY_SIDES
from .schema import N_, Field, coerce

#: Facing directions a region can select, as the editor and the CLI name them.
DIRECTIONS = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1),
              "-z": (0, 0, -1)}


def Param(key, default, lo=None, hi=None, step=None, unit="", help="", choices=None, kind=None, label="", hint="",
          off="never"):
    """A design parameter as a `schema.Field` (a number unless `choices` or `kind` say otherwise)."""
    kind = kind or ("choice" if choices else "float")
    return Field(key, default, kind, lo, hi, unit, help, tuple(choices or ()), step, label, hint, off)


PARAMETERS = (
    Param("model_size", 60.0, 10.0, 250.0, 1.0, "mm", "largest extent of the model after scaling (0: as stored)",
          off=0.0, label=N_("Model size"), hint=N_("Largest extent of the model after scaling")),
    Param("scale", 1.0, 0.001, 1000.0, None, "", "uniform scale applied first (25.4 for inches)"),
    Param("up", "z", choices=("z", "y"), help="the model's up axis (scans often use y)",
          label=N_("Up axis"), hint=N_("The model's up axis (scans often use Y)")),
    Param("rotate", None, kind="vector", unit="°", help="rotation about X, Y, Z"),
    Param("shape", "hexagon", choices=cellgeom.SHAPES + ("outline",),
          help="cross-section of the cells (outline: the own outline)",
          label=N_("Cell shape"), hint=N_("Cross-section of the cells (own outline: the SVG file's, under Own outline)")),
    Param("outline", None, kind="outline",
          help="an own cell cross-section for the shape 'outline' (of the design or of a painted region): its points "
               "(the command line reads them from an SVG file, --outline), scaled so the cell size is its smallest "
               "enclosing circle's diameter"),
    Param("paint", None, kind="paint",
          help="painted regions: the loaded model's triangles painted in PrusaSlicer's encoding ({\"faces\": n, "
               "\"codes\": {triangle: code}}); a 3MF painted in PrusaSlicer or OrcaSlicer brings its own"),
    Param("regions", None, kind="regions", choices=cellgeom.SHAPES + ("outline",),
          help="each painted region's cells: [{region: 0 (the unpainted surface) .. 15, name, cells: false for none, "
               "shape (outline: the own outline), size, gap, depth (at most the design's: the cell's bottom raised)}]; "
               "unset values are the design's"),
    Param("layout", "spread", choices=("spread", "grid"),
          help="an even spread over the whole model, or a lattice whose rows follow the surface",
          label=N_("Layout"), hint=N_("An even spread over the whole model, or a lattice whose rows follow the "
                                      "surface (squares in grids, hexagons tiled)")),
    Param("cell_size", 4.0, 0.5, 20.0, 0.1, "mm", "diameter / side / width across corners",
          label=N_("Cell size"), hint=N_("Diameter, side or width across corners; the opening must clear the needle "
                                         "and stay within 6.5 mm")),
    Param("gap", 1.0, cellgeom.MIN_WALL, 5.0, 0.1, "mm", "wall between neighbouring cells",
          label=N_("Gap"), hint=N_("Wall between neighbouring cells")),
    Param("depth", 4.0, 1.0, cellgeom.MAX_DEPTH, 0.1, "mm", "how far the powder travels; at most 5 mm",
          label=N_("Cell depth"), hint=N_("How far the powder travels; at most 5 mm")),
    Param("screen", 0.6, cellgeom.SCREEN_RANGE[0], cellgeom.SCREEN_RANGE[1], 0.05, "mm",
          "outer and inner screen: 2-3 layers seal the cells and stay clear",
          label=N_("Screens"), hint=N_("Outer and inner screen: 2-3 layers seal the cells and stay clear")),
    Param("access", 10.0, 0.0, 40.0, 1.0, "mm", "opening through the base for the erasing magnet (0: none)",
          label=N_("Access opening"), hint=N_("Opening through the base for the erasing magnet (0: none)")),
    Param("access_side", "base", choices=("base",) + tuple(DIRECTIONS),
          help="where the access opening goes: up through the base, or into the side facing one way (access_at "
               "picks a point instead)",
          label=N_("Opening at"), hint=N_("Where the eraser goes in: the base, or the side facing one way (a "
                                          "straight stick reaches what lies in line with it)")),
    Param("access_at", None, kind="vector", unit="mm",
          help="put the access opening at the surface point nearest this point of the placed model, along the "
               "surface's normal (default: up through the base)"),
    Param("eraser", 3.0, 1.0, 20.0, 0.5, "mm", "diameter of the erasing magnet, whose reach from inside is checked "
          "(0: no check)", off=0.0, label=N_("Eraser magnet"),
          hint=N_("Diameter of the magnet that erases from inside, through the access opening; the design says "
                  "which cells it reaches (0: no check)")),
    Param("stick", "straight", choices=("straight", "flexible"),
          help="the eraser's stick: straight (from below the opening, in a line) or flexible (any way the magnet fits)",
          label=N_("Eraser stick"), hint=N_("Straight: in a line through the access opening; flexible: any way the "
                                            "magnet fits")),
    Param("stick_length", 150.0, 10.0, 1000.0, 5.0, "mm", "length of the eraser's stick, from the body's underside",
          label=N_("Stick length"), hint=N_("From the body's underside to the magnet")),
    Param("stick_diameter", 3.0, 0.5, 20.0, 0.5, "mm", "thickness of the eraser's stick"),
    Param("erase_reach", 1.0, 0.0, 5.0, 0.1, "mm", "how close the magnet must come to a cell's inner screen to erase it"),
    Param("unerasable", "warn", choices=("warn", "drop"),
          help="cells the eraser cannot reach from inside: kept with a warning, or left out",
          label=N_("Cells out of the eraser's reach"), hint=N_("Kept with a warning, or left out of the design")),
    Param("region", "all", choices=("all",) + tuple(DIRECTIONS), kind="direction",
          help="cells everywhere or on surfaces facing one way",
          label=N_("Region"), hint=N_("Cells everywhere, or only on surfaces facing one way")),
    Param("region_angle", 60.0, 5.0, 90.0, 5.0, "°", "how far a surface may turn from that direction",
          label=N_("Region angle"), hint=N_("How far a surface may turn from that direction")),
    Param("region_box", None, kind="box", unit="mm", help="cells only inside this box of the placed model"),
    Param("fine_size", 0.0, 0.5, 20.0, 0.1, "mm", "smaller cells inside the fine region (0: off)", off=0.0,
          label=N_("Fine cell size"), hint=N_("Smaller cells in the fine region (0: off)")),
    Param("fine_shape", None, choices=(None,) + cellgeom.SHAPES, help="shape of the fine cells (default: the same)"),
    Param("fine_region", None, choices=(None,) + tuple(DIRECTIONS), kind="direction",
          help="surfaces facing this way get the fine cells",
          label=N_("Fine region"), hint=N_("Surfaces facing this way get the fine cells")),
    Param("fine_angle", 60.0, 5.0, 90.0, 5.0, "°", "how far a surface may turn from the fine direction",
          label=N_("Fine region angle"), hint=N_("How far a surface may turn from the fine direction")),
    Param("fine_box", None, kind="box", unit="mm", help="the fine cells inside this box of the placed model"),
    Param("dump_tray", True, kind="bool", help="print a tray beside the model for the needle's purges",
          label=N_("Dump tray"), hint=N_("Print a tray beside the model for the needle's purges")),
    Param("dump_side", "front", choices=TRAY_SIDES,
          help="where the dump tray stands beside the model: out of a side magnet's way, or on the side the blocks "
               "come from",
          label=N_("Dump tray side"), hint=N_("Where the tray stands beside the model: out of a side magnet's way "
                                              "(it hides the cells behind it), or on the side of the fork and the "
                                              "brush, which shortens every block's trip")),
    Param("grid", 1.0, 0.4, 2.0, 0.1, "mm", "offset grid spacing: the finest detail the shell follows (finer: slower)"),
)
#: What the choices read as in the editor (translated there).
CHOICE_TEXT = {
    "hexagon": N_("hexagon"), "square": N_("square"), "circle": N_("circle"), "z": N_("Z is up"),
    "y": N_("Y is up (scans)"), "spread": N_("even spread"), "grid": N_("lattice"), "all": N_("everywhere"),
    "+x": N_("facing +X"), "-x": N_("facing -X"), "+y": N_("facing +Y (back)"), "-y": N_("facing -Y (front)"),
    "+z": N_("facing up"), "-z": N_("facing down"), "straight": N_("straight"), "flexible": N_("flexible"),
    "front": N_("in front"), "back": N_("behind"), "left": N_("on the left"), "right": N_("on the right"),
    "warn": N_("kept, with a warning"), "drop": N_("left out"), "base": N_("the base"), "outline": N_("own outline"),
}
#: The parameters the editor shows, in its order (those with a label).
SHOWN = tuple(p.key for p in PARAMETERS if p.label)
BY_KEY = {p.key: p for p in PARAMETERS}


def size_bounds(shape, needle_gauge=14):
    """(smallest, largest) cell size in mm for `shape`: the opening must exceed the needle's outer
    diameter and the paper's 2.5 mm, and stay within 6.5 mm."""
    per_mm = cellgeom.opening(shape, 1.0)
    lo = max(cellgeom.MIN_OPENING, needle.outer_diameter(needle_gauge) + 0.05) / per_mm
    return round(lo + 0.005, 2), round(cellgeom.MAX_OPENING / per_mm - 0.005, 2)


def check_parameters(raw, needle_gauge=14):
    """Typed parameters from `raw` (a mapping; missing keys take defaults).

    Raises cells.CellBoundsError naming the parameter, its value and its bounds.
    """
    raw = dict(raw or {})
    raw.pop("needle_gauge", None)  # checked parameters carry it; the `needle_gauge` argument decides
    unknown = sorted(set(raw) - set(BY_KEY))
    if unknown:
        raise cellgeom.CellBoundsError("unknown design parameter %s" % ", ".join(map(repr, unknown)))
    out = {p.key: _value(p, raw.get(p.key, p.default)) for p in PARAMETERS}
    uses = out["shape"] == "outline" or any(r["shape"] == "outline" for r in out["regions"] if r["cells"])
    if uses and not out["outline"]:
        raise cellgeom.CellBoundsError("the cell shape 'outline' needs an own outline: an SVG file (--outline; in the "
                                       "editor under Own outline)")
    shape = cellgeom.Outline.from_points(out["outline"]) if out["shape"] == "outline" else out["shape"]
    cellgeom.check_bounds(shape, out["cell_size"], out["depth"], out["screen"], out["gap"], needle_gauge)
    if out["fine_size"]:
        if out["fine_region"] is None and out["fine_box"] is None:
            raise cellgeom.CellBoundsError("fine_size needs a fine region: fine_region (a direction) or fine_box")
        cellgeom.check_bounds(out["fine_shape"] or out["shape"], out["fine_size"], out["depth"], out["screen"],
                              out["gap"], needle_gauge)
        if out["fine_size"] >= out["cell_size"]:
            raise cellgeom.CellBoundsError("fine_size %.2f mm must be smaller than cell_size %.2f mm"
                                           % (out["fine_size"], out["cell_size"]))
    elif out["fine_region"] is not None or out["fine_box"] is not None:
        raise cellgeom.CellBoundsError("a fine region (fine_region / fine_box) needs fine_size (--fine-size)")
    for r in out["regions"]:
        if not r["cells"]:
            continue
        own = cellgeom.Outline.from_points(out["outline"]) if r["shape"] == "outline" else r["shape"] or shape
        try:
            cellgeom.check_bounds(own, r["size"] or out["cell_size"], r["depth"] or out["depth"], out["screen"],
                                  r["gap"] if r["gap"] is not None else out["gap"], needle_gauge)
            if r["depth"] is not None and not 1.0 <= r["depth"] <= out["depth"]:
                raise cellgeom.CellBoundsError("its cell depth %.2f mm must be 1 mm up to the design's %.2f mm (the "
                                               "shell is one offset of the model)" % (r["depth"], out["depth"]))
        except cellgeom.CellBoundsError as exc:
            raise cellgeom.CellBoundsError("region %s: %s" % (r["name"], exc)) from None
    if out["regions"] and out["fine_size"]:
        raise cellgeom.CellBoundsError("fine cells and painted regions do not go together: paint a fine region instead")
    out["needle_gauge"] = int(needle_gauge)
    return out


def shape_of(params, layer_height=0.2):
    """The cells' cross-section the checked `params` ask for: a shape's name, or a cells.Outline
    (turned so the needle fits it best: design.upright)."""
    if params["shape"] != "outline":
        return params["shape"]
    return outline_of(params, params["cell_size"], layer_height)


def outline_of(params, size, layer_height=0.2):
    """The checked `params`' own outline as cells of `size` mm take it (design.upright)."""
    return _upright(tuple(tuple(p) for p in params["outline"]), float(size), float(params["depth"]),
                    int(params.get("needle_gauge", 14)), float(layer_height))


@functools.lru_cache(maxsize=16)
def _upright(points, size, depth, gauge, layer_height):
    # (24 injection searches: kept, as a live preview asks again for every change of anything else)
    from .design import upright

    return upright(cellgeom.Outline.from_points(points), size, depth, gauge, layer_height)


def painting(params, mesh, shape=None, layer_height=0.2, cache=None):
    """(paint.Painted, [placement.Group]) of the painted regions for `mesh` (loaded by `load`),
    or None without a painting: the `paint` parameter's, else the one a painted 3MF brought. The
    unpainted surface is region 0 with the design's own cells (`shape`: shape_of's); a region
    whose settings say `cells: false` gets none; regions of the same settings share a group.
    `cache` (a dict the caller keeps with `mesh`) keeps the last painting read, by its content: a
    live editor changing a region's setting does not read the same painting again."""
    from .paint import Painted
    from .placement import Group

    regions = params.get("regions") or []
    if params.get("paint"):
        faces = params["paint"]["faces"]
        if faces != len(mesh.faces):
            raise cellgeom.CellBoundsError("the painting is of a model with %d triangles, this one has %d: load the "
                                           "model it was painted on, or paint it again" % (faces, len(mesh.faces)))
        key = None
        if cache is not None:
            import hashlib
            import json

            key = hashlib.sha256(json.dumps(params["paint"], sort_keys=True).encode()).hexdigest()
        painted = cache.get(key) if key is not None else None
        if painted is None:
            painted = Painted.from_codes(mesh.vertices, mesh.faces, params["paint"]["codes"])
            if key is not None:
                cache.clear()
                cache[key] = painted
    else:
        painted = mesh.metadata.get("painted")
    if painted is None:
        if regions:
            raise cellgeom.CellBoundsError("regions' settings need a painting: paint the model, or load a 3MF "
                                           "painted in PrusaSlicer or OrcaSlicer")
        return None
    if params.get("fine_size"):
        raise cellgeom.CellBoundsError("fine cells and painted regions do not go together: paint a fine region "
                                       "instead")
    shape = shape if shape is not None else shape_of(params, layer_height)
    own = {r["region"]: r for r in regions}
    groups = {}  # (shape's key, size, gap) -> [shape, regions]
    for number in [0] + painted.used:
        r = own.get(number, {})
        if not r.get("cells", True):
            continue
        size = r.get("size") or params["cell_size"]
        gap = r["gap"] if r.get("gap") is not None else params["gap"]
        shp = outline_of(params, size, layer_height) if r.get("shape") == "outline" else r.get("shape") or shape
        depth = r.get("depth") if r.get("depth") is not None and r.get("depth") < params["depth"] else None
        key = ("outline" if isinstance(shp, cellgeom.Outline) and r.get("shape") == "outline" else
               "own" if isinstance(shp, cellgeom.Outline) else shp, float(size), float(gap), depth)
        groups.setdefault(key, [shp, []])[1].append(number)
    if not groups:
        raise cellgeom.CellBoundsError("every region of the painting is set to have no cells")
    return painted, [Group(tuple(numbers), shp, key[1], key[2], key[3]) for key, (shp, numbers) in groups.items()]


def _value(p, value):
    return coerce(p, value, cellgeom.CellBoundsError)


def selections(params):
    """(region, fine) as `placement.place_cells` takes them, from checked parameters."""
    def spec(direction, angle, box):
        if direction in (None, "all") and box is None:
            return None
        d = DIRECTIONS.get(direction, direction) if isinstance(direction, str) else direction
        return {"direction": None if direction in (None, "all") else d, "angle": angle, "box": box}

    region = spec(params["region"], params["region_angle"], params["region_box"])
    fine = None
    if params["fine_size"]:
        fine = dict(spec(params["fine_region"], params["fine_angle"], params["fine_box"]),
                    size=params["fine_size"], shape=params["fine_shape"] or params["shape"])
    return region, fine


def load(path, params, max_faces=None):
    """(mesh, repairs) of the model at `path`, scaled and placed as `params` say; more triangles
    than `max_faces` (default: load.MAX_FACES) are refused."""
    from .load import MAX_FACES, load_model

    return load_model(path, scale=params["scale"], size=params["model_size"] or None, rotate=params["rotate"],
                      up=params["up"], max_faces=max_faces or MAX_FACES)


def run(mesh, params, out_dir, name, repairs=(), progress=None, model_name=None):
    """Design `mesh` (loaded by `load`) with checked `params`; write the bundle to `out_dir`.

    Returns (path of the .design.json, summary dict: cells, adjusted, dropped, liquid_ml, triangles,
    deviation_mm, warnings, repairs, shift (3,): how far the body was moved from the model's frame
    to stand on the bed, mm).
    """
    from .bundle import write_design
    from .design import make_design

    region, fine = selections(params)
    shape = shape_of(params)
    painted = painting(params, mesh, shape)
    body, cells, info = make_design(mesh, shape=shape, size=params["cell_size"], gap=params["gap"],
                                    depth=params["depth"], screen=params["screen"],
                                    needle_gauge=params["needle_gauge"], grid=params["grid"],
                                    access=params["access"], dump_tray=params["dump_tray"],
                                    dump_side=params["dump_side"], progress=progress,
                                    region=region, fine=fine, layout=params["layout"], eraser=eraser_of(params),
                                    unerasable=params["unerasable"], access_at=access_point(params, mesh),
                                    painted=painted)
    record = dict(params, kind="design", model=model_name or name, region_spec=region, fine_spec=fine,
                  repairs=list(repairs), shell_deviation=info["shell"], fixes=info["fixes"],
                  dropped=info["dropped"], adjusted=info["adjusted"], checks=info["checks"],
                  placed_shift=[float(v) for v in info["shift"]], opening=info["opening"], erase=info.get("erase"))
    if painted is not None:
        record["cell_regions"], summary_regions = _regions_of(painted[0], info["feet"], params)
        record["regions_found"] = summary_regions
    if progress:
        progress("writing")
    path = write_design(out_dir, name, body, cells, parameters=record, dump=info["dump"],
                        model_bounds=info["model_bounds"], warnings=list(repairs) + info["warnings"])
    summary = {"cells": len(cells), "adjusted": info["fixes"], "dropped": info["dropped"],
               "liquid_ml": round(sum(float(m.volume) for _, m, _ in cells) / 1000.0, 3),
               "triangles": int(len(body.faces)), "deviation_mm": round(info["shell"]["wall"]["max"], 3),
               "warnings": info["warnings"], "repairs": list(repairs), "shift": [float(v) for v in info["shift"]],
               "erase": {k: v for k, v in info["erase"].items() if k != "cells"} if info.get("erase") else None,
               "regions": record.get("regions_found")}
    return path, summary


def _regions_of(painted, feet, params):
    """([region number of each cell], [{region, name, cells, painted_mm2}] per painted region)."""
    import numpy as np

    number = painted.region_at(np.asarray(feet, dtype=np.float64).reshape(-1, 3)).tolist() if feet else []
    names = {r["region"]: r["name"] for r in params.get("regions") or ()}
    area = painted.areas
    found = [{"region": r, "name": names.get(r, "unpainted" if r == 0 else str(r)), "cells": number.count(r),
              "painted_mm2": round(float(area[painted.regions == r].sum()), 1)} for r in [0] + painted.used]
    return [int(n) for n in number], found


def access_point(params, mesh):
    """Where the checked `params` put the access opening ((3,) mm in the placed model's frame, for
    design.make_design's `access_at`), or None for the base: `access_at` as given, else for an
    `access_side` the point far out that way from the model's centre (the opening goes in at the
    surface point nearest it)."""
    if params.get("access_at") is not None:
        return params["access_at"]
    side = params.get("access_side", "base")
    if side in (None, "base"):
        return None
    import numpy as np

    lo, hi = np.asarray(mesh.bounds, dtype=np.float64)
    return ((lo + hi) / 2.0 + np.asarray(DIRECTIONS[side], dtype=np.float64) * 2.0 * float(np.max(hi - lo))).tolist()


def eraser_of(params):
    """The erase.Eraser the checked `params` describe, or None when the check is off."""
    from .erase import Eraser

    if not params["eraser"]:
        return None
    return Eraser(magnet=params["eraser"], stick=params["stick"], length=params["stick_length"],
                  stick_diameter=params["stick_diameter"], reach=params["erase_reach"])
