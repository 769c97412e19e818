"""The dump area: the printed tray beside the model, or a fixed container. Each block purges
there first, so the liquid retraction starts from a fresh meniscus."""

from . import syringe
from ..writer import num


def purge(w, s, tip, tip_z, z_away, volume_ul):
    """Needle tip to `tip` (x, y) at height `tip_z`, purge `volume_ul`, back up to nozzle height `z_away`."""
    zs = s["injector.z_speed"]
    w.phase = "to dump"
    w.move(x=tip[0] - w.ox, y=tip[1] - w.oy, speed=s["injector.travel_speed"], why="to dump area")
    w.phase = "purge"
    w.move(z=tip_z + w.drop, speed=zs, why="down to dump area")
    w.mark("PURGE volume_ul=%s" % num(volume_ul, 2))
    syringe.push(w, s, volume_ul)
    w.dwell(s["syringe.dwell_ms"])
    syringe.pull(w, s, s["syringe.retract_ul"])
    w.move(z=z_away, speed=zs, why="up from dump area")
