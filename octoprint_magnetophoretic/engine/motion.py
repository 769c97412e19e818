"""How long the firmware takes for a move: the speed asked for, capped so that no axis exceeds its
maximum feed rate (Marlin's M203, Klipper's max_velocity / max_z_velocity), reached and left at
the acceleration the axes allow (M204 T and M201, max_accel / max_z_accel; a move of the extruder
alone at M204 R within M201 E, max_extrude_only_accel).

Each move is timed from rest to rest (a trapezoid, or a triangle when it is too short to reach its
speed): the blocks' moves mostly turn a corner or change axis, where the firmware slows down
anyway, so this errs a little on the long side. Units: mm, mm/s, mm/s², E units.
"""

import math
from typing import NamedTuple


class Limits(NamedTuple):
    """The firmware's motion limits (`limits(settings)`)."""
    xy: float         # fastest X or Y, mm/s
    z: float          # fastest Z, mm/s
    e: float          # fastest E-only move, E units/s
    accel: float      # X/Y acceleration, mm/s²
    z_accel: float    # Z acceleration, mm/s²
    e_accel: float    # E-only acceleration, E units/s²


def limits(settings):
    """`Limits` from the `firmware.*` settings."""
    return Limits(settings["firmware.max_speed_xy"], settings["firmware.max_speed_z"],
                  settings["firmware.max_speed_e"], settings["firmware.acceleration"],
                  settings["firmware.z_acceleration"], settings["firmware.e_acceleration"])


def ramp_seconds(distance, speed, accel):
    """Seconds to cover `distance` from rest to rest at top speed `speed` and acceleration `accel`."""
    if distance <= 0.0:
        return 0.0
    if distance * accel >= speed * speed:   # long enough to cruise: accel and decel take v²/a mm
        return distance / speed + speed / accel
    return 2.0 * math.sqrt(distance / accel)


def move(dx, dy, dz, speed, lim):
    """Seconds of a straight move by (dx, dy, dz) mm asked at `speed` mm/s: the speed and the
    acceleration each as high as every axis's share of them allows."""
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    if dist <= 0.0:
        return 0.0
    v, a = speed, lim.accel
    for d, vmax, amax in ((dx, lim.xy, lim.accel), (dy, lim.xy, lim.accel), (dz, lim.z, lim.z_accel)):
        share = abs(d) / dist
        if share > 0.0:
            v = min(v, vmax / share)
            a = min(a, amax / share)
    return ramp_seconds(dist, v, a)


def extrude(de, speed, lim):
    """Seconds of an E-only move of `de` E units asked at `speed` E units/s."""
    return ramp_seconds(abs(de), min(speed, lim.e), lim.e_accel)
