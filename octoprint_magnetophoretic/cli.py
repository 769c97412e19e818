"""The `magnetophoretic` command: the engine and the design back end without OctoPrint.

    magnetophoretic inject GCODE --design DESIGN -o OUT [--settings FILE] [--report REPORT.json]
    magnetophoretic design MODEL -o OUTDIR [--size 60 --up y --shape hexagon --cell-size 4 ...]
    magnetophoretic panel -o OUTDIR [--width 40 --height 40 --shape square --size 4 ...]
    magnetophoretic settings            # every setting with its default, unit and help, as YAML

Errors exit with status 2 and one line on stderr; no partial output file is left behind.
"""

import argparse
import json
import os
import sys


def main(argv=None):
    parser = argparse.ArgumentParser(prog="magnetophoretic", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("inject", help="add injection blocks to Cura G-code")
    p.add_argument("gcode")
    p.add_argument("--design", required=True, help="the .design.json written by 'design' or 'panel'")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--settings", help="YAML or JSON file with settings (same keys as the plugin)")
    p.add_argument("--firmware", choices=("marlin", "klipper"),
                   help="the printer's firmware (the setting firmware.flavor; default: the settings file's, else marlin)")
    p.add_argument("--report", help="write a JSON report here")
    p.add_argument("-q", "--quiet", action="store_true")

    p = sub.add_parser("draw", help="a drawing: the magnet on the head turns the picture's dark cells dark")
    p.add_argument("design", help="the .design.json of the printed part")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--image", help="a picture (PNG, JPEG, GIF, BMP, WebP); dark pixels become dark cells")
    what.add_argument("--test-picture", choices=("checkerboard", "letter", "gradient"))
    what.add_argument("--text", help="a line of text (at most 40 characters) set in Pillow's font")
    p.add_argument("--gcode", required=True, help="the G-code the part was printed from (sliced or processed)")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--settings", help="YAML or JSON file with settings (the magnet.* keys)")
    p.add_argument("--firmware", choices=("marlin", "klipper"))
    from .engine.draw import FIT

    for f in FIT:
        if f.kind == "bool":
            p.add_argument("--" + f.key.replace("_", "-"), action="store_true", help=f.help)
        else:
            p.add_argument("--" + f.key.replace("_", "-"), default=f.default,
                           help="%s (%g..%g%s, default %g)" % (f.help, f.lo, f.hi, " " + f.unit if f.unit else "", f.default))
    p.add_argument("--checker", type=int, default=7, help="squares per side of the test checkerboard")
    p.add_argument("--append", action="store_true",
                   help="write the print's G-code with the drawing after it (the part is drawn on once printed)")
    p.add_argument("--report", help="write a JSON report here")

    p = sub.add_parser("design", help="make a display design from a model (STL, OBJ, PLY, 3MF)")
    p.add_argument("model")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--name", help="base name of the files (default: the model's)")
    for flag, key in DESIGN_OPTIONS:
        # (the eraser check is on unless --eraser 0 turns it off)
        _option(p, flag, key, _field(key).default if key == "eraser" else "schema")
    p.add_argument("--outline", metavar="FILE.svg",
                   help="an own cell cross-section from an SVG file (its first closed shape) in place of --shape, "
                        "or for the regions with shape=outline; the cell size is then its enclosing circle's diameter "
                        "(samples/outlines: star, houndstooth)")
    p.add_argument("--paint", metavar="PAINT.json",
                   help="painted regions: a JSON file {\"faces\": n, \"codes\": {triangle: code}} of the loaded "
                        "model's triangles in PrusaSlicer's encoding (the editor saves one; a 3MF painted in "
                        "PrusaSlicer or OrcaSlicer brings its own)")
    p.add_argument("--region", metavar="N:SETTINGS", action="append", default=[], dest="regions",
                   help="a painted region's cells: N is its number (0: the unpainted surface, 1..15: the painted "
                        "colour or extruder), SETTINGS 'none' for no cells or a comma list of name=, shape= (or "
                        "outline), size=, gap=, depth= (at most --depth); e.g. --region 1:name=head,size=3 "
                        "--region 2:none")
    p.add_argument("--stick", metavar="straight|flexible[:LENGTH]", default="straight",
                   help="the eraser's stick: straight (in a line from below the opening) or flexible, and its "
                        "length in mm (default %g)" % _field("stick_length").default)
    _option(p, "--needle-gauge", "injector.needle_gauge")
    p.add_argument("--no-dump-tray", action="store_true", help="do not print the tray for the needle's purges")

    p = sub.add_parser("panel", help="make a flat test panel design (the paper's 40 x 40 mm samples)")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--name", default="panel")
    p.add_argument("--width", type=float, default=40.0)
    p.add_argument("--height", type=float, default=40.0)
    _cell_arguments(p, "square", "--size", 3.0)
    p.add_argument("--margin", type=float, default=2.0)

    sub.add_parser("settings", help="print every setting with its default")

    args = parser.parse_args(argv)
    from geometry.memory import return_freed_memory

    return_freed_memory()  # a design's freed arrays go back at once: a lower peak
    try:
        return {"inject": _inject, "draw": _draw, "design": _design, "panel": _panel,
                "settings": _settings}[args.command](args)
    except KeyboardInterrupt:
        _fail("interrupted")
    except (ValueError, OSError, ImportError) as exc:
        _fail(_one_line(exc))


#: The design's options: flag -> parameter; type, default, choices and help come from the
#: parameter's row (geometry.job.PARAMETERS). --size and --fine-size default to off.
DESIGN_OPTIONS = (
    ("--scale", "scale"), ("--size", "model_size"), ("--up", "up"), ("--rotate", "rotate"), ("--shape", "shape"),
    ("--cell-size", "cell_size"), ("--gap", "gap"), ("--depth", "depth"), ("--screen", "screen"),
    ("--layout", "layout"), ("--grid", "grid"), ("--access", "access"),
    ("--access-side", "access_side"), ("--access-at", "access_at"),
    ("--region-box", "region_box"), ("--region-dir", "region"), ("--region-angle", "region_angle"),
    ("--fine-box", "fine_box"), ("--fine-dir", "fine_region"), ("--fine-angle", "fine_angle"),
    ("--fine-size", "fine_size"), ("--fine-shape", "fine_shape"),
    ("--eraser", "eraser"), ("--stick-diameter", "stick_diameter"), ("--erase-reach", "erase_reach"),
    ("--unerasable", "unerasable"), ("--dump-side", "dump_side"),
)


def _field(key):
    from geometry import job

    from .engine.settings import BY_KEY

    return job.BY_KEY[key] if key in job.BY_KEY else BY_KEY[key]


def _option(p, flag, key, default="schema"):
    """An argparse option for the schema row `key` (a design parameter or an engine setting)."""
    field = _field(key)
    unit = " (%s)" % field.unit if field.unit and field.kind in ("float", "int", "box", "vector") else ""
    kw = {"dest": key.replace(".", "_"), "help": (field.help or field.key) + unit}
    if field.kind in ("vector", "direction"):  # the command line takes a direction as a vector
        kw.update(type=float, nargs=3, metavar=("X", "Y", "Z"))
    elif field.kind == "box":
        kw.update(type=float, nargs=6, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"))
    elif field.kind == "choice":
        kw.update(choices=[c for c in field.choices if c is not None])
    else:
        kw.update(type=int if field.kind == "int" else float, metavar={"mm": "MM", "°": "DEG"}.get(field.unit, "N"))
    if field.kind in ("float", "int", "choice"):
        kw["default"] = None if field.off != "never" or field.default is None else field.default
        if default != "schema":
            kw["default"] = default
    p.add_argument(flag, **kw)


def _cell_arguments(p, shape, size_flag, depth):
    """The cell options of `panel` (its own defaults; help and choices from the schema)."""
    _option(p, "--shape", "shape", shape)
    _option(p, size_flag, "cell_size")
    _option(p, "--gap", "gap")
    _option(p, "--depth", "depth", depth)
    _option(p, "--screen", "screen")
    _option(p, "--needle-gauge", "injector.needle_gauge")
    p.add_argument("--no-dump-tray", action="store_true", help="do not print the tray for the needle's purges")


def _draw(args):
    from geometry import picture
    from geometry.bundle import load_design

    from .engine.draw import FIT, check_fit, draw_file
    from .engine.settings import Settings, load_file

    settings = load_file(args.settings) if args.settings else Settings()
    if args.firmware:
        settings = Settings(dict(settings.as_flat(), **{"firmware.flavor": args.firmware}))
    fit = check_fit({f.key: getattr(args, f.key) for f in FIT})
    if not 1 <= args.checker <= 200:
        raise ValueError("--checker must be 1..200")
    design = load_design(args.design)
    darkness = picture.darkness_of(image=args.image, test_picture=args.test_picture, text=args.text, n=args.checker)
    if os.path.abspath(args.gcode) == os.path.abspath(args.output):
        raise ValueError("the output must not overwrite the G-code")
    report = draw_file(design, darkness, settings, args.gcode, args.output, append=args.append, **fit)
    if args.report:
        _write_json(args.report, report)
    print("%d of %d cells dark (%d facing the magnet, %d reachable; %d dark cells out of reach), %d s"
          % (report["drawn"], report["cells"], report["facing"], report["reachable"], report["dark_unreachable"],
             round(report["seconds"])))
    return 0


def _inject(args):
    from geometry.bundle import load_design

    from .engine import inject_file
    from .engine.settings import Settings, load_file

    settings = load_file(args.settings) if args.settings else Settings()
    if args.firmware:
        settings = Settings(dict(settings.as_flat(), **{"firmware.flavor": args.firmware}))
    design = load_design(args.design)
    if not os.path.isfile(args.gcode):
        raise OSError("no such G-code file: %s" % args.gcode)
    if os.path.abspath(args.gcode) == os.path.abspath(args.output):
        raise ValueError("the output must not overwrite the input file")
    report = inject_file(args.gcode, design, settings, args.output, progress=None if args.quiet else _progress)
    if not args.quiet:
        sys.stderr.write("\n")
    if args.report:
        _write_json(args.report, report)
    if report.get("already_processed"):
        print("already processed: %s copied unchanged" % args.gcode)
        return 0
    t = report["totals"]
    print("%d of %d cells injected in %d blocks, %.2f ml of liquid (%d refills), +%d min; %d not injectable"
          % (t["cells_injected"], t["cells"], t["blocks"], t["liquid_ml"], t["refills"],
             round(t["added_time_s"] / 60.0), t["cells_not_injectable"]))
    strategies = report.get("strategies") or {}
    for name, what in (("fewest_stops", "fewest stops"), ("highest", "the paper's rule (highest layers)")):
        if len(strategies) > 1 and name in strategies:
            s = strategies[name]
            print("  %s: %d blocks, +%d min, %.2f ml purged, cells filled %.0f-%.0f %% (mean %.0f %%)"
                  % (what, s["blocks"], round(s["added_time_s"] / 60.0), s["purge_ml"], 100 * (s["fill_min"] or 0),
                     100 * (s["fill_max"] or 0), 100 * (s["fill_mean"] or 0)))
    for item in report["not_injectable"]:
        print("  cell %d: %s" % (item["id"], item["reason"]))
    for warning in report["warnings"]:
        print("warning: %s" % warning)
    return 0


def _design(args):
    import time

    from geometry import job
    from geometry.bundle import safe_name

    start = time.time()

    def say(stage):
        sys.stderr.write("%6.1f s  %s\n" % (time.time() - start, stage))
        sys.stderr.flush()

    raw = {}
    for _, key in DESIGN_OPTIONS:
        value = getattr(args, key)
        field = job.BY_KEY[key]
        if field.kind == "box" and value:
            value = [value[:3], value[3:]]
        raw[key] = field.off if value is None and field.off != "never" else value
    raw["region"] = raw["region"] or "all"
    raw["dump_tray"] = not args.no_dump_tray
    if args.outline:
        from geometry.outline import read_svg

        with open(args.outline, "rb") as handle:
            raw["outline"] = [list(p) for p in read_svg(handle.read(), os.path.basename(args.outline)).points]
    if args.paint:
        with open(args.paint, "rb") as handle:
            data = handle.read(MAX_PAINT_FILE + 1)
        if len(data) > MAX_PAINT_FILE:
            raise ValueError("%s is larger than %d MB" % (args.paint, MAX_PAINT_FILE >> 20))
        try:
            raw["paint"] = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as exc:
            raise ValueError("%s is not a JSON painting: %s" % (args.paint, exc)) from None
    if args.regions:
        raw["regions"] = [_region_option(text) for text in args.regions]
    if args.outline and not any(r.get("shape") == "outline" for r in raw.get("regions") or ()):
        raw["shape"] = "outline"  # the design's cells take it, unless a painted region asks for it
    raw["stick"], _, length = args.stick.partition(":")
    if length:
        raw["stick_length"] = length
    params = job.check_parameters(raw, needle_gauge=args.injector_needle_gauge)
    say("loading %s" % args.model)
    mesh, repairs = job.load(args.model, params)
    for repair in repairs:
        say("  " + repair)
    name = args.name or safe_name(os.path.splitext(os.path.basename(args.model))[0])
    path, summary = job.run(mesh, params, args.output, name, repairs=repairs, progress=say,
                            model_name=os.path.basename(args.model))
    say("done")
    for warning in summary["warnings"]:
        print("warning: %s" % warning)
    print("%d cells (%d shrunk, %d dropped); body %d triangles; worst offset deviation %.2f mm; design %s"
          % (summary["cells"], summary["adjusted"], summary["dropped"], summary["triangles"],
             summary["deviation_mm"], path))
    for r in summary.get("regions") or ():
        print("region %s (%s): %d cells on %.0f mm²" % (r["region"], r["name"], r["cells"], r["painted_mm2"]))
    erase = summary.get("erase")
    if erase:
        why = "; ".join("%d %s" % (count, reason) for reason, count in sorted(erase["why"].items()))
        print("erasable from inside: %d of %d cells (%.0f %%)%s" % (erase["erasable"], summary["cells"],
                                                                     100.0 * erase["share"],
                                                                     ": not " + why if why else ""))
    return 0


#: Largest painting file the command line reads.
MAX_PAINT_FILE = 64 << 20


def _region_option(text):
    """One --region N:SETTINGS as a region's settings (job's `regions` rows check them)."""
    number, sep, rest = text.partition(":")
    if not sep:
        raise ValueError("--region %s: write N:SETTINGS, e.g. 1:size=3,shape=square or 2:none" % text)
    entry = {"region": number.strip()}
    for item in (i.strip() for i in rest.split(",") if i.strip()):
        if item == "none":
            entry["cells"] = False
            continue
        key, eq, value = item.partition("=")
        if not eq or key not in ("name", "shape", "size", "gap", "depth"):
            raise ValueError("--region %s: %r is not name=, shape=, size=, gap=, depth= or none" % (text, item))
        entry[key] = value
    return entry


def _panel(args):
    from geometry.bundle import write_design
    from geometry.panel import make_panel

    body, cells, info = make_panel(width=args.width, height=args.height, shape=args.shape, size=args.cell_size,
                                   gap=args.gap, depth=args.depth, screen=args.screen, margin=args.margin,
                                   needle_gauge=args.injector_needle_gauge, dump_tray=not args.no_dump_tray)
    path = write_design(args.output, args.name, body, cells, parameters=info["parameters"], dump=info["dump"],
                        model_bounds=info["model_bounds"])
    print("%d cells; body %s, design %s" % (len(cells), os.path.join(args.output, args.name + ".body.stl"), path))
    return 0


def _settings(args):
    from .engine.settings import TABLE

    for spec in TABLE:
        bounds = ""
        if spec.lo is not None:
            bounds = " [%s..%s]" % (spec.lo, spec.hi)
        elif spec.choices:
            bounds = " [%s]" % "|".join(spec.choices)
        print("# %s%s%s" % (spec.help, (" (%s)" % spec.unit) if spec.unit else "", bounds))
        print("%s: %s" % (spec.key, json.dumps(spec.default)))
    return 0


def _progress(fraction):
    sys.stderr.write("\rprocessing %3d %%" % round(100 * fraction))
    sys.stderr.flush()


def _write_json(path, data):
    from geometry.atomic import write_json

    write_json(path, data)


def _one_line(exc):
    return " ".join(str(exc).split()) or exc.__class__.__name__


def _fail(message):
    sys.stderr.write("\nmagnetophoretic: error: %s\n" % message)
    sys.exit(2)


if __name__ == "__main__":
    sys.exit(main())
