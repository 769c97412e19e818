"""The one settings model of the injection engine, shared by the CLI and the OctoPrint plugin.

Every setting is a row of `TABLE`: dotted key, default, type, bounds, unit and a help line. The
plugin builds its defaults, its settings tab and its validation from this table; the CLI reads the
same keys from a YAML or JSON file. Positions are printer coordinates in mm; volumes are µl.
"""

import dataclasses
import hashlib
import json

from geometry.schema import N_, Field
from geometry.schema import coerce as coerce_field
from geometry.schema import flatten, nest  # noqa: F401 (this module's API: settings are dotted keys)

from .text import shown

SETTINGS_VERSION = 1


# one row type for every settings table and the design parameters (geometry.schema)
Setting = Field

# the default fork moves (the same for down and up: the mount is bistable)
_FORK = "G0 X230 Y205 F6000\nG0 Y218 F1200\nG0 Y205 F6000"

_ROWS = (
    # -- injector: the syringe tool and its needle
    Setting("injector.tool", 1, "int", 1, 7, "", N_("Tool index of the syringe injector (T1 = second extruder).")),
    Setting("injector.needle_gauge", 14, "int", 10, 27, "Ga",
            N_("Needle gauge; sets the outer diameter a cell opening must exceed (14 Ga = 2.11 mm).")),
    Setting("injector.tip_offset_x", 32.0, "float", -200, 200, "mm",
            N_("X of the lowered needle tip relative to the nozzle.")),
    Setting("injector.tip_offset_y", 0.0, "float", -200, 200, "mm",
            N_("Y of the lowered needle tip relative to the nozzle.")),
    Setting("injector.tip_drop", 3.0, "float", 0.2, 40, "mm",
            N_("How far the lowered needle tip reaches below the nozzle tip.")),
    # 0 until measured: 0.2 mm would leave 7 % of the bunny's and 18 % of the strap's default cells too
    # narrow to inject; the calibration's wells measure what this machine needs
    Setting("injector.xy_tolerance", 0.0, "float", 0.0, 1.0, "mm", N_(
        "How far the lowered needle tip may be off in X/Y (the calibration's wells measure it): an opening must "
        "be wider than the needle by this much on each side.")),
    Setting("injector.clearance", 0.5, "float", 0.0, 5, "mm",
            N_("Height of the needle tip above the cell opening while injecting.")),
    Setting("injector.travel_clearance", 2.0, "float", 0.5, 50, "mm",
            N_("Lowest tool point above the printed top on every travel move.")),
    Setting("injector.travel_speed", 100.0, "float", 1, 500, "mm/s", N_("XY travel speed inside injection blocks.")),
    Setting("injector.z_speed", 8.0, "float", 0.5, 50, "mm/s", N_("Z speed inside injection blocks.")),
    Setting("injector.fork_down", _FORK, "text", help=N_(
        "G-code that pushes the injector down against the fork (absolute moves, run at a safe height).")),
    Setting("injector.fork_up", _FORK, "text", help=N_(
        "G-code that pushes the injector back up against the fork.")),
    Setting("injector.no_move_tool_change", True, "bool", help=N_(
        "Switch tools with 'T1 S1' so the firmware makes no moves of its own.")),
    Setting("injector.cold_extrusion", "block", "choice", choices=("block", "none"), help=N_(
        "'block': allow cold extrusion (M302 P1) inside each block and restore it (M302 P0) after; "
        "'none': the firmware lets the syringe move (SINGLENOZZLE with a hot nozzle).")),
    # -- syringe: the liquid drive
    Setting("syringe.steps_per_ml", 1081.6, "float", 10, 1e7, "steps/ml",
            N_("Motor steps that dispense 1 ml (lead screw, microstepping and barrel diameter).")),
    Setting("syringe.e_steps_mode", "per_tool", "choice", choices=("per_tool", "firmware"), help=N_(
        "'per_tool': each block sends M92 T1 E<steps/ml> so one E unit is 1 ml (needs DISTINCT_E_FACTORS); "
        "'firmware': the firmware's own steps per E unit for the injector are used.")),
    Setting("syringe.firmware_steps_per_unit", 93.0, "float", 1, 1e7, "steps/unit", N_(
        "Injector steps per E unit configured in the firmware (used in 'firmware' mode).")),
    Setting("syringe.capacity_ml", 30.0, "float", 0.5, 500, "ml", N_("Syringe capacity.")),
    Setting("syringe.initial_ml", 30.0, "float", 0.0, 500, "ml", N_("Liquid loaded when the print starts.")),
    Setting("syringe.reserve_ml", 0.5, "float", 0.0, 50, "ml", N_("Liquid that is never used (dead volume).")),
    Setting("syringe.inject_speed", 20.0, "float", 0.1, 2000, "µl/s", N_("Injection flow.")),
    Setting("syringe.retract_ul", 5.0, "float", 0.0, 200, "µl", N_(
        "Small liquid retraction after every injection and after the purge.")),
    Setting("syringe.retract_speed", 50.0, "float", 0.1, 2000, "µl/s", N_("Flow of the liquid retraction.")),
    Setting("syringe.purge_ul", 100.0, "float", 0.0, 10000, "µl", N_(
        "Liquid over-purged into the dump area at the start of a block (the full purge).")),
    Setting("syringe.purge_mode", "idle", "choice", choices=("idle", "fixed"), help=N_(
        "'idle': the purge grows with the time since the block before (the needle's liquid settles as "
        "it waits), the full purge after a refill, for the first block and from the full-purge time on; "
        "'fixed': the full purge before every block (the paper's).")),
    Setting("syringe.purge_min_ul", 30.0, "float", 0.0, 10000, "µl", N_(
        "Smallest purge in 'idle' mode, however short the wait.")),
    Setting("syringe.purge_full_after_s", 900.0, "float", 1.0, 86400, "s", N_(
        "Wait after which 'idle' mode purges the full amount.")),
    Setting("syringe.mixture", "hold", "choice", choices=("hold", "shake"), help=N_(
        "The liquid to weigh out: 'hold', the paper's 25:35:40:1 (oil, talc, iron powder, dye), keeps a "
        "picture; 'shake', 20:20:40:1, lets the powder spread again when the display is shaken (for cells "
        "the eraser cannot reach from inside), but the picture fades within about 5 minutes.")),
    Setting("syringe.dwell_ms", 500, "int", 0, 60000, "ms", N_(
        "Pause after each injection so the pressure settles before the retraction.")),
    Setting("syringe.refill_command", "@pause", "choice", choices=("@pause", "M0", "M600"), help=N_(
        "Command that stops the print for a syringe refill (@pause pauses OctoPrint).")),
    Setting("syringe.park_x", 5.0, "float", -50, 1000, "mm", N_("Nozzle X while waiting for a refill.")),
    Setting("syringe.park_y", 200.0, "float", -50, 1000, "mm", N_("Nozzle Y while waiting for a refill.")),
    # -- filament: the FDM extruder around a block
    Setting("filament.over_retract", 6.0, "float", 0.0, 50, "mm", N_(
        "Extra filament retraction before the injector works, against oozing.")),
    Setting("filament.retract_speed", 40.0, "float", 1, 200, "mm/s", N_("Filament retraction speed.")),
    Setting("filament.purge", 12.0, "float", 0.0, 200, "mm", N_(
        "Filament purged over the brush after a block, on top of undoing the over-retraction.")),
    Setting("filament.purge_speed", 3.0, "float", 0.1, 50, "mm/s", N_("Filament purge speed.")),
    # -- dump area: where the liquid purge goes
    Setting("dump.source", "design", "choice", choices=("design", "fixed"), help=N_(
        "'design': purge into the dump tray printed with the design; 'fixed': a permanent container.")),
    Setting("dump.x", 40.0, "float", -50, 1000, "mm", N_("Needle tip X over the fixed dump container.")),
    Setting("dump.y", 10.0, "float", -50, 1000, "mm", N_("Needle tip Y over the fixed dump container.")),
    Setting("dump.z", 10.0, "float", 0.0, 500, "mm", N_("Needle tip Z over the fixed dump container.")),
    Setting("dump.clearance", 1.0, "float", 0.0, 20, "mm", N_(
        "Needle tip height above the printed dump tray while purging.")),
    # -- brush: nozzle wipe after a block
    # the paper's brush sits at the far end of the X axis: on an Ender 3 that gantry rises with Z,
    # so the nozzle reaches the brush at any height and wipes across it along X
    Setting("brush.mount", "gantry", "choice", choices=("gantry", "bed"), help=N_(
        "Where the brush is: on the X axis's gantry, rising with the nozzle (the paper's; the nozzle wipes along X "
        "at its travel height), or on the bed at a fixed height (the nozzle goes down to Brush Z and wipes along Y).")),
    Setting("brush.x", 228.0, "float", -50, 1000, "mm", N_("Nozzle X at the brush centre.")),
    Setting("brush.y", 110.0, "float", -50, 1000, "mm", N_("Nozzle Y at the brush centre.")),
    Setting("brush.z", 2.0, "float", 0.0, 500, "mm", N_("Nozzle Z while wiping (a brush on the bed).")),
    Setting("brush.wipes", 3, "int", 0, 50, "", N_("Back-and-forth wipes over the brush.")),
    Setting("brush.wipe_length", 12.0, "float", 0.0, 100, "mm", N_(
        "Length of one wipe stroke (along X on the gantry, along Y on the bed).")),
    Setting("brush.wipe_speed", 80.0, "float", 1, 500, "mm/s", N_("Wipe speed.")),
    Setting("brush.skip_below_s", 0.0, "float", 0.0, 3600, "s", N_(
        "Skip the brush after a block shorter than this (the retracted nozzle had too little time to ooze); "
        "0: wipe after every block (the paper's).")),
    # -- planning
    Setting("planning.min_fill", 0.8, "float", 0.5, 1.0, "", N_(
        "Give up on a cell once less than this share of its volume lies below the opening.")),
    Setting("planning.strategy", "highest", "choice", choices=("highest", "fewest_stops"), help=N_(
        "'highest': each cell after the highest layer that leaves its opening wide enough (the paper's rule); "
        "'fewest_stops': as few injection stops as possible, each cell still over the minimum fill.")),
    Setting("planning.confirm_first_block", True, "bool", help=N_(
        "Pause before a print's first injection block so you can watch the needle enter (turned off once a "
        "processed print has finished).")),
    Setting("planning.registration_tolerance", 1.0, "float", 0.1, 20, "mm", N_(
        "How far the sliced body may differ from the design before the G-code is refused.")),
    # -- the printer's volume: no move of a block may leave it (the plugin takes it from the
    #    printer profile)
    Setting("machine.width", 235.0, "float", 10, 5000, "mm", N_(
        "Width (X) of the volume the print head can reach; no move of a block leaves it.")),
    Setting("machine.depth", 235.0, "float", 10, 5000, "mm", N_(
        "Depth (Y) of the volume the print head can reach; no move of a block leaves it.")),
    Setting("machine.height", 250.0, "float", 10, 5000, "mm", N_(
        "Height (Z) of the volume the print head can reach; no move of a block leaves it.")),
    Setting("machine.origin", "lower_left", "choice", choices=("lower_left", "center"), help=N_(
        "Where X0 Y0 is: the bed's front left corner, or its centre (round and delta printers).")),
    # -- firmware limits
    Setting("marlin.extrude_maxlength", 200.0, "float", 1, 100000, "E units", N_(
        "Longest E move the firmware accepts (EXTRUDE_MAXLENGTH); longer moves are split.")),
    # -- the magnet on the head that draws pictures onto the cells (the printer as the paper's
    #    "motorized platform")
    Setting("magnet.offset_x", -30.0, "float", -200, 200, "mm", N_("X of the magnet's face centre relative to the nozzle.")),
    Setting("magnet.offset_y", 0.0, "float", -200, 200, "mm", N_("Y of the magnet's face centre relative to the nozzle.")),
    Setting("magnet.offset_z", -2.0, "float", -200, 50, "mm", N_(
        "Z of the magnet's face centre relative to the nozzle tip (negative: below it).")),
    Setting("magnet.direction", "down", "choice", choices=("down", "x+", "x-", "y+", "y-"), help=N_(
        "Which way the magnet's face points: down (draws on upward faces) or a horizontal direction "
        "(a side-mounted magnet draws on walls facing it).")),
    Setting("magnet.diameter", 3.0, "float", 0.5, 50, "mm", N_("Diameter of the magnet (the paper's pen: 3 mm).")),
    Setting("magnet.working_distance", 0.3, "float", 0.0, 10, "mm", N_(
        "Gap between the magnet's face and the cell's surface while it draws the cell.")),
    Setting("magnet.reach", 2.0, "float", 0.1, 50, "mm", N_(
        "Closer than this the magnet pulls a cell's powder; a drawing keeps every cell it must leave light farther away.")),
    Setting("magnet.dwell_ms", 400, "int", 0, 60000, "ms", N_("How long the magnet stays at each dark cell.")),
    Setting("magnet.max_angle", 35.0, "float", 0, 80, "°", N_(
        "How far a cell's face may turn away from the magnet and still be drawn.")),
    Setting("magnet.clearance", 1.0, "float", 0.2, 50, "mm", N_(
        "Lowest distance of the nozzle and the magnet from the print while they move.")),
    Setting("magnet.travel_speed", 80.0, "float", 1, 500, "mm/s", N_("Speed between cells.")),
    Setting("magnet.approach_speed", 10.0, "float", 0.5, 100, "mm/s", N_("Speed towards and away from a cell.")),
    Setting("magnet.max_hotend_temp", 50.0, "float", 20, 80, "°C", N_(
        "A drawing waits until the hotend has cooled below this (neodymium magnets weaken for good above about 80 °C).")),
    Setting("magnet.bed_temp", 0.0, "float", 0, 120, "°C", N_("Bed temperature while drawing (0: off).")),
    Setting("magnet.on_gcode", "", "text", help=N_("G-code that moves the magnet into place (a servo, a fork); empty: fixed.")),
    Setting("magnet.off_gcode", "", "text", help=N_("G-code that moves the magnet away after a drawing; empty: fixed.")),
    Setting("magnet.home", "xy", "choice", choices=("xy", "none", "xyz"), help=N_(
        "What a standalone drawing homes first: X and Y (Z is kept from the print; homing Z could hit the part), "
        "nothing, or all axes (an endstop clear of the part).")),
    # -- which firmware runs the blocks
    Setting("firmware.flavor", "marlin", "choice", choices=("marlin", "klipper"), help=N_(
        "The printer's firmware: Marlin (T1 S1, M92 T1, M302) or Klipper (ACTIVATE_EXTRUDER, "
        "SET_EXTRUDER_ROTATION_DISTANCE, SAVE_GCODE_STATE / RESTORE_GCODE_STATE).")),
    Setting("firmware.klipper_tool_change", "activate_extruder", "choice", choices=("activate_extruder", "macros"),
            help=N_("Klipper: switch to the syringe with ACTIVATE_EXTRUDER EXTRUDER=extruder1 (and back), or "
                    "with the printer's own T0 / T1 macros.")),
    Setting("firmware.klipper_steps_per_rotation", 3200, "int", 1, 1000000, "steps", N_(
        "Klipper: microsteps per turn of the syringe's stepper (full steps x microsteps, 200 x 16); "
        "with the steps per ml it gives the rotation distance the blocks set.")),
    Setting("firmware.klipper_max_extrude_only", 50.0, "float", 0.01, 100000, "E units", N_(
        "Klipper: the smallest max_extrude_only_distance of the two extruders; longer E moves are split.")),
    # the firmware's motion limits: a block asks for its speeds, the firmware caps them, and the
    # block's time is counted as the firmware moves (defaults: an Ender 3 Pro's stock Marlin)
    Setting("firmware.max_speed_xy", 500.0, "float", 1, 5000, "mm/s", N_(
        "Fastest X or Y move the firmware makes (Marlin M203 X Y; Klipper max_velocity).")),
    Setting("firmware.max_speed_z", 5.0, "float", 0.1, 500, "mm/s", N_(
        "Fastest Z move the firmware makes (Marlin M203 Z; Klipper max_z_velocity); faster Z speeds here are "
        "made at this speed.")),
    Setting("firmware.max_speed_e", 25.0, "float", 0.1, 5000, "E units/s", N_(
        "Fastest extruder move the firmware makes (Marlin M203 E; Klipper max_extrude_only_velocity).")),
    Setting("firmware.acceleration", 500.0, "float", 10, 100000, "mm/s²", N_(
        "Acceleration of travel moves (Marlin M204 T, within M201 X Y; Klipper max_accel).")),
    Setting("firmware.z_acceleration", 100.0, "float", 1, 100000, "mm/s²", N_(
        "Acceleration of Z moves (Marlin M201 Z; Klipper max_z_accel).")),
    Setting("firmware.e_acceleration", 500.0, "float", 1, 100000, "E units/s²", N_(
        "Acceleration of moves of the extruder alone: the injector's pushes and retractions, the filament's "
        "retractions (Marlin M204 R, within M201 E; Klipper max_extrude_only_accel).")),
    # -- calibration: the small prints of the calibration wizard
    Setting("calibration.target_x", 80.0, "float", -1000, 5000, "mm", N_("Nozzle X of the calibration target's centre.")),
    Setting("calibration.target_y", 40.0, "float", -1000, 5000, "mm", N_("Nozzle Y of the calibration target's centre.")),
    Setting("calibration.hotend_temp", 200.0, "float", 150, 300, "°C", N_("Hotend temperature for the calibration prints.")),
    Setting("calibration.bed_temp", 60.0, "float", 0, 120, "°C", N_("Bed temperature for the calibration prints.")),
    Setting("calibration.filament_diameter", 1.75, "float", 1.0, 3.5, "mm", N_("Diameter of the filament loaded.")),
)

LABELS = {
    "injector.tool": N_("Injector tool"),
    "injector.needle_gauge": N_("Needle gauge"),
    "injector.tip_offset_x": N_("Needle tip offset X"),
    "injector.tip_offset_y": N_("Needle tip offset Y"),
    "injector.tip_drop": N_("Needle drop"),
    "injector.xy_tolerance": N_("Needle XY tolerance"),
    "injector.clearance": N_("Injection clearance"),
    "injector.travel_clearance": N_("Travel clearance"),
    "injector.travel_speed": N_("Travel speed"),
    "injector.z_speed": N_("Z speed"),
    "injector.fork_down": N_("Fork moves: needle down"),
    "injector.fork_up": N_("Fork moves: needle up"),
    "injector.no_move_tool_change": N_("Tool change without moves"),
    "injector.cold_extrusion": N_("Cold extrusion"),
    "syringe.steps_per_ml": N_("Syringe steps per ml"),
    "syringe.e_steps_mode": N_("E steps mode"),
    "syringe.firmware_steps_per_unit": N_("Firmware steps per E unit"),
    "syringe.capacity_ml": N_("Syringe capacity"),
    "syringe.initial_ml": N_("Liquid at print start"),
    "syringe.reserve_ml": N_("Reserve"),
    "syringe.inject_speed": N_("Injection flow"),
    "syringe.retract_ul": N_("Liquid retraction"),
    "syringe.retract_speed": N_("Retraction flow"),
    "syringe.purge_ul": N_("Liquid purge"),
    "syringe.purge_mode": N_("Purge amount"),
    "syringe.mixture": N_("Mixture"),
    "syringe.purge_min_ul": N_("Smallest purge"),
    "syringe.purge_full_after_s": N_("Full purge after"),
    "syringe.dwell_ms": N_("Dwell after injection"),
    "syringe.refill_command": N_("Refill pause command"),
    "syringe.park_x": N_("Refill park X"),
    "syringe.park_y": N_("Refill park Y"),
    "filament.over_retract": N_("Filament over-retract"),
    "filament.retract_speed": N_("Filament retraction speed"),
    "filament.purge": N_("Filament purge"),
    "filament.purge_speed": N_("Filament purge speed"),
    "dump.source": N_("Dump area"),
    "dump.x": N_("Dump X"),
    "dump.y": N_("Dump Y"),
    "dump.z": N_("Dump Z"),
    "dump.clearance": N_("Dump clearance"),
    "brush.mount": N_("Brush mount"),
    "brush.x": N_("Brush X"),
    "brush.y": N_("Brush Y"),
    "brush.z": N_("Brush Z"),
    "brush.wipes": N_("Wipes"),
    "brush.wipe_length": N_("Wipe length"),
    "brush.wipe_speed": N_("Wipe speed"),
    "brush.skip_below_s": N_("Skip the brush below"),
    "planning.min_fill": N_("Minimum fill"),
    "planning.strategy": N_("Injection layers"),
    "planning.registration_tolerance": N_("Registration tolerance"),
    "planning.confirm_first_block": N_("Pause before the first block"),
    "marlin.extrude_maxlength": N_("Longest E move"),
    "magnet.offset_x": N_("Magnet offset X"),
    "magnet.offset_y": N_("Magnet offset Y"),
    "magnet.offset_z": N_("Magnet offset Z"),
    "magnet.direction": N_("Magnet direction"),
    "magnet.diameter": N_("Magnet diameter"),
    "magnet.working_distance": N_("Working distance"),
    "magnet.reach": N_("Magnet reach"),
    "magnet.dwell_ms": N_("Dwell per cell"),
    "magnet.max_angle": N_("Largest face angle"),
    "magnet.clearance": N_("Magnet clearance"),
    "magnet.travel_speed": N_("Drawing travel speed"),
    "magnet.approach_speed": N_("Approach speed"),
    "magnet.max_hotend_temp": N_("Hottest hotend"),
    "magnet.bed_temp": N_("Bed while drawing"),
    "magnet.on_gcode": N_("Magnet on G-code"),
    "magnet.off_gcode": N_("Magnet off G-code"),
    "magnet.home": N_("Homing before a drawing"),
    "firmware.flavor": N_("Firmware"),
    "firmware.klipper_tool_change": N_("Klipper tool change"),
    "firmware.klipper_steps_per_rotation": N_("Klipper steps per rotation"),
    "firmware.klipper_max_extrude_only": N_("Klipper longest E-only move"),
    "firmware.max_speed_xy": N_("Firmware's fastest X/Y"),
    "firmware.max_speed_z": N_("Firmware's fastest Z"),
    "firmware.max_speed_e": N_("Firmware's fastest E"),
    "firmware.acceleration": N_("Firmware's travel acceleration"),
    "firmware.z_acceleration": N_("Firmware's Z acceleration"),
    "firmware.e_acceleration": N_("Firmware's extruder-only acceleration"),
    "machine.width": N_("Printer width"),
    "machine.depth": N_("Printer depth"),
    "machine.height": N_("Printer height"),
    "machine.origin": N_("Origin"),
    "calibration.target_x": N_("Target X"),
    "calibration.target_y": N_("Target Y"),
    "calibration.hotend_temp": N_("Calibration hotend"),
    "calibration.bed_temp": N_("Calibration bed"),
    "calibration.filament_diameter": N_("Filament diameter"),
}

#: What each choice reads as in the settings tab (translated there); the value stays in brackets,
#: as the help texts name it.
CHOICE_TEXT = {
    "injector.cold_extrusion": {"block": N_("allowed inside each block"), "none": N_("left to the firmware")},
    "syringe.e_steps_mode": {"per_tool": N_("set by each block (M92 T1)"), "firmware": N_("the firmware's own")},
    "syringe.refill_command": {"@pause": N_("OctoPrint pauses"), "M0": N_("the printer waits for its button"),
                               "M600": N_("the printer's filament change")},
    "dump.source": {"design": N_("the tray printed with the design"), "fixed": N_("a fixed container")},
    "syringe.purge_mode": {"idle": N_("as long as the needle waited"), "fixed": N_("always the full purge (the paper's)")},
    "syringe.mixture": {"hold": N_("25:35:40:1, keeps a picture (the paper's)"),
                        "shake": N_("20:20:40:1, shake to erase (fades within 5 min)")},
    "planning.strategy": {"highest": N_("each cell at its highest layer (the paper's rule)"),
                          "fewest_stops": N_("as few stops as possible")},
    "machine.origin": {"lower_left": N_("front left corner"), "center": N_("centre of the bed")},
    "magnet.direction": {"down": N_("down"), "x+": N_("towards +X"), "x-": N_("towards -X"), "y+": N_("towards +Y"),
                         "y-": N_("towards -Y")},
    "magnet.home": {"xy": N_("X and Y"), "none": N_("nothing"), "xyz": N_("all axes")},
    "firmware.flavor": {"marlin": N_("Marlin"), "klipper": N_("Klipper")},
    "brush.mount": {"gantry": N_("on the X gantry (rises with the nozzle)"), "bed": N_("on the bed (a fixed height)")},
    "firmware.klipper_tool_change": {"activate_extruder": N_("ACTIVATE_EXTRUDER"), "macros": N_("the printer's T0 / T1 macros")},
}

TABLE = tuple(dataclasses.replace(s, label=LABELS.get(s.key, s.key)) for s in _ROWS)
BY_KEY = {s.key: s for s in TABLE}


class SettingsError(ValueError):
    """A settings value is unknown, of the wrong type or out of its bounds."""


class Settings:
    """Validated settings: ``s["syringe.steps_per_ml"]``.

    Build with `Settings.from_mapping` from a nested dict (as the plugin stores them and the
    CLI reads them) or a flat dotted dict; unknown keys and bad values raise `SettingsError`.
    """

    def __init__(self, values=None):
        merged = {s.key: s.default for s in TABLE}
        for key, value in (values or {}).items():
            merged[key] = coerce(key, value)
        _cross_check(merged)
        self._values = merged

    @classmethod
    def from_mapping(cls, mapping):
        return cls(flatten(mapping or {}))

    def __getitem__(self, key):
        return self._values[key]

    def as_flat(self):
        return dict(self._values)

    def as_nested(self):
        return nest(self._values)

    def digest(self):
        """Short stable hash of every value; written into processed files."""
        blob = json.dumps(self._values, sort_keys=True, separators=(",", ":")).encode("utf-8")
        return hashlib.sha256(blob).hexdigest()[:12]

    @property
    def volume(self):
        """((x0, y0, 0), (x1, y1, z1)) mm: where the nozzle and the lowered needle tip may go."""
        w, d, h = self["machine.width"], self["machine.depth"], self["machine.height"]
        if self["machine.origin"] == "center":
            return (-w / 2.0, -d / 2.0, 0.0), (w / 2.0, d / 2.0, h)
        return (0.0, 0.0, 0.0), (w, d, h)

    def contains(self, point):
        """Whether the nozzle at `point` ((x, y, z) mm) is within `volume` (to 1e-6 mm); an axis
        given as None (not known yet) is not checked."""
        lo, hi = self.volume
        return all(v is None or a - 1e-6 <= v <= b + 1e-6 for v, a, b in zip(point, lo, hi))

    @property
    def needle_width(self):
        """The width an opening must exceed, mm: the needle's outer diameter and the XY tolerance
        on each side."""
        from geometry.needle import outer_diameter

        return outer_diameter(self["injector.needle_gauge"]) + 2.0 * self["injector.xy_tolerance"]

    @property
    def klipper(self):
        return self["firmware.flavor"] == "klipper"

    @property
    def e_move_limit(self):
        """The longest E move the firmware accepts, E units (longer ones are split)."""
        if self.klipper:
            return min(self["marlin.extrude_maxlength"], self["firmware.klipper_max_extrude_only"])
        return self["marlin.extrude_maxlength"]

    @property
    def ul_per_e_unit(self):
        """Liquid dispensed by one injector E unit, µl."""
        if self["syringe.e_steps_mode"] == "per_tool":
            return 1000.0  # M92 T1 E<steps_per_ml> makes one E unit one ml
        return 1000.0 * self["syringe.firmware_steps_per_unit"] / self["syringe.steps_per_ml"]


def load_file(path):
    """Settings from a YAML or JSON file (same keys as the plugin's settings)."""
    with open(path, "r", encoding="utf-8") as handle:
        text = handle.read()
    try:
        if str(path).lower().endswith(".json"):
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
    except Exception as exc:  # a parse error of either library
        raise SettingsError("settings file %s cannot be parsed: %s" % (path, exc)) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise SettingsError("settings file %s must hold a mapping of settings" % path)
    return Settings.from_mapping(data)


def coerce(key, value):
    """`value` as the type of setting `key`, within its bounds, or SettingsError."""
    spec = BY_KEY.get(key)
    if spec is None:
        close = [k for k in BY_KEY if k.split(".")[-1] == key.split(".")[-1]]
        hint = " (did you mean %s?)" % ", ".join(close) if close else ""
        raise SettingsError("unknown setting %s%s" % (shown(key), hint))
    return check_value(spec, value)


def check_value(spec, value):
    """`value` as the type of the row `spec`, within its bounds, or SettingsError (the plugin's
    own table is checked with it too)."""
    return coerce_field(spec, value, SettingsError)


def _cross_check(v):
    if v["syringe.initial_ml"] > v["syringe.capacity_ml"]:
        raise SettingsError("syringe.initial_ml (%s ml) exceeds syringe.capacity_ml (%s ml)"
                            % (v["syringe.initial_ml"], v["syringe.capacity_ml"]))
    if v["syringe.purge_min_ul"] > v["syringe.purge_ul"]:
        raise SettingsError("syringe.purge_min_ul (%s µl) exceeds syringe.purge_ul (%s µl)"
                            % (v["syringe.purge_min_ul"], v["syringe.purge_ul"]))
    if v["syringe.reserve_ml"] >= v["syringe.capacity_ml"]:
        raise SettingsError("syringe.reserve_ml must be less than syringe.capacity_ml")
    if v["syringe.e_steps_mode"] == "per_tool" and v["syringe.steps_per_ml"] < 20:
        # Marlin rescales E feedrate and acceleration when M92 sets fewer than 20 steps per unit
        raise SettingsError("syringe.steps_per_ml below 20 cannot be sent with M92 (Marlin rescales the E limits)")
    if v["firmware.flavor"] == "klipper" and v["syringe.refill_command"] == "M0":
        raise SettingsError("syringe.refill_command M0 does not exist in Klipper: use @pause (OctoPrint pauses "
                            "the print) or M600 (with a macro of that name in printer.cfg)")
