"""The dump area: the printed tray beside the model, or a fixed container. Each block purges
there first, so the liquid retraction starts from a fresh meniscus."""

from . import syringe
from ..writer import num


def purge(w, s, tip, tip_z, z_away):
    """Needle tip to `tip` (x, y) at height `tip_z`, purge, back up to nozzle height `z_away`."""
    zs = s["injector.z_speed"]
    w.move(x=tip[0] - w.ox, y=tip[1] - w.oy, speed=s["injector.travel_speed"], why="to dump area")
    w.move(z=tip_z + w.drop, speed=zs, why="down to dump area")
    w.mark("PURGE volume_ul=%s" % num(s["syringe.purge_ul"], 2))
    syringe.push(w, s, s["syringe.purge_ul"])
    w.dwell(s["syringe.dwell_ms"])
    syringe.pull(w, s, s["syringe.retract_ul"])
    w.move(z=z_away, speed=zs, why="up from dump area")
