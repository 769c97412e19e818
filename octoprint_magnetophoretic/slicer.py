"""CuraEngine as a slicer for designs, with the paper's adjustments: print speed at 55 % of the
machine's default, bridge settings on, support only from the build plate (so never inside a
closed cell). No OctoPrint import: the plugin's SlicerPlugin methods call these functions.
"""

import json
import os
import re
import shutil
import subprocess

#: Where Cura's printer definitions are looked for (Debian's cura package, or ./dev's copy).
DEFINITION_DIRS = (
    os.environ.get("MAGNETOPHORETIC_CURA_DEFINITIONS", ""),
    "/usr/share/cura/resources",
    os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".cache", "cura", "usr", "share",
                 "cura", "resources"),
)

DEFAULT_PROFILE = {
    "machine": "creality_ender3pro",
    "layer_height": 0.2,
    "speed_factor": 0.55,
    "infill_sparse_density": 20,
    "support_enable": False,
    "adhesion_type": "skirt",
    "extra": {},
}
_PROGRESS = re.compile(r"Progress:[^:]*:(\d+):(\d+)")


def find_engine(configured=None):
    for candidate in (configured, "CuraEngine"):
        if candidate:
            path = shutil.which(candidate)
            if path:
                return path
    return None


def find_definitions(configured=None):
    for folder in (configured,) + DEFINITION_DIRS:
        if folder and os.path.isfile(os.path.join(folder, "definitions", "fdmprinter.def.json")):
            return folder
    return None


def machine_value(definitions, machine, key, fallback):
    """A machine definition's number for `key`, following its parents (a plain number in 'value'
    or 'default_value'; formulas are the front end's business and fall through to `fallback`)."""
    name = machine
    while name and name != "fdmprinter":
        path = os.path.join(definitions, "definitions", name + ".def.json")
        with open(path, "r", encoding="utf-8") as f:
            data = json.load(f)
        entry = data.get("overrides", {}).get(key, {})
        for field in ("value", "default_value"):
            value = entry.get(field)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                return float(value)
            if isinstance(value, str):
                try:
                    return float(value)
                except ValueError:
                    pass
        name = data.get("inherits")
    return fallback


def machine_speed(definitions, machine):
    """The machine's default print speed, mm/s."""
    return machine_value(definitions, machine, "speed_print", 60.0)


def command(engine, definitions, profile, model, out):
    """The CuraEngine command line slicing `model` into `out` with `profile` (a dict)."""
    p = dict(DEFAULT_PROFILE, **(profile or {}))
    machine = p["machine"]
    if not re.match(r"^[A-Za-z0-9_.-]+$", str(machine)):
        raise ValueError("machine %r is not a definition name" % machine)
    definition = os.path.join(definitions, "definitions", machine + ".def.json")
    if not os.path.isfile(definition):
        raise ValueError("no Cura definition %r in %s" % (machine, definitions))
    factor = float(p["speed_factor"])
    speed = machine_speed(definitions, machine) * factor
    first = machine_value(definitions, machine, "speed_layer_0", 30.0) * factor
    # CuraEngine's command line does not evaluate the definitions' formulas, so every speed that
    # Cura derives from speed_print is given here, as Cura's front end would compute it
    speeds = {"speed_print": speed, "speed_infill": speed, "speed_wall": speed / 2, "speed_wall_0": speed / 2,
              "speed_wall_x": speed / 2, "speed_topbottom": speed / 2, "speed_roofing": speed / 2,
              "speed_support": speed / 2, "speed_layer_0": first, "speed_print_layer_0": first,
              "skirt_brim_speed": first}
    values = {
        "layer_height": p["layer_height"],
        "bridge_settings_enabled": "true",
        "support_enable": "true" if p["support_enable"] else "false",
        "support_type": "buildplate",
        "infill_sparse_density": p["infill_sparse_density"],
        "adhesion_type": p["adhesion_type"],
    }
    values.update({k: round(v, 3) for k, v in speeds.items()})
    for key, value in (p.get("extra") or {}).items():
        if not re.match(r"^[a-z0-9_]+$", str(key)):
            raise ValueError("%r is not a Cura setting name" % key)
        values[key] = value
    cmd = [engine, "slice", "-v", "-p", "-j", definition]
    for key, value in values.items():
        cmd += ["-s", "%s=%s" % (key, str(value).lower() if isinstance(value, bool) else value)]
    cmd += ["-l", model, "-o", out]
    return cmd


def run(cmd, definitions, on_progress=None, register=None):
    """Run CuraEngine; report progress 0..1; `register(proc)` lets the caller cancel. Returns the
    return code and the tail of its log."""
    env = dict(os.environ, CURA_ENGINE_SEARCH_PATH=os.pathsep.join(
        [os.path.join(definitions, "definitions"), os.path.join(definitions, "extruders")]))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            errors="replace")
    if register:
        register(proc)
    tail = []
    for line in proc.stderr:
        m = _PROGRESS.search(line)
        if m and on_progress:
            done, total = int(m.group(1)), max(int(m.group(2)), 1)
            on_progress(min(done / total, 1.0))
        tail = (tail + [line.rstrip()])[-20:]
    proc.wait()
    return proc.returncode, "\n".join(tail)
