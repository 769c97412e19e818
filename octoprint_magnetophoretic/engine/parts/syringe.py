"""The syringe on its lead screw, driven as tool `injector.tool`: µl become E units here.

Marlin: `T1 S1`, `M92 T1 E<steps/ml>`, `M302 P1` / `P0`. Klipper: the syringe is the extruder of
that index (`extruder1`), switched with ACTIVATE_EXTRUDER (or the printer's T0/T1 macros), its steps
set by SET_EXTRUDER_ROTATION_DISTANCE (not kept across restarts, so every block sends it); cold moves
are the printer.cfg's business (min_extrude_temp).
"""

from ..writer import TOOL_CHANGE_S, num


def _no_move(s):
    return " S1" if s["injector.no_move_tool_change"] else ""


def klipper_extruder(tool):
    """Klipper's name of the extruder of tool index `tool`: extruder, extruder1, extruder2..."""
    return "extruder" if tool == 0 else "extruder%d" % tool


def rotation_distance(s):
    """Klipper's rotation distance that makes one E unit one ml: microsteps per turn / steps per ml."""
    return s["firmware.klipper_steps_per_rotation"] / s["syringe.steps_per_ml"]


def tool_change(w, s, tool):
    if not s.klipper:
        w.emit("T%d%s" % (tool, _no_move(s)), TOOL_CHANGE_S)
    elif s["firmware.klipper_tool_change"] == "macros":
        w.emit("T%d" % tool, TOOL_CHANGE_S)
    else:
        w.emit("ACTIVATE_EXTRUDER EXTRUDER=%s" % klipper_extruder(tool), TOOL_CHANGE_S)


def set_steps(w, s):
    """Steps per E unit of the syringe tool, when the firmware keeps them per tool."""
    if s["syringe.e_steps_mode"] != "per_tool":
        return
    if s.klipper:
        w.emit("SET_EXTRUDER_ROTATION_DISTANCE EXTRUDER=%s DISTANCE=%s"
               % (klipper_extruder(s["injector.tool"]), num(rotation_distance(s), 6)))
    else:
        w.emit("M92 T%d E%s" % (s["injector.tool"], num(s["syringe.steps_per_ml"], 3)))


def select(w, s):
    """Make the syringe the active tool, with its steps, allowed to move although it has no heater."""
    tool_change(w, s, s["injector.tool"])
    set_steps(w, s)
    if s["injector.cold_extrusion"] == "block" and not s.klipper:
        w.emit("M302 P1")


def release(w, s, tool=0):
    """Cold-extrusion protection back on, then tool `tool` active again."""
    if s["injector.cold_extrusion"] == "block" and not s.klipper:
        w.emit("M302 P0")
    tool_change(w, s, tool)


def push(w, s, ul):
    """Dispense `ul` µl at the injection flow (relative E)."""
    w.extrude(ul / s.ul_per_e_unit, s["syringe.inject_speed"] / s.ul_per_e_unit)


def pull(w, s, ul):
    """Draw `ul` µl back at the retraction flow (relative E)."""
    w.extrude(-ul / s.ul_per_e_unit, s["syringe.retract_speed"] / s.ul_per_e_unit)


def inject(w, s, ul):
    """Put `ul` µl where the needle is: push it and the liquid retraction, dwell, pull back."""
    push(w, s, ul + s["syringe.retract_ul"])
    w.dwell(s["syringe.dwell_ms"])
    pull(w, s, s["syringe.retract_ul"])


def refill(w, s, next_block_ul):
    """Park the head and stop until the user has refilled the syringe."""
    capacity = num(s["syringe.capacity_ml"], 1)
    w.move(x=s["syringe.park_x"], y=s["syringe.park_y"], speed=s["injector.travel_speed"], why="park for refill")
    if not s.klipper:  # Klipper has M117 only with a display configured
        w.emit("M117 Refill syringe (%s ml)" % capacity)
    command = s["syringe.refill_command"]
    w.emit("M0 Refill the syringe to %s ml, then resume" % capacity if command == "M0" else command)
    w.mark("REFILL next_block_ml=%s" % num(next_block_ul / 1000.0, 3))
