"""Printer state that a G-code line assumes, and a line-by-line tracker of it (Marlin semantics).

The tracker is the slow, exact path of the scanner: it runs over the start G-code, the end
G-code and any layer that contains mode changes (G90/G91, M82/M83, G92, G10/G11, T).
"""

import copy as _copy
from dataclasses import dataclass


@dataclass
class State:
    """What the next line of the file assumes about the printer.

    Positions in mm (logical coordinates), `e` in E units, `f` in mm/min; None = never set.
    `retracted` is the manual (G1 E-) retraction currently applied, in mm of filament.
    """

    x: float = None
    y: float = None
    z: float = None
    e: float = 0.0
    f: float = None
    absolute_xyz: bool = True
    absolute_e: bool = True
    tool: int = 0
    fw_retracted: bool = False
    retracted: float = 0.0
    mesh: str = None
    type: str = None

    def copy(self, **changes):
        clone = _copy.copy(self)  # shallow: every field is immutable; dataclasses.replace is 3x slower
        for key, value in changes.items():
            setattr(clone, key, value)
        return clone


def split_words(code):
    """'G1 X1.5 Y2 E0.1' -> ('G1', {'X': 1.5, 'Y': 2.0, 'E': 0.1}); comments already removed."""
    parts = code.split()
    if not parts:
        return None, {}
    cmd = parts[0].upper()
    words = {}
    for part in parts[1:]:
        letter = part[:1].upper()
        if not letter.isalpha():
            continue
        try:
            words[letter] = float(part[1:]) if len(part) > 1 else None
        except ValueError:
            words[letter] = None
    return cmd, words


def normalize_command(cmd):
    """'G01' -> 'G1', 'g0' -> 'G0'."""
    if len(cmd) > 1 and cmd[0] in "GMT" and cmd[1:].isdigit():
        return cmd[0] + str(int(cmd[1:]))
    return cmd


class Tracker:
    """Follows `State` through G-code lines (str, no line ending) the way Marlin would.

    Also reports, per extruding move, the Z it ran at and its XY end point, so the scanner can
    find layer tops and extents with the same code on the slow path.
    """

    def __init__(self, state=None, marks=None):
        self.state = state.copy() if state else State()
        self.extrusions = []  # (z, x, y, mesh, type) per extruding XY move
        self.marks = marks or cura_marks
        self.names = []  # object names the comments named, in order

    def feed(self, line):
        s = self.state
        stripped = line.strip()
        if stripped.startswith(";"):
            mesh = s.mesh
            self.marks(stripped, s)
            if s.mesh != mesh and s.mesh and s.mesh != "NONMESH" and s.mesh not in self.names:
                self.names.append(s.mesh)
            return
        code = stripped.split(";", 1)[0]
        cmd, words = split_words(code)
        if cmd is None:
            return
        cmd = normalize_command(cmd)
        if cmd in ("G0", "G1"):
            self._move(cmd, words)
        elif cmd == "G90":
            s.absolute_xyz = True
            s.absolute_e = True
        elif cmd == "G91":
            s.absolute_xyz = False
            s.absolute_e = False
        elif cmd == "M82":
            s.absolute_e = True
        elif cmd == "M83":
            s.absolute_e = False
        elif cmd == "G92":
            # Marlin 2.0 (G92.cpp) sets only the axes given with a value: a bare G92 changes nothing
            for axis in "XYZE":
                if axis in words and words[axis] is not None:
                    setattr(s, axis.lower(), words[axis])
        elif cmd == "G10":
            s.fw_retracted = True
        elif cmd == "G11":
            s.fw_retracted = False
        elif cmd == "G28":
            axes = [a for a in "XYZ" if a in words] or list("XYZ")
            for axis in axes:
                setattr(s, axis.lower(), None)
        elif cmd[0] == "T" and cmd[1:].isdigit():
            s.tool = int(cmd[1:])

    def _move(self, cmd, words):
        s = self.state
        if words.get("F") is not None:
            s.f = words["F"]
        new = {}
        for axis in "XYZ":
            value = words.get(axis)
            if value is None:
                continue
            old = getattr(s, axis.lower())
            if s.absolute_xyz or old is None:
                new[axis] = value
            else:
                new[axis] = old + value
        e_word = words.get("E")
        de = 0.0
        if e_word is not None:
            de = e_word - s.e if s.absolute_e else e_word
            s.e = e_word if s.absolute_e else s.e + e_word
        has_xy = "X" in new or "Y" in new
        for axis, value in new.items():
            setattr(s, axis.lower(), value)
        if e_word is not None and not has_xy and "Z" not in new:
            # E-only move: a retraction or the prime that undoes one
            if de < 0:
                s.retracted += -de
            elif de > 0:
                s.retracted = max(0.0, s.retracted - de)
        elif has_xy and de > 0 and s.z is not None:
            s.retracted = 0.0
            self.extrusions.append((s.z, s.x, s.y, s.mesh, s.type))


def cura_marks(comment, state):
    """Cura's comments that say what is printed: `;MESH:name`, `;TYPE:kind`. A reader's `marks`
    sets `state.mesh` (the object printed; None, or Cura's NONMESH, for none) and `state.type` (one
    of Cura's kind names, which the engine uses for every slicer) from one comment line."""
    if comment.startswith(";MESH:"):
        state.mesh = comment[6:].strip()
    elif comment.startswith(";TYPE:"):
        state.type = comment[6:].strip()
