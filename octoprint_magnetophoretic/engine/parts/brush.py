"""The brush beside the bed: after a block the nozzle primes over it and wipes the ooze off.

On the paper's printer the brush sits at the far end of the X axis, whose gantry rises with Z:
the nozzle reaches it at whatever height it travels and wipes across it along X (along Y the bed
would move, not the nozzle against the brush). A brush on the bed stays at one height: the nozzle
goes down to it and wipes along Y.
"""

from . import filament


def wipe(w, s):
    """Nozzle to the brush, prime the filament back (`filament.prime`), wipe across it."""
    w.move(x=s["brush.x"], y=s["brush.y"], speed=s["injector.travel_speed"], why="to brush")
    if s["brush.mount"] == "bed":
        w.move(z=s["brush.z"], speed=s["injector.z_speed"], why="down to brush")
    filament.prime(w, s)
    axis, centre, half = _stroke(s)
    for _ in range(s["brush.wipes"]):
        for end in (centre + half, centre - half):
            w.move(speed=s["brush.wipe_speed"], why="brush wipe", **{axis: end})


def places(s):
    """[(x, y)] of the nozzle at the brush and the ends of its wipes."""
    axis, centre, half = _stroke(s)
    if axis == "x":
        return [(centre + d, s["brush.y"]) for d in (-half, 0.0, half)]
    return [(s["brush.x"], centre + d) for d in (-half, 0.0, half)]


def _stroke(s):
    """(axis, its value at the brush centre, half a stroke) of the wipes: along X on the gantry,
    along Y on the bed."""
    axis = "x" if s["brush.mount"] == "gantry" else "y"
    return axis, s["brush." + axis], s["brush.wipe_length"] / 2.0
