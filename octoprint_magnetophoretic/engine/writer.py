"""The writer the injector's parts (`parts`) write their G-code through: lines, the head's position
and the time they take. `Writer` writes and counts; `render.CheckedWriter` also refuses moves that
would touch the print or leave the printer's volume; with `record=False` a writer only counts
(the time estimate runs the same phases as a real block).

Units: positions mm, speeds mm/s, E in E units (the firmware's), E speeds in E units/s.
"""

import math
import re

from . import motion
from .state import Tracker

#: Seconds a tool change takes, and a fork snippet line when the head's position is unknown (the
#: firmware's own motion is unknown); a snippet's moves from a known position are timed as moves.
TOOL_CHANGE_S = 1.0
SNIPPET_LINE_S = 0.5
MARK = ";MAGNETOPHORETIC"


class RenderError(ValueError):
    """A block cannot be written safely with these settings."""


def split_e(units, limit):
    """`units` of E as equal moves of at most `limit` each (the firmware's EXTRUDE_MAXLENGTH)."""
    if abs(units) < 1e-9:
        return []
    pieces = max(1, int(math.ceil(abs(units) / limit - 1e-9)))
    return [units / pieces] * pieces


def num(value, places=3):
    """Fixed-point text without trailing zeros: 1.50000 -> '1.5', -0.0 -> '0'; RenderError for NaN
    and infinity (a move must not silently vanish or turn into text the firmware misreads)."""
    if not math.isfinite(value):
        raise RenderError("a G-code number would be %r" % value)
    text = "%.*f" % (places, value)
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text in ("-0", "", "-") else text


def _dwell_s(line):
    """Seconds of a G4 line (P milliseconds, S seconds), 0 for any other line."""
    m = re.match(r"(?i)G0*4\b(.*)", line.split(";")[0].strip())
    if not m:
        return 0.0
    words = dict((k.upper(), float(v)) for k, v in re.findall(r"(?i)([PS])\s*(\d+(?:\.\d*)?)", m.group(1)))
    return words.get("S", 0.0) + words.get("P", 0.0) / 1000.0


class Writer:
    """Lines of G-code in order, the nozzle's position (None: unknown) and the seconds they take."""

    def __init__(self, settings, x=None, y=None, z=None, record=True, marks=False, label="injector"):
        """`record` False: count time only; `marks`: write the ;MAGNETOPHORETIC comments and the
        host's @-commands (a block's; the injector panel sends neither)."""
        self.s = settings
        self.label = label
        self.record = record
        self.marks = marks
        self.lines = []
        self.seconds = 0.0
        # where the seconds go: {phase: seconds}, the phase named by the block's writer (`phase`)
        self.phase = "other"
        self.phases = {}
        self.x, self.y, self.z = x, y, z
        self.needle_down = False
        self.ox = settings["injector.tip_offset_x"]
        self.oy = settings["injector.tip_offset_y"]
        self.drop = settings["injector.tip_drop"]
        self.limits = motion.limits(settings)

    def emit(self, line, seconds=0.0):
        if self.record:
            self.lines.append(line)
        self._count(seconds)

    def _count(self, seconds):
        self.seconds += seconds
        if seconds:
            self.phases[self.phase] = self.phases.get(self.phase, 0.0) + seconds

    def mark(self, text):
        """A ;MAGNETOPHORETIC comment (what the simulator and the user read)."""
        if self.marks:
            self.emit("%s %s" % (MARK, text))

    def host(self, line):
        """An @-command for the host (OctoPrint's plugin hooks; firmware never sees it)."""
        if self.marks:
            self.emit(line)

    def move(self, x=None, y=None, z=None, speed=None, why="travel"):
        """Straight G0 move of the nozzle to (x, y, z) at `speed` mm/s (an omitted axis stays)."""
        nx = self.x if x is None else x
        ny = self.y if y is None else y
        nz = self.z if z is None else z
        self.check((self.x, self.y, self.z), (nx, ny, nz), why)
        words = ["G0"]
        for letter, value, old in (("X", x, self.x), ("Y", y, self.y), ("Z", z, self.z)):
            if value is not None and (old is None or abs(value - old) > 1e-9):
                words.append("%s%s" % (letter, num(value)))
        if len(words) == 1:
            return
        words.append("F%s" % num(speed * 60.0, 1))
        # the F asked for goes into the file (the firmware caps it itself); the time is the capped move's
        known = None not in (self.x, self.y, self.z, nx, ny, nz)
        seconds = motion.move(nx - self.x, ny - self.y, nz - self.z, speed, self.limits) if known else 0.0
        self.emit(" ".join(words), seconds)
        self.x, self.y, self.z = nx, ny, nz

    def lift(self, dz, speed):
        """Move Z by `dz` relative to wherever the head is (G91 ... G90): for when X/Y/Z are unknown."""
        self.emit("G91")
        self.emit("G0 Z%s F%s" % (num(dz), num(speed * 60.0, 1)), motion.move(0.0, 0.0, dz, speed, self.limits))
        self.emit("G90")
        if self.z is not None:
            self.z += dz

    def check(self, start, end, why):
        """Refuse a move (RenderError); this writer refuses none."""

    def extrude(self, units, speed_units_s, comment=""):
        """Relative E move (M83 active) of `units`, split to the firmware's per-move limit."""
        for i, step in enumerate(split_e(units, self.s.e_move_limit)):
            self.emit("G1 E%s F%s%s" % (num(step, 5), num(speed_units_s * 60.0, 4), comment if i == 0 else ""),
                      motion.extrude(step, speed_units_s, self.limits))

    def dwell(self, ms):
        if ms > 0:
            self.emit("G4 P%d" % ms, ms / 1000.0)

    def snippet(self, text, state_like, what):
        """Run a user G-code snippet (fork moves), following and checking every move in it when the
        position is known; as plain lines when it is not."""
        lines = [raw.strip() for raw in text.splitlines() if raw.strip()]
        if None in (self.x, self.y, self.z):
            for line in lines:
                self.emit(line, SNIPPET_LINE_S)
            return
        tracker = Tracker(state_like.copy(x=self.x, y=self.y, z=self.z, absolute_xyz=True))
        for line in lines:
            before = (tracker.state.x, tracker.state.y, tracker.state.z)
            tracker.feed(line)
            after = (tracker.state.x, tracker.state.y, tracker.state.z)
            if None in after:
                raise RenderError("%s: the %s G-code homes an axis (%r); fork moves must be plain moves"
                                  % (self.label, what, line))
            self.check(before, after, what)
            feed = tracker.state.f
            moved = [b - a for a, b in zip(before, after)]
            seconds = motion.move(*moved, feed / 60.0, self.limits) if feed and any(moved) else _dwell_s(line)
            self.emit(line, seconds)
        self.x, self.y, self.z = tracker.state.x, tracker.state.y, tracker.state.z
        if not tracker.state.absolute_xyz:
            self.emit("G90")
