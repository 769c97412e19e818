"""The brush beside the bed: after a block the nozzle primes over it and wipes the ooze off."""

from . import filament


def wipe(w, s):
    """Nozzle to the brush, prime the filament back (`filament.prime`), wipe along Y."""
    w.move(x=s["brush.x"], y=s["brush.y"], speed=s["injector.travel_speed"], why="to brush")
    w.move(z=s["brush.z"], speed=s["injector.z_speed"], why="down to brush")
    filament.prime(w, s)
    half = s["brush.wipe_length"] / 2.0
    for _ in range(s["brush.wipes"]):
        w.move(y=s["brush.y"] + half, speed=s["brush.wipe_speed"], why="brush wipe")
        w.move(y=s["brush.y"] - half, speed=s["brush.wipe_speed"], why="brush wipe")
