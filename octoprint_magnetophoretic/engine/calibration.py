"""Calibrating the injector on a real machine: what the firmware says of itself, the syringe's
steps by weighing, the needle's drop and offset by jogging to a printed target, and the wells that
bound what error is left. Pure functions of the settings and what the printer answered; G-code
through the same `Writer` and parts as the blocks. The plugin's `calibration` service sends it.

Units: mm, mm/s, ml, g; positions are the nozzle's, in printer coordinates.
"""

import math
import re
from dataclasses import dataclass, field

from geometry import needle

from .parts import fork, syringe
from .writer import Writer, num

#: The jog steps the wizard offers, mm.
JOG_STEPS = (0.02, 0.1, 0.5, 1.0)
#: The longest single jog, mm (a typo of 100 instead of 1.0 stays a refusal).
MAX_JOG = 10.0
#: Paper between the needle tip and the bed in the drop test, mm.
PAPER = 0.1
#: The wells' openings: the needle's outer diameter plus these margins, mm.
WELL_MARGINS = (1.0, 0.6, 0.4, 0.2)
#: The calibration prints: layer height, line width, layers of the target and of the wells.
LAYER = 0.2
LINE = 0.45
TARGET_LAYERS = 3
WELL_LAYERS = 10
#: Densities the weighing step knows, g/ml (the mixture's from the paper: oil and iron powder).
DENSITIES = {"water": 1.0, "mixture": 1.23}

_M92 = re.compile(r"\bM92\b(.*)", re.I)
_LIMIT = re.compile(r"\b(M20[134])\b(.*)", re.I)
_WORD = re.compile(r"\b([A-Z])(-?\d+(?:\.\d*)?)", re.I)
_COLD = re.compile(r"cold extrudes are (enabled|disabled)", re.I)
# Klipper's answer to SET_VELOCITY_LIMIT without parameters (over serial each line after "// ")
_KLIPPER_LIMIT = re.compile(r"\b(max_velocity|max_accel):\s*(\d+(?:\.\d*)?)")
#: What the firmware check sends: Marlin answers M115, M503 and M302; Klipper M115 and
#: SET_VELOCITY_LIMIT (its other limits are only in printer.cfg).
ASK = {"marlin": ("M115", "M503", "M302"), "klipper": ("M115", "SET_VELOCITY_LIMIT")}


class CalibrationError(ValueError):
    """A calibration step cannot go on with these values; the text says why, in the user's words."""


@dataclass
class Firmware:
    """What the printer said of itself (M115, M503 / M92, M302)."""
    name: str = ""                   # "Marlin 2.0.7", "Klipper v0.12.0", …
    flavor: str = ""                 # "marlin", "klipper" or "" (unknown)
    extruders: int = 0               # M115's EXTRUDER_COUNT, 0 when it does not say
    steps: dict = field(default_factory=dict)  # {tool: E steps per unit}; tool None: the shared E
    cold_extrusion: str = ""         # "enabled", "disabled" or "" (not asked or no answer)
    # M503's motion limits: {"M203": {axis: mm/s}, "M201": {axis: mm/s²}, "M204": {P/R/T: mm/s²}}
    # (the shared E's; a per-tool `M203 T1 E…` line is passed over); Klipper's SET_VELOCITY_LIMIT:
    # {"klipper": {"max_velocity": mm/s, "max_accel": mm/s²}}
    limits: dict = field(default_factory=dict)


def read_firmware(lines):
    """`Firmware` from the printer's answer lines (str) to M115, M503 and M302: Marlin's `M92`
    lines with or without `echo:`, extra axes (I J K U V W) and per-tool `M92 T1 E…` lines;
    Klipper's M115 and SET_VELOCITY_LIMIT. Lines that say nothing of these are passed over."""
    fw = Firmware()
    for raw in lines:
        line = str(raw).strip()
        if "FIRMWARE_NAME:" in line:
            name = line.split("FIRMWARE_NAME:", 1)[1]
            name = re.split(r"\s+[A-Z_]+:", name)[0].strip()
            version = re.search(r"FIRMWARE_VERSION:(\S+)", line)
            fw.name = (name + (" " + version.group(1) if version and version.group(1) not in name else ""))[:80]
            lower = name.lower()
            fw.flavor = "klipper" if "klipper" in lower else "marlin" if "marlin" in lower else ""
            count = re.search(r"EXTRUDER_COUNT:(\d+)", line)
            if count:
                fw.extruders = int(count.group(1))
        m = _M92.search(line.split(";")[0])
        if m:
            words = {k.upper(): float(v) for k, v in _WORD.findall(m.group(1))}
            if "E" in words:
                fw.steps[int(words["T"]) if "T" in words else None] = words["E"]
        m = _LIMIT.search(line.split(";")[0])
        if m:
            words = {k.upper(): float(v) for k, v in _WORD.findall(m.group(2))}
            if "T" not in words or m.group(1).upper() == "M204":
                fw.limits.setdefault(m.group(1).upper(), {}).update(words)
        cold = _COLD.search(line)
        if cold:
            fw.cold_extrusion = cold.group(1).lower()
        m = _KLIPPER_LIMIT.search(line)
        if m:
            fw.limits.setdefault("klipper", {})[m.group(1)] = float(m.group(2))
    return fw


#: The settings the firmware's motion limits give (`firmware_limits`), in the order a finding names them.
LIMIT_KEYS = ("firmware.max_speed_xy", "firmware.max_speed_z", "firmware.max_speed_e", "firmware.acceleration",
              "firmware.z_acceleration", "firmware.e_acceleration")


def firmware_limits(fw):
    """{setting: value} of the motion limits the firmware reported, the ones it said: Marlin's
    M203, M201 and M204; Klipper's toolhead velocity and acceleration (SET_VELOCITY_LIMIT)."""
    out = {}
    if fw.flavor == "klipper":
        told = fw.limits.get("klipper", {})
        if "max_velocity" in told:
            out["firmware.max_speed_xy"] = told["max_velocity"]
        if "max_accel" in told:
            out["firmware.acceleration"] = told["max_accel"]
    else:
        feed, accel, use = fw.limits.get("M203", {}), fw.limits.get("M201", {}), fw.limits.get("M204", {})
        if "X" in feed and "Y" in feed:
            out["firmware.max_speed_xy"] = min(feed["X"], feed["Y"])
        if "Z" in feed:
            out["firmware.max_speed_z"] = feed["Z"]
        if "E" in feed:
            out["firmware.max_speed_e"] = feed["E"]
        travel = use.get("T", use.get("P", use.get("S")))  # Marlin 1.x's M204 S: one for all moves
        xy = [accel[a] for a in ("X", "Y") if a in accel]
        if travel is not None or xy:
            out["firmware.acceleration"] = min(([travel] if travel is not None else []) + xy)
        if "Z" in accel:
            out["firmware.z_acceleration"] = accel["Z"]
        # a move of the extruder alone (the injector's): the retract acceleration, within E's maximum
        e_only = [v for v in (use.get("R"), accel.get("E")) if v is not None]
        if e_only:
            out["firmware.e_acceleration"] = min(e_only)
    # nothing the settings would refuse: a zero or absurd answer is left out
    return {k: v for k, v in out.items() if math.isfinite(v) and v > 0}


def limits_to_save(fw, settings):
    """{setting: value} of the motion limits the firmware reported that differ from `settings`."""
    if fw.flavor not in ("marlin", "klipper"):
        return {}
    return {k: v for k, v in firmware_limits(fw).items() if abs(v - settings[k]) > 1e-6}


@dataclass
class Finding:
    """One thing the firmware check looked at: `ok`, and in the user's words what was found and,
    when not ok, what to change and where ("printer" or "settings")."""
    what: str
    ok: bool
    text: str
    change: str = ""


def firmware_findings(fw, settings, profile_extruders):
    """[Finding] of `fw` against the settings and the printer profile's extruder count."""
    s = settings
    tool = s["injector.tool"]
    out = []
    flavor = s["firmware.flavor"]
    if not fw.flavor:
        out.append(Finding("firmware", False, "The printer did not name its firmware (M115).",
                           "printer: connect it, or check that it answers M115"))
    elif fw.flavor != flavor:
        out.append(Finding("firmware", False, "The printer runs %s; the settings write %s's G-code."
                           % (fw.name or fw.flavor, flavor.capitalize()),
                           "settings: Firmware → %s" % fw.flavor.capitalize()))
    else:
        out.append(Finding("firmware", True, "The printer runs %s, as the settings say." % (fw.name or fw.flavor)))
    need = tool + 1
    if fw.extruders and fw.extruders < need:
        out.append(Finding("extruders", False, "The firmware has %d extruder(s); the syringe is tool T%d."
                           % (fw.extruders, tool), "printer: build the firmware with EXTRUDERS %d" % need))
    elif fw.extruders:
        out.append(Finding("extruders", True, "The firmware has %d extruders." % fw.extruders))
    if profile_extruders < need:
        out.append(Finding("profile", False, "The printer profile has %d extruder(s); OctoPrint drops T%d."
                           % (profile_extruders, tool), "settings: the printer profile's extruders → %d" % need))
    else:
        out.append(Finding("profile", True, "The printer profile has %d extruders." % profile_extruders))
    asked = ASK.get(flavor, ())  # what the check sent: no finding on what it did not ask
    if fw.flavor == "marlin" and "M503" in asked and s["syringe.e_steps_mode"] == "per_tool":
        if tool in fw.steps:
            out.append(Finding("steps", True, "Steps are kept per tool (M92 T%d E%s)." % (tool, num(fw.steps[tool], 2))))
        elif fw.steps:
            out.append(Finding("steps", False, "The firmware keeps one E steps value for all tools.",
                               "printer: DISTINCT_E_FACTORS in Configuration.h, or settings: Steps mode → firmware"))
        else:
            out.append(Finding("steps", False, "The printer did not report its steps (M503 / M92).",
                               "printer: enable EEPROM_SETTINGS or M503"))
    if fw.flavor == "marlin" and "M302" in asked and s["injector.cold_extrusion"] == "block":
        if fw.cold_extrusion == "":
            out.append(Finding("cold", False, "The printer did not say whether it allows cold extrusion (M302).",
                               "printer: PREVENT_COLD_EXTRUSION must be built in so M302 P1 can lift it"))
        else:
            out.append(Finding("cold", True, "Cold extrusion can be switched (M302): now %s." % fw.cold_extrusion))
    limits = firmware_limits(fw)
    said = None  # what the firmware told of its limits
    if fw.flavor == "klipper" and not limits:
        out.append(Finding("limits", False, "The printer did not say its velocity limits (SET_VELOCITY_LIMIT).",
                           "settings: type printer.cfg's max_velocity and max_accel under Firmware"))
    elif fw.flavor == "klipper":
        said = ("Its toolhead limits: %s mm/s, %s mm/s² (SET_VELOCITY_LIMIT); Z's and the extruders' are only in "
                "printer.cfg (max_z_velocity, max_z_accel, max_extrude_only_velocity, max_extrude_only_accel): type "
                "them under Firmware." % tuple(num(limits.get(k, s[k]), 1) for k in ("firmware.max_speed_xy",
                                                                                   "firmware.acceleration")))
    elif fw.flavor == "marlin" and limits:
        said = "Its limits: X/Y %s mm/s, Z %s mm/s, E %s/s; travel acceleration %s, Z %s, E alone %s mm/s²." % tuple(
            num(limits.get(k, s[k]), 1) for k in LIMIT_KEYS)
    if said and limits_to_save(fw, s):
        out.append(Finding("limits", False, said + " The settings count the blocks' time with other limits.",
                           "settings: Save the firmware's limits below"))
    elif said:
        out.append(Finding("limits", True, said + " The settings count the blocks' time with them."))
    if fw.flavor == "marlin" and limits:
        z_max = limits.get("firmware.max_speed_z", s["firmware.max_speed_z"])
        if s["injector.z_speed"] > z_max + 1e-6:
            out.append(Finding("z_speed", True, "Blocks ask for Z at %s mm/s; the firmware moves Z at %s mm/s at most."
                               % (num(s["injector.z_speed"], 1), num(z_max, 1))))
    (x0, y0, _), (x1, y1, z1) = s.volume
    out.append(Finding("volume", True, "The printer profile's volume: X %s..%s, Y %s..%s, Z up to %s mm."
                       % (num(x0, 1), num(x1, 1), num(y0, 1), num(y1, 1), num(z1, 1))))
    return out


def steps_from_weighing(settings, nominal_ml, grams, liquid="water"):
    """The new `syringe.steps_per_ml` (steps/ml) after dispensing `nominal_ml` at the current value
    and weighing `grams` of `liquid` (DENSITIES). CalibrationError for readings that cannot be."""
    for name, value in (("the volume", nominal_ml), ("the weight", grams)):
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
            raise CalibrationError("%s must be a number above 0" % name)
    if liquid not in DENSITIES:
        raise CalibrationError("the liquid must be one of %s" % ", ".join(DENSITIES))
    dispensed = grams / DENSITIES[liquid]
    ratio = dispensed / nominal_ml
    if not 0.5 <= ratio <= 2.0:
        raise CalibrationError("%s g is %s ml, not near the %s ml asked: weigh again (tare the cup first), or "
                               "set the steps by hand" % (num(grams, 2), num(dispensed, 2), num(nominal_ml, 2)))
    return settings["syringe.steps_per_ml"] * nominal_ml / dispensed


def _writer(settings):
    return Writer(settings, label="calibration")


def dispense_lines(settings, ml):
    """The syringe selected, `ml` pushed at a third of the injection flow (steady for the scale),
    the syringe released: the weighing step's G-code."""
    if not 0 < ml <= settings["syringe.capacity_ml"]:
        raise CalibrationError("the volume must be above 0 and at most the syringe's %s ml"
                               % num(settings["syringe.capacity_ml"], 1))
    w = _writer(settings)
    syringe.select(w, settings)
    w.emit("M83")
    e = ml * 1000.0 / settings.ul_per_e_unit
    w.extrude(e, settings["syringe.inject_speed"] / 3.0 / settings.ul_per_e_unit)
    w.emit("M400")
    syringe.release(w, settings, 0)
    w.emit("M82")
    return w.lines


def go_to(settings, point, safe):
    """The absolute moves that bring the nozzle to `point` (x, y, z) from anywhere after homing:
    up to `safe` (mm), across, down. Refused outside the volume."""
    x, y, z = point
    for p in (point, (x, y, safe)):
        if not all(math.isfinite(v) for v in p) or not settings.contains(p):
            raise CalibrationError("X%s Y%s Z%s lies outside the printer's volume" % tuple(num(v, 2) for v in p))
    z_feed = num(settings["injector.z_speed"] * 60.0, 1)
    return ["G90", "G0 Z%s F%s" % (num(safe), z_feed),
            "G0 X%s Y%s F%s" % (num(x), num(y), num(settings["injector.travel_speed"] * 60.0, 1)),
            "G0 Z%s F%s" % (num(z), z_feed)]


def jog(settings, position, dx=0.0, dy=0.0, dz=0.0, floor=0.0):
    """(lines, new position) of a jog by (dx, dy, dz) mm from the nozzle's known `position`, as one
    absolute move to the new position (the same in both flavors, and a line lost or repeated
    cannot leave the printer in relative mode or add a step); refused beyond MAX_JOG, outside the
    volume or below `floor` (the lowest nozzle height this step allows, mm)."""
    steps = (dx, dy, dz)
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in steps):
        raise CalibrationError("a jog is three numbers (mm)")
    if any(abs(v) > MAX_JOG for v in steps):
        raise CalibrationError("a jog moves at most %s mm at once" % num(MAX_JOG, 1))
    if position is None:
        raise CalibrationError("the head's position is not known: start the step again")
    new = tuple(round(p + d, 4) for p, d in zip(position, steps))
    if not settings.contains(new):
        raise CalibrationError("that jog would leave the printer's volume")
    if new[2] < floor - 1e-9:
        raise CalibrationError("the nozzle would go below Z%s, where this step stops it" % num(floor, 2))
    words = ["G0"] + ["%s%s" % (a, num(v, 4)) for a, v, d in zip("XYZ", new, steps) if abs(d) > 1e-9]
    if len(words) == 1:
        return [], position
    speed = settings["injector.z_speed"] if abs(dz) > 1e-9 else 10.0
    return ["G90", " ".join(words) + " F%s" % num(speed * 60.0, 1)], new


def needle_lines(settings, down, z):
    """The fork's moves that lower (`down`) or raise the needle, run at nozzle height `z` (a safe
    one: the fork's own moves are absolute), through the same part the blocks use."""
    w = Writer(settings, z=z, label="calibration")
    w.emit("G90")
    (fork.down if down else fork.up)(w, settings)
    return w.lines


def drop_from_paper(nozzle_z):
    """The needle's drop (mm) when its tip drags on paper with the nozzle at `nozzle_z`."""
    return round(nozzle_z - PAPER, 3)


def offset_from_target(target, nozzle):
    """(`tip_offset_x`, `tip_offset_y`) when the lowered tip sits over the target's centre
    (`target` (x, y)) with the nozzle at `nozzle` (x, y): the tip is the nozzle plus the offset."""
    return round(target[0] - nozzle[0], 3), round(target[1] - nozzle[1], 3)


def wells(settings, centre):
    """The check plate's wells: [(x, y, opening diameter, margin)] in a row from `centre` (x, y),
    the needle's outer diameter plus each of WELL_MARGINS."""
    od = needle.outer_diameter(settings["injector.needle_gauge"])
    pitch = od + max(WELL_MARGINS) + 4 * LINE + 3.0
    x0 = centre[0] - pitch * (len(WELL_MARGINS) - 1) / 2.0
    return [(round(x0 + i * pitch, 3), float(centre[1]), round(od + m, 3), m) for i, m in enumerate(WELL_MARGINS)]


def _reachable(s, points, what):
    """CalibrationError unless the lowered needle tip can reach every point (x, y): the nozzle,
    at the tip's offset from it, stays inside the volume."""
    for x, y in points:
        if not s.contains((x - s["injector.tip_offset_x"], y - s["injector.tip_offset_y"], 0.0)):
            raise CalibrationError("the needle cannot reach %s at X%s Y%s with its offset: move the calibration "
                                   "target (Target X, Target Y)" % (what, num(x, 1), num(y, 1)))


def _e_per_mm(settings):
    d = settings["calibration.filament_diameter"]
    return LINE * LAYER / (math.pi * d * d / 4.0)


def _print_start(w, s):
    w.emit("M140 S%s" % num(s["calibration.bed_temp"], 0))
    w.emit("M104 S%s" % num(s["calibration.hotend_temp"], 0))
    w.emit("G28")
    w.x = w.y = w.z = None
    w.emit("M190 S%s" % num(s["calibration.bed_temp"], 0))
    w.emit("M109 S%s" % num(s["calibration.hotend_temp"], 0))
    w.emit("T0")
    w.emit("G90")
    w.emit("M83")
    w.emit("G92 E0")


def _path(w, s, points, z, e_mm):
    """One extruded polyline at height `z`: travel to its start, then lines."""
    (x, y), rest = points[0], points[1:]
    w.move(z=z + 0.4, speed=s["injector.z_speed"])
    w.move(x=x, y=y, speed=s["injector.travel_speed"])
    w.move(z=z, speed=s["injector.z_speed"])
    w.extrude(0.8, 25.0)  # unretract
    for px, py in rest:
        length = math.hypot(px - w.x, py - w.y)
        w.emit("G1 X%s Y%s E%s F%s" % (num(px), num(py), num(length * e_mm, 5), num(20.0 * 60.0, 1)), length / 20.0)
        w.x, w.y = px, py
    w.extrude(-0.8, 25.0)  # retract


def _ring(cx, cy, r, n=48):
    return [(cx + r * math.cos(2 * math.pi * k / n), cy + r * math.sin(2 * math.pi * k / n)) for k in range(n + 1)]


def _finish(w, s, top):
    w.move(z=min(top + 10.0, s.volume[1][2]), speed=s["injector.z_speed"])
    w.emit("M104 S0")
    w.emit("M82")


def target_lines(settings, centre):
    """The XY target printed by the plastic nozzle at `centre` (x, y): a cross of 20 mm and rings
    of 3 and 7 mm radius, TARGET_LAYERS layers. Refused where it does not fit the volume."""
    s = settings
    cx, cy = centre
    if not (s.contains((cx - 10, cy - 10, 0)) and s.contains((cx + 10, cy + 10, 0))):
        raise CalibrationError("the target at X%s Y%s does not fit on the bed" % (num(cx, 1), num(cy, 1)))
    _reachable(s, [(cx, cy)], "the target")
    w = _writer(s)
    _print_start(w, s)
    e_mm = _e_per_mm(s)
    for k in range(TARGET_LAYERS):
        z = round(LAYER * (k + 1), 3)
        _path(w, s, [(cx - 10, cy), (cx + 10, cy)], z, e_mm)
        _path(w, s, [(cx, cy - 10), (cx, cy + 10)], z, e_mm)
        for r in (3.0, 7.0):
            _path(w, s, _ring(cx, cy, r), z, e_mm)
    _finish(w, s, LAYER * TARGET_LAYERS)
    return w.lines


def wells_lines(settings, centre):
    """The check plate printed by the plastic nozzle: each of `wells` as a tube of two walls,
    WELL_LAYERS layers high, its opening the well's diameter."""
    s = settings
    found = wells(s, centre)
    for x, y, d, _ in found:
        if not (s.contains((x - d, y - d, 0)) and s.contains((x + d, y + d, 0))):
            raise CalibrationError("the wells at X%s Y%s do not fit on the bed" % (num(centre[0], 1), num(centre[1], 1)))
    _reachable(s, [(x, y) for x, y, _, _ in found], "the wells")
    w = _writer(s)
    _print_start(w, s)
    e_mm = _e_per_mm(s)
    for k in range(WELL_LAYERS):
        z = round(LAYER * (k + 1), 3)
        for x, y, d, _ in found:
            for wall in (0, 1):
                _path(w, s, _ring(x, y, d / 2.0 + LINE * (wall + 0.5)), z, e_mm)
    _finish(w, s, LAYER * WELL_LAYERS)
    return w.lines


def dip_lines(settings, well, depth=1.0):
    """The lowered needle into `well` (x, y, diameter, margin) at the saved offset: over it at a
    safe height, down until the tip is `depth` below the well's rim, a pause, back up. The needle
    must be down already (`needle_lines`)."""
    s = settings
    x, y, _, _ = well
    rim = LAYER * WELL_LAYERS
    safe = rim + s["injector.tip_drop"] + s["injector.travel_clearance"]
    nozzle = (x - s["injector.tip_offset_x"], y - s["injector.tip_offset_y"])
    low = rim - depth + s["injector.tip_drop"]
    for z in (safe, low):
        if not s.contains((nozzle[0], nozzle[1], z)):
            raise CalibrationError("the needle over the well at X%s Y%s puts the nozzle outside the printer's volume"
                                   % (num(x, 1), num(y, 1)))
    return ["G90", "G0 Z%s F%s" % (num(safe), num(s["injector.z_speed"] * 60, 1)),
            "G0 X%s Y%s F%s" % (num(nozzle[0]), num(nozzle[1]), num(s["injector.travel_speed"] * 60, 1)),
            "G0 Z%s F%s" % (num(low), num(s["injector.z_speed"] * 60 / 4.0, 1)), "G4 P1500",
            "G0 Z%s F%s" % (num(safe), num(s["injector.z_speed"] * 60, 1))]


def tolerance_from_wells(entered):
    """`injector.xy_tolerance` (mm) from the margins (mm) of the wells the needle entered without
    touching: half the smallest such margin bounds the offset's remaining error. CalibrationError
    when it entered none (the offset is off by more than half the widest margin)."""
    margins = [m for m in entered if m in WELL_MARGINS]
    if not margins:
        raise CalibrationError("the needle entered no well: calibrate the offset again")
    return round(min(margins) / 2.0, 3)
