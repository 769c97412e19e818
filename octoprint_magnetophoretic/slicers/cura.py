"""CuraEngine as a slicer for designs, with the paper's adjustments: print speed at 55 % of the
machine's default, bridge settings on, support only from the build plate (so never inside a
closed cell). No OctoPrint import: the plugin's SlicerPlugin methods call these functions.
"""

import datetime
import functools
import json
import os
import re
import shutil
import subprocess

from geometry.schema import Field, coerce, plain_value

from ..jobs import children

#: Where Cura's printer definitions are looked for (Debian's cura package, or ./dev's copy).
DEFINITION_DIRS = (
    os.environ.get("MAGNETOPHORETIC_CURA_DEFINITIONS", ""),
    "/usr/share/cura/resources",
    # where ./dev unpacks Debian's cura package, in the checkout this package runs from
    os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), ".cache", "cura",
                 "usr", "share", "cura", "resources"),
)

#: A profile's own keys, one row each (any other CuraEngine setting goes in "extra"); every value
#: a profile holds is checked by these rows (or, in "extra", by schema.plain_value) before a slice.
ROWS = (
    Field("machine", "creality_ender3pro", "text", help="Cura's printer definition"),
    # 0.04 mm: finer layers slice for many minutes and print for days
    Field("layer_height", 0.2, "float", 0.04, 1.0, "mm"),
    Field("speed_factor", 0.55, "float", 0.05, 2.0),
    Field("infill_sparse_density", 20, "int", 0, 100, "%"),
    Field("support_enable", False, "bool"),
    Field("adhesion_type", "skirt", "choice", choices=("skirt", "brim", "raft", "none")),
)
DEFAULT_PROFILE = dict({f.key: f.default for f in ROWS}, extra={})
#: What the engine needs of CuraEngine's G-code, or what would run code: not for "extra".
FIXED = ("machine_gcode_flavor", "support_type", "print_sequence", "machine_extruder_count")
# "Progress:<stage>:<done>:<total>\t<whole>%": each stage counts to its own total; <whole> is
# CuraEngine's own share of the whole slice (0..1, stages weighted by their usual time)
_PROGRESS = re.compile(r"Progress:[^:]*:(\d+):(\d+)(?:\s+([0-9.]+)%)?")
#: Cura's start/end G-code tokens: {setting} or {setting, extruder}
_TOKEN = re.compile(r"\{\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:,\s*([A-Za-z0-9_]+)\s*)?\}")
#: Tokens Cura's front end fills in besides settings (StartSliceJob's replacement tokens).
_ALIASES = {"print_bed_temperature": "material_bed_temperature", "print_temperature": "material_print_temperature",
            "travel_speed": "speed_travel"}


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


@functools.lru_cache(maxsize=8)
def _definition(path):
    with open(path, "r", encoding="utf-8") as f:
        return json.load(f)


def _defaults(node, out):
    for key, entry in (node or {}).items():
        if isinstance(entry, dict):
            if "default_value" in entry:
                out[key] = entry["default_value"]
            _defaults(entry.get("children"), out)
    return out


def machine_settings(definitions, machine):
    """Every setting's value as CuraEngine reads the definition `machine`: fdmprinter's defaults,
    then each descendant's overrides (a literal 'value', else 'default_value'; formulas are the
    front end's and are skipped). {key: value}."""
    chain, name = [], machine
    while name:
        data = _definition(os.path.join(definitions, "definitions", name + ".def.json"))
        chain.append(data)
        name = data.get("inherits")
    values = {}
    for data in reversed(chain):
        _defaults(data.get("settings"), values)
        for key, entry in (data.get("overrides") or {}).items():
            if not isinstance(entry, dict):
                continue
            if "default_value" in entry:
                values[key] = entry["default_value"]
            literal = entry.get("value")
            if isinstance(literal, (int, float)) and not isinstance(literal, bool):
                values[key] = literal
    return values


def _text(value):
    """A setting as Cura writes it into G-code (numbers without trailing zeros)."""
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, (int, float)):
        return ("%.6f" % value).rstrip("0").rstrip(".") if isinstance(value, float) else str(value)
    return str(value)


def expand(gcode, values, now=None):
    """Cura's front end's expansion of `{setting}` / `{setting, extruder}` tokens in start/end
    G-code (CuraEngine's command line leaves them as they are) from `values`. A token left in a
    command is a ValueError (the firmware would read it as something else); one in a comment stays."""
    now = now or datetime.datetime.now()
    extra = {"date": now.strftime("%d-%m-%Y"), "time": now.strftime("%H:%M:%S"), "day": now.strftime("%a"),
             "initial_extruder_nr": 0, "default_extruder_nr": 0}
    lines = []
    for line in str(gcode).split("\n"):
        command, sep, comment = line.partition(";")

        def fill(match, strict):
            key = _ALIASES.get(match.group(1), match.group(1))
            if key in values:
                return _text(values[key])
            if key in extra:
                return _text(extra[key])
            if strict:
                raise ValueError("the start/end G-code uses %s, which has no value here; give the G-code in the "
                                 "profile's extra settings" % match.group(0))
            return match.group(0)

        lines.append(_TOKEN.sub(lambda m: fill(m, True), command) + sep +
                     _TOKEN.sub(lambda m: fill(m, False), comment))
    return "\n".join(lines)


def machine_speed(definitions, machine):
    """The machine's default print speed, mm/s."""
    return machine_value(definitions, machine, "speed_print", 60.0)


def command(engine, definitions, profile, model, out):
    """The CuraEngine command line slicing `model` into `out` with `profile` (a dict)."""
    given = dict(profile or {})
    p = {f.key: coerce(f, given.get(f.key, f.default), ValueError) for f in ROWS}
    p["extra"] = given.get("extra") or {}
    if not isinstance(p["extra"], dict):
        raise ValueError("extra must be a mapping of CuraEngine settings")
    machine = p["machine"]
    if not re.match(r"^[A-Za-z0-9_.-]{1,100}$", str(machine)):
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
    for key, value in p["extra"].items():
        if not isinstance(key, str) or not re.match(r"^[a-z][a-z0-9_]{0,100}$", key):
            raise ValueError("%r is not a Cura setting name" % (key,))
        if key in FIXED:
            raise ValueError("%s is set by the plugin (the injection needs it as it is)" % key)
        values[key] = plain_value(key, value, ValueError)
    known = machine_settings(definitions, machine)
    known.update(values)
    for key in ("machine_start_gcode", "machine_end_gcode"):
        values[key] = expand(known.get(key, ""), known)
    cmd = [engine, "slice", "-v", "-p", "-j", definition]
    for key, value in values.items():
        cmd += ["-s", "%s=%s" % (key, str(value).lower() if isinstance(value, bool) else value)]
    cmd += ["-l", model, "-o", out]
    return cmd


def run(cmd, definitions, on_progress=None, register=None, timeout=None, memory=None):
    """Run CuraEngine (at a lower priority, within `memory` bytes of address space, killed after
    `timeout` s); report progress 0..1; `register(proc)` lets the caller cancel. Returns the return
    code and the tail of its log (its last line says why, when it was stopped)."""
    env = dict(os.environ, CURA_ENGINE_SEARCH_PATH=os.pathsep.join(
        [os.path.join(definitions, "definitions"), os.path.join(definitions, "extruders")]))
    proc = children.start(cmd, memory, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    if register:
        register(proc)
    tail = []
    with children.deadline(proc, timeout) as expired:
        for line in proc.stderr:
            m = _PROGRESS.search(line)
            if m and on_progress:
                done, total = int(m.group(1)), max(int(m.group(2)), 1)
                whole = float(m.group(3)) if m.group(3) else done / total
                on_progress(min(max(whole, 0.0), 1.0))
            tail = (tail + [line.rstrip()])[-20:]
        proc.wait()
    if expired.is_set():
        tail.append("it took longer than %g s (setting slicer.timeout)" % timeout)
    return proc.returncode, "\n".join(tail)
