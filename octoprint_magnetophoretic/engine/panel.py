"""G-code of the injector outside injection blocks: injector mode, manual moves, print start and
the safe stop on cancel, pause and errors. Pure functions of the settings and the known state,
written by the same parts as the blocks (`engine.parts`) with the head's position unknown (so
lifts are relative and no ;MAGNETOPHORETIC marks are written).
"""

from .parts import fork, syringe
from .writer import Writer


def _run(settings, *phases):
    w = Writer(settings)
    for phase in phases:
        phase(w)
    return w.lines


def mode_on(settings):
    """Injector mode: select the syringe tool, allow it to move cold, set its steps, relative E."""
    return _run(settings, lambda w: syringe.select(w, settings), lambda w: w.emit("M83"))


def mode_off(settings):
    """Undo `mode_on`: cold-extrusion protection restored, back to the FDM tool, absolute E."""
    return _run(settings, lambda w: syringe.release(w, settings, 0), lambda w: (w.emit("M82"), w.emit("G92 E0")))


def dispense(settings, ul):
    """Push (ul > 0) or pull back (ul < 0) liquid; injector mode must be on."""
    if ul > 0:
        return _run(settings, lambda w: syringe.push(w, settings, ul))
    return _run(settings, lambda w: syringe.pull(w, settings, -ul))


def test_inject(settings, ul):
    """Inject `ul` at the current position the way a block does: volume + retraction, dwell, retract."""
    return _run(settings, lambda w: syringe.inject(w, settings, ul))


def needle(settings, down):
    """Rise so the lowered needle clears what is below, then the fork moves."""
    return _run(settings, lambda w: w.lift(fork.lift(settings), settings["injector.z_speed"]),
                lambda w: (fork.down if down else fork.up)(w, settings))


def print_start(settings):
    """Sent before the first line of a processed file: the injector's steps set, cold-extrusion
    protection on, the FDM tool active."""
    return _run(settings, lambda w: syringe.set_steps(w, settings), lambda w: syringe.release(w, settings, 0))


def safe_stop(settings, needle_down, tool, park=True):
    """After a cancel or an error: pull liquid back, raise Z, raise the needle (only if it is down),
    restore cold-extrusion protection, back to the FDM tool, park clear of the print."""
    s = settings
    phases = []
    if tool == s["injector.tool"] or needle_down:
        phases += [lambda w: w.emit("M83"), lambda w: syringe.pull(w, s, s["syringe.retract_ul"])]
    phases.append(lambda w: w.lift(fork.lift(s), s["injector.z_speed"]))
    if needle_down:
        phases.append(lambda w: fork.up(w, s))
    phases.append(lambda w: syringe.release(w, s, 0))
    if park:
        phases.append(lambda w: w.move(x=s["syringe.park_x"], y=s["syringe.park_y"], speed=s["injector.travel_speed"]))
    return _run(s, *phases)


def pause(settings, needle_down):
    """On pause: pull liquid back and lift so the needle does not rest in a cell; undone by `resume`."""
    s = settings
    if not needle_down:
        return []
    return _run(s, lambda w: w.emit("M83"), lambda w: syringe.pull(w, s, s["syringe.retract_ul"]),
                lambda w: w.lift(fork.lift(s), s["injector.z_speed"]))


def resume(settings, needle_down):
    s = settings
    if not needle_down:
        return []
    return _run(s, lambda w: w.lift(-fork.lift(s), s["injector.z_speed"]))
