"""PrusaSlicer as a slicer for designs, with the paper's adjustments (as for CuraEngine in
`slicer`): speeds at 55 % of the machine's, walls and bridges at half of that, support only from
the build plate (never inside a closed cell), objects labelled (the engine registers the body by
its label), Marlin 2, ASCII G-code, no sequential printing. The bed comes from OctoPrint's printer
profile. No OctoPrint import: the plugin's SlicerPlugin methods call these functions.
"""

import math
import os
import re
import shutil
import subprocess

from geometry.schema import Field, coerce, plain_value

from ..jobs import children

#: A profile's own keys, one row each (the rest of PrusaSlicer's settings go in "extra").
ROWS = (
    # 0.04 mm: finer layers slice for many minutes and print for days
    Field("layer_height", 0.2, "float", 0.04, 1.0, "mm"),
    Field("first_layer_height", 0.2, "float", 0.04, 1.0, "mm"),
    # the machine's print speed before the paper's factor (an Ender 3 Pro's, as Cura has it)
    Field("print_speed", 50.0, "float", 1.0, 1000.0, "mm/s"),
    Field("speed_factor", 0.55, "float", 0.05, 2.0),
    Field("fill_density", 20.0, "float", 0.0, 100.0, "%"),
    Field("support_material", False, "bool"),
    Field("temperature", 200.0, "float", 0.0, 500.0, "°C"),
    Field("bed_temperature", 60.0, "float", 0.0, 200.0, "°C"),
    Field("retract_length", 5.0, "float", 0.0, 50.0, "mm"),  # a Bowden extruder's
    Field("gcode_flavor", "marlin2", "choice", choices=("marlin", "marlin2")),
)
DEFAULT_PROFILE = dict({f.key: f.default for f in ROWS}, extra={})
#: What the engine needs of the G-code: not to be changed by a profile's "extra".
FIXED = ("gcode_label_objects", "complete_objects", "binary_gcode", "support_material_buildplate_only",
         "bed_shape", "max_print_height", "output_filename_format", "post_process", "gcode_substitutions")
FLAVORS = ("marlin", "marlin2")
START_GCODE = ("G90\nM82\nG28 ; home all axes\nG1 Z5 F3000 ; lift nozzle\n"
               "M190 S[first_layer_bed_temperature]\nM109 S[first_layer_temperature]\nG92 E0")
END_GCODE = ("M104 S0 ; hotend off\nM140 S0 ; bed off\nM106 S0\nG91\nG1 Z10 F600\nG90\n"
             "G1 X{x0:g} Y{y1:g} F3000 ; present the print\nM84 X Y E")
_PROGRESS = re.compile(r"^(\d+) => ")
_VERSION = re.compile(r"PrusaSlicer-(\d+)\.(\d+)")
_KEY = re.compile(r"^[a-z][a-z0-9_]*$")


def find_executable(configured=None):
    """The PrusaSlicer command: `configured`, else prusa-slicer / PrusaSlicer on PATH, or None."""
    for candidate in (configured, "prusa-slicer", "PrusaSlicer"):
        if candidate:
            path = shutil.which(candidate)
            if path:
                return path
    return None


def version(executable, timeout=30):
    """(major, minor) from `--help`'s first line, or None when it does not say."""
    try:
        proc = subprocess.run([executable, "--help"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                              env=_env(), timeout=timeout)
    except (OSError, subprocess.SubprocessError):
        return None
    m = _VERSION.search(proc.stdout.decode("utf-8", "replace"))
    return (int(m.group(1)), int(m.group(2))) if m else None


def bed(printer_profile):
    """The bed outline (PrusaSlicer's bed_shape), its centre (x, y) and the height, from an
    OctoPrint printer profile's volume (mm; OctoPrint's 200 mm cube when it says nothing)."""
    volume = (printer_profile or {}).get("volume") or {}
    size = []
    for key in ("width", "depth", "height"):
        try:
            value = float(volume.get(key))
        except (TypeError, ValueError):
            value = 200.0
        size.append(value if math.isfinite(value) and 10 <= value <= 10000 else 200.0)
    w, d, h = size
    x0, y0 = (-w / 2, -d / 2) if volume.get("origin") == "center" else (0.0, 0.0)
    if volume.get("formFactor") == "circular":
        points = [(x0 + w / 2 + w / 2 * math.cos(a), y0 + d / 2 + d / 2 * math.sin(a))
                  for a in (2 * math.pi * i / 48 for i in range(48))]
    else:
        points = [(x0, y0), (x0 + w, y0), (x0 + w, y0 + d), (x0, y0 + d)]
    shape = ",".join("%gx%g" % (round(x, 3), round(y, 3)) for x, y in points)
    return shape, (x0 + w / 2, y0 + d / 2), h, (x0, y0 + d)


def config(profile, printer_profile=None, slicer_version=None):
    """PrusaSlicer's settings (key -> value) for `profile` (DEFAULT_PROFILE's keys and "extra")
    on the printer of `printer_profile`. Raises ValueError for a value that cannot be used."""
    given = dict(profile or {})
    p = {f.key: coerce(f, given.get(f.key, f.default), ValueError) for f in ROWS}
    p["extra"] = given.get("extra") or {}
    if not isinstance(p["extra"], dict):
        raise ValueError("extra must be a mapping of PrusaSlicer settings")
    speed = p["print_speed"] * p["speed_factor"]
    layer = p["layer_height"]
    flavor = p["gcode_flavor"]
    shape, _, height, (x0, y1) = bed(printer_profile)
    nozzle = 0.4
    extruders = (printer_profile or {}).get("extruder") or {}
    try:
        if 0.1 <= float(extruders.get("nozzleDiameter")) <= 2:
            nozzle = float(extruders.get("nozzleDiameter"))
    except (TypeError, ValueError):
        pass
    half = round(speed / 2, 3)
    values = {
        "layer_height": layer,
        "first_layer_height": p["first_layer_height"],
        "perimeter_speed": half, "external_perimeter_speed": half, "small_perimeter_speed": half,
        "infill_speed": round(speed, 3), "solid_infill_speed": round(speed, 3), "top_solid_infill_speed": half,
        "gap_fill_speed": half, "bridge_speed": half, "support_material_speed": half,
        "first_layer_speed": round(30 * p["speed_factor"], 3),
        "fill_density": "%g%%" % p["fill_density"],
        "support_material": 1 if p["support_material"] else 0,
        "temperature": p["temperature"], "first_layer_temperature": p["temperature"],
        "bed_temperature": p["bed_temperature"], "first_layer_bed_temperature": p["bed_temperature"],
        "retract_length": p["retract_length"],
        "gcode_flavor": flavor,
        # M73 P<percent> R<minutes left>: the printer's display shows the time left, and the
        # engine reads the print clock per layer from it (the purge scaled by idle time)
        "remaining_times": 1,
        "nozzle_diameter": nozzle,
        "start_gcode": START_GCODE,
        "end_gcode": END_GCODE.format(x0=round(x0, 3), y1=round(y1, 3)),
    }
    for key, value in (p.get("extra") or {}).items():
        if not isinstance(key, str) or not _KEY.match(key):
            raise ValueError("%r is not a PrusaSlicer setting name" % (key,))
        if key in FIXED:
            raise ValueError("%s is set by the plugin (the injection needs it as it is)" % key)
        if key == "gcode_flavor" and str(value) not in FLAVORS:
            raise ValueError("gcode_flavor must be one of %s" % ", ".join(FLAVORS))
        value = plain_value(key, value, ValueError)
        values[key] = int(value) if isinstance(value, bool) else value
    if str(values.get("use_relative_e_distances", 0)) in ("1", "true") and "layer_gcode" not in values:
        values["layer_gcode"] = "G92 E0"  # PrusaSlicer requires it with relative E (and refuses it without)
    # labels as PrusaSlicer 2.5 writes them for OctoPrint; 2.6 made the option a choice
    values["gcode_label_objects"] = "octoprint" if slicer_version and slicer_version >= (2, 6) else 1
    values["complete_objects"] = 0
    values["binary_gcode"] = 0  # 2.7+ (older versions skip keys they do not know)
    values["support_material_buildplate_only"] = 1
    values["bed_shape"] = shape
    values["max_print_height"] = height
    return values


def write_ini(values, path):
    """Write `values` as a PrusaSlicer config file (strings escaped as PrusaSlicer does)."""
    with open(path, "w", encoding="utf-8") as f:
        for key, value in values.items():
            text = str(value).replace("\\", "\\\\").replace("\r", "").replace("\n", "\\n")
            f.write("%s = %s\n" % (key, text))


def command(executable, ini, model, out, center):
    """The PrusaSlicer command line slicing `model` into `out` with the settings file `ini`,
    the object centred at `center` (x, y)."""
    return [executable, "--loglevel", "1", "--load", ini, "--center", "%g,%g" % tuple(round(c, 3) for c in center),
            "--export-gcode", "--output", out, model]


def _env():
    return dict(os.environ, LANG="C.UTF-8", LC_ALL="C.UTF-8")


def run(cmd, on_progress=None, register=None, timeout=None, memory=None):
    """Run PrusaSlicer (at a lower priority, within `memory` bytes of address space, killed after
    `timeout` s); report progress 0..1; `register(proc)` lets the caller cancel. Returns the return
    code and the tail of its output (its last line says why, when it was stopped)."""
    proc = children.start(cmd, memory, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    if register:
        register(proc)
    tail, done = [], 0
    with children.deadline(proc, timeout) as expired:
        for line in proc.stdout:
            m = _PROGRESS.match(line)
            if m:
                # its steps are not reported in order (70 "infilling" before 30 "preparing infill")
                done = max(done, min(int(m.group(1)), 100))
                if on_progress:
                    on_progress(done / 100.0)
            elif line.strip():
                tail = (tail + [line.rstrip()])[-20:]
        proc.wait()
    if expired.is_set():
        tail.append("it took longer than %g s (setting slicer.timeout)" % timeout)
    return proc.returncode, "\n".join(tail)
