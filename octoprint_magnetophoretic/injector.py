"""G-code of the injector outside injection blocks: injector mode, manual moves, print start and
the safe stop on cancel, pause and errors. Pure functions of the settings and the known state.
"""

from .engine.render import num, split_e


def _units(settings, ul):
    return ul / settings.ul_per_e_unit


def _flow(settings, ul_per_s):
    return num(ul_per_s / settings.ul_per_e_unit * 60.0, 4)


def mode_on(settings):
    """Injector mode: select the syringe tool, allow it to move cold, set its steps, relative E."""
    s = settings
    lines = []
    if s["injector.cold_extrusion"] == "block":
        lines.append("M302 P1")
    if s["syringe.e_steps_mode"] == "per_tool":
        lines.append("M92 T%d E%s" % (s["injector.tool"], num(s["syringe.steps_per_ml"], 3)))
    lines += ["T%d%s" % (s["injector.tool"], " S1" if s["injector.no_move_tool_change"] else ""), "M83"]
    return lines


def mode_off(settings):
    """Undo `mode_on`: back to the FDM tool, absolute E, cold-extrusion protection restored."""
    s = settings
    lines = ["T0%s" % (" S1" if s["injector.no_move_tool_change"] else ""), "M82", "G92 E0"]
    if s["injector.cold_extrusion"] == "block":
        lines.append("M302 P0")
    return lines


def dispense(settings, ul):
    """Push (ul > 0) or pull back (ul < 0) liquid; injector mode must be on."""
    s = settings
    speed = s["syringe.inject_speed"] if ul > 0 else s["syringe.retract_speed"]
    return _split(settings, _units(settings, ul), _flow(settings, speed))


def test_inject(settings, ul):
    """Inject `ul` at the current position the way a block does: volume + retraction, dwell, retract."""
    s = settings
    r = s["syringe.retract_ul"]
    lines = _split(settings, _units(settings, ul + r), _flow(settings, s["syringe.inject_speed"]))
    if s["syringe.dwell_ms"]:
        lines.append("G4 P%d" % s["syringe.dwell_ms"])
    lines += _split(settings, _units(settings, -r), _flow(settings, s["syringe.retract_speed"]))
    return lines


def needle(settings, down):
    """Rise so the lowered needle clears what is below, then the fork moves."""
    s = settings
    lift = s["injector.travel_clearance"] + s["injector.tip_drop"]
    snippet = s["injector.fork_down" if down else "injector.fork_up"]
    return ["G91", "G0 Z%s F%s" % (num(lift), num(s["injector.z_speed"] * 60, 1)), "G90"] + _snippet(snippet)


def print_start(settings):
    """Sent before the first line of a processed file: the FDM tool active, the injector's steps set."""
    s = settings
    lines = []
    if s["syringe.e_steps_mode"] == "per_tool":
        lines.append("M92 T%d E%s" % (s["injector.tool"], num(s["syringe.steps_per_ml"], 3)))
    lines.append("T0%s" % (" S1" if s["injector.no_move_tool_change"] else ""))
    return lines


def safe_stop(settings, needle_down, tool, park=True):
    """After a cancel or an error: pull liquid back, raise Z, raise the needle (only if it is down),
    back to the FDM tool, restore cold-extrusion protection, park clear of the print."""
    s = settings
    lines = []
    lift = s["injector.travel_clearance"] + s["injector.tip_drop"]
    if tool == s["injector.tool"] or needle_down:
        lines += ["M83"] + _split(settings, _units(settings, -s["syringe.retract_ul"]),
                                  _flow(settings, s["syringe.retract_speed"]))
    lines += ["G91", "G0 Z%s F%s" % (num(lift), num(s["injector.z_speed"] * 60, 1)), "G90"]
    if needle_down:
        lines += _snippet(s["injector.fork_up"])
    lines.append("T0%s" % (" S1" if s["injector.no_move_tool_change"] else ""))
    if s["injector.cold_extrusion"] == "block":
        lines.append("M302 P0")
    if park:
        lines.append("G0 X%s Y%s F%s" % (num(s["syringe.park_x"]), num(s["syringe.park_y"]),
                                         num(s["injector.travel_speed"] * 60, 1)))
    return lines


def pause(settings, needle_down):
    """On pause: pull liquid back and lift so the needle does not rest in a cell; undone by `resume`."""
    s = settings
    if not needle_down:
        return []
    lift = s["injector.travel_clearance"] + s["injector.tip_drop"]
    return (["M83"] + _split(settings, _units(settings, -s["syringe.retract_ul"]), _flow(settings, s["syringe.retract_speed"]))
            + ["G91", "G0 Z%s F%s" % (num(lift), num(s["injector.z_speed"] * 60, 1)), "G90"])


def resume(settings, needle_down):
    s = settings
    if not needle_down:
        return []
    lift = s["injector.travel_clearance"] + s["injector.tip_drop"]
    return ["G91", "G0 Z-%s F%s" % (num(lift), num(s["injector.z_speed"] * 60, 1)), "G90"]


def _split(settings, units, feed):
    return ["G1 E%s F%s" % (num(step, 5), feed) for step in split_e(units, settings["marlin.extrude_maxlength"])]


def _snippet(text):
    return [line.strip() for line in text.splitlines() if line.strip()]
