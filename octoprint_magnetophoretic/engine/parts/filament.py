"""The FDM filament around a block: pulled back so the hot nozzle does not ooze while the needle
works, primed again over the brush, and left retracted as far as the slicer's next line expects."""


def over_retract(w, s):
    w.extrude(-s["filament.over_retract"], s["filament.retract_speed"], " ; filament over-retract")


def prime(w, s):
    """Undo the over-retraction and purge a little (over the brush)."""
    w.extrude(s["filament.over_retract"] + s["filament.purge"], s["filament.purge_speed"], " ; filament purge")


def as_left(w, s, state):
    """Put back the part of the slicer's own retraction the purge covered (`state.retracted`)."""
    if state.retracted > 0 and not state.fw_retracted:
        again = min(state.retracted, s["filament.purge"])
        w.extrude(-again, s["filament.retract_speed"], " ; retraction as Cura left it")
