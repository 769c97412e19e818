"""The FDM filament around a block: pulled back so the hot nozzle does not ooze while the needle
works, primed again over the brush, and left retracted as far as the slicer's next line expects."""


def over_retract(w, s):
    w.extrude(-s["filament.over_retract"], s["filament.retract_speed"], " ; filament over-retract")


def prime(w, s):
    """Undo the over-retraction (as fast as it was made: the filament only goes back where it was)
    and purge a little (over the brush, at the slow purge speed)."""
    unretract(w, s)
    if s["filament.purge"] > 0:
        w.extrude(s["filament.purge"], s["filament.purge_speed"], " ; filament purge")


def unretract(w, s):
    """Undo the over-retraction only: the filament back where the slicer left it."""
    if s["filament.over_retract"] > 0:
        w.extrude(s["filament.over_retract"], s["filament.retract_speed"], " ; filament back")


def as_left(w, s, state):
    """Put back the part of the slicer's own retraction the purge covered (`state.retracted`)."""
    if state.retracted > 0 and not state.fw_retracted:
        again = min(state.retracted, s["filament.purge"])
        w.extrude(-again, s["filament.retract_speed"], " ; retraction as Cura left it")
