"""Write planned injection blocks as Marlin or Klipper G-code (`firmware.flavor`).

The only module that knows what the G-code looks like. A block starts from the printer state Cura
left at the insertion point and restores exactly that state at its end: X, Y, Z, E coordinate,
feedrate, G90/G91, M82/M83, active tool and the (manual or firmware) retraction. Every move is
checked against the print's height field (`clearance`) for the nozzle and the lowered needle.
Units inside are mm, mm/s and µl; they become mm/min and E units only when a line is written.
"""

import math
import re

from geometry.bundle import NAME_RULE

from .. import __version__
from . import mark
from .clearance import ClearanceError, Obstacles
from .parts import brush, dump, filament, fork, syringe
from .text import shown
from .writer import MARK, RenderError, Writer, num, split_e  # noqa: F401 (num, split_e: this module's API)

#: The name of the G-code state a Klipper block saves and restores.
KLIPPER_STATE = "magnetophoretic_block"


class CheckedWriter(Writer):
    """A block's writer: every move is checked against the print's height field for the nozzle
    and, once lowered, the needle tip, and against the printer's volume."""

    def __init__(self, settings, obstacles, state, label):
        super().__init__(settings, state.x, state.y, state.z, marks=True, label=label)
        self.obstacles = obstacles
        self.cura = (state.x, state.y, state.z)  # where the slicer's own moves left the head

    def _inside(self, point, why, tool):
        """RenderError unless `point` is finite and inside the volume the printer's head can reach
        (settings `machine.*`). A coordinate the slicer's own moves left the head at is the
        slicer's business, not the block's: rising from it or returning to it is not refused."""
        lo, hi = self.s.volume
        if not all(math.isfinite(v) for v in point):
            raise RenderError("%s (%s): the %s would go to a position that is not a number" % (self.label, why, tool))
        if not all(a - 1e-6 <= v <= b + 1e-6 or v == own for v, a, b, own in zip(point, lo, hi, self.cura)):
            raise RenderError("%s (%s): the %s would go to X%s Y%s Z%s, outside the printer's volume "
                              "(X %s..%s, Y %s..%s, Z %s..%s mm)"
                              % (self.label, why, tool, _g(point[0]), _g(point[1]), _g(point[2]),
                                 _g(lo[0]), _g(hi[0]), _g(lo[1]), _g(hi[1]), _g(lo[2]), _g(hi[2])))

    def check(self, start, end, why):
        if None in start:
            raise RenderError("%s: the head's position is unknown at the insertion point" % self.label)
        # the moves are the nozzle's (the lowered needle tip may reach past the bed's edge, as it
        # does at the fork; over the bed the clearance checks below keep it above the print)
        self._inside(end, why, "nozzle")
        try:
            self.obstacles.check("%s (%s)" % (self.label, why), start, end, "nozzle")
            if self.needle_down:
                tip = lambda p: (p[0] + self.ox, p[1] + self.oy, p[2] - self.drop)
                self.obstacles.check("%s (%s)" % (self.label, why), tip(start), tip(end), "needle tip")
        except ClearanceError as exc:
            raise RenderError(str(exc)) from None


def _g(value):
    return "%.1f" % value


#: The phases a block's time is split into (render_block's `phases`), in the order they run.
PHASES = ("tool change", "refill", "to dump", "purge", "injections", "wipe", "return", "other")


def render_block(block, state, plan, settings, phases=None):
    """G-code lines (str, no line endings) of one block and its estimated duration in seconds.

    `state` is the printer state at the insertion point (scan.Layer.state); `phases`, a dict,
    gets the seconds of each of PHASES.
    """
    label = "block after layer %d" % block.layer.number
    if state.z is None or state.x is None or state.y is None:
        raise RenderError("%s: the head's position is unknown at the insertion point" % label)
    obstacles = Obstacles(footprint=plan.footprint, top=block.top, tray=plan.tray, tray_top=_tray_top(plan, block))
    w = CheckedWriter(settings, obstacles, state, label)
    write_block(w, block, state, plan, settings)
    if phases is not None:
        phases.update(w.phases)
    return w.lines, w.seconds


def _tray_top(plan, block):
    """How high the printed dump tray stands when `block` runs (None: no tray), mm."""
    return None if plan.tray_top is None else min(plan.tray_top, block.top)


def write_block(w, block, state, plan, settings):
    """The phases of one block, through writer `w` (the head at `state`'s position): from the
    slicer's state to the injector and back to exactly that state."""
    s = settings
    clear = s["injector.travel_clearance"]
    z_up = max(state.z, block.top + clear)                   # lowest nozzle height, injector up
    z_down = max(state.z, block.top + clear + w.drop)        # lowest nozzle height, needle lowered
    travel, zs = s["injector.travel_speed"], s["injector.z_speed"]
    cells = block.cells

    begin = "BEGIN layer=%d cells=%d liquid_ul=%s" % (block.layer.number, len(cells), num(block.liquid, 1))
    if block.layer.moves_s is not None and block.layer.clock is not None:
        # the file has no time marks of its own (PrusaSlicer without M73): the estimated clock
        # here is what the print view times the print by
        begin += " clock_s=%s" % num(block.layer.clock, 0)
    w.mark(begin)
    if block.confirm:
        w.host(fork.HOST_CONFIRM)  # the plugin pauses the print here; other hosts pass it by
    if s.klipper:
        # ACTIVATE_EXTRUDER resets the flow factor (M221); RESTORE_GCODE_STATE gives it back, with
        # the speed factor, the modes and the G-code E position
        w.emit("SAVE_GCODE_STATE NAME=%s" % KLIPPER_STATE)
    if state.fw_retracted:
        w.emit("G11 ; undo the firmware retraction so the block starts primed")
    if not state.absolute_xyz:
        w.emit("G90")
    w.emit("M83")
    w.phase = "tool change"
    filament.over_retract(w, s)
    w.move(z=z_down, speed=zs, why="rise")
    if block.refill:
        w.phase = "refill"
        syringe.refill(w, s, block.liquid)
        w.phase = "tool change"
    syringe.select(w, s)
    fork.down(w, s, state)
    # nothing of the block may start below the safe height the fork moves may have left
    w.move(z=max(w.z, z_down), speed=zs, why="rise after fork")
    tip_z = plan.dump_z if plan.dump_z is not None else _tray_top(plan, block) + s["dump.clearance"]
    dump.purge(w, s, plan.dump_tip, tip_z, z_down, block.purge_ul(s))
    w.phase = "injections"
    for cell in cells:
        w.mark("INJECT cell=%d volume_ul=%s x=%s y=%s z=%s" % (cell.id, num(cell.volume, 2), num(cell.x),
                                                               num(cell.y), num(cell.z)))
        w.move(x=cell.x - w.ox, y=cell.y - w.oy, speed=travel, why="to cell %d" % cell.id)
        w.move(z=cell.z + s["injector.clearance"] + w.drop, speed=zs, why="down to cell %d" % cell.id)
        syringe.inject(w, s, cell.volume)
        w.move(z=z_down, speed=zs, why="up from cell %d" % cell.id)
    w.phase = "tool change"
    fork.up(w, s, state)
    w.move(z=max(w.z, z_up), speed=zs, why="rise after fork")
    syringe.release(w, s, state.tool)
    # filament: purge over the brush, wipe, and hand back the retraction the slicer left; a block
    # shorter than brush.skip_below_s left the retracted nozzle too little time to ooze: the
    # filament goes back where the slicer left it, no trip to the brush
    w.phase = "wipe"
    skip_brush = w.seconds < s["brush.skip_below_s"]
    if not skip_brush:
        brush.wipe(w, s)
        filament.as_left(w, s, state)
    w.move(z=max(z_up, w.z), speed=zs, why="rise from brush")
    w.phase = "return"
    w.move(x=state.x, y=state.y, speed=travel, why="return")
    if skip_brush:
        filament.unretract(w, s)  # over the print, before the nozzle goes down to it
    w.move(z=state.z, speed=zs, why="return")
    w.phase = "other"
    if not state.absolute_xyz:
        w.emit("G91")
    if state.absolute_e:
        w.emit("M82")
        w.emit("G92 E%s" % num(state.e, 5))
    if state.fw_retracted:
        w.emit("G10")
    if state.f is not None:
        w.emit("G1 F%s" % num(state.f, 3))
    if s.klipper:
        w.emit("RESTORE_GCODE_STATE NAME=%s" % KLIPPER_STATE)
    # the block's estimated seconds: what the live print view adds to the slicer's estimate
    w.mark("END layer=%d seconds=%d" % (block.layer.number, round(w.seconds)))


def _comment(text):
    """`text` fit for the rest of a comment line: control characters (a line break would start a
    line the firmware runs) become spaces."""
    return re.sub(r"[\x00-\x1f\x7f]", " ", str(text))[:500]


def render_header(plan, design, settings, added_seconds, mixture):
    """Comment lines of the header block that says what was done."""
    if not re.match(NAME_RULE, design.name):  # the only text of a design this writes
        raise RenderError("the design's name %s is not a plain name" % shown(design.name))
    lines = [
        "%s BEGIN header" % MARK,
        mark.line("version=%s settings=%s design=%s" % (__version__, settings.digest(), design.name)),
        "%s cells_injected=%d not_injectable=%d blocks=%d liquid_ml=%s added_time_s=%d"
        % (MARK, len(plan.targets), len(plan.skipped), len(plan.blocks), num(plan.liquid_ul / 1000.0, 3),
           round(added_seconds)),
        "%s mixture_g %s" % (MARK, " ".join("%s=%s" % (k, num(v, 2)) for k, v in mixture.items())),
        # the syringe the plan assumed: the live print view counts down from it
        "%s syringe initial_ml=%s capacity_ml=%s reserve_ml=%s" % (
            MARK, num(settings["syringe.initial_ml"]), num(settings["syringe.capacity_ml"]),
            num(settings["syringe.reserve_ml"])),
    ]
    for cid, reason in plan.skipped:
        lines.append("%s NOT_INJECTABLE cell=%d reason=%s" % (MARK, cid, _comment(reason)))
    for warning in plan.warnings:
        lines.append("%s WARNING %s" % (MARK, _comment(warning)))
    lines.append("%s END header" % MARK)
    return lines
