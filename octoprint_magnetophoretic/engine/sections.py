"""What every slicer's reader shares: the printer state followed through the sections of a file,
the layers found in them, the exact line-by-line path, a scan split between two processes joined
again, and the result (`layers.Scan`). A reader (`cura`, `prusa`) subclasses `SectionScanner` with
its `section()` and its comment `marks`.
"""

import re

import numpy as np

from . import mark
from .layers import GcodeError, Scan, grow_box, merge_box
from .state import State, Tracker, cura_marks

# Commands that change modes or positions in ways the fast path does not follow. Cura writes
# commands upper-case at the start of a line; anything else takes the exact path.
# an injection block of a processed file: it leaves the print's state as it found it, and its
# syringe moves are not the print's (they would widen the body's walls by the dump area)
_BLOCK = re.compile(rb";MAGNETOPHORETIC BEGIN layer[^\n]*\n.*?;MAGNETOPHORETIC END layer[^\n]*", re.DOTALL)
_SPECIAL = re.compile(rb"\n(?:G9[0-2]|G1[01]|G[23] |G28|M8[23]|T\d)")
_G92_XYZ = re.compile(rb"\nG92 [^\n;]*[XYZ]")
_FAST_OK = (b"\nG10", b"\nG11", b"\nG92")
# numbers as slicers write them: Cura "0.5", PrusaSlicer ".5"
_ZWORD = re.compile(rb" Z(-?(?:\d+\.?\d*|\.\d+))")
# Slicers write moves as G1 [F] X Y [Z] E: an X Y pair directly followed by a positive E is an extrusion.
_EXTRUDE = re.compile(rb" Y-?[\d.]+(?: Z-?[\d.]+)? E\.?\d")
_XYE = re.compile(rb"X-?[\d.]+ Y-?[\d.]+(?= (?:Z-?[\d.]+ )?E\.?\d)")
# Outer walls are a third of a typical file; their extents change little from one layer to the
# next, so the fast path measures them once per WALL_STEP of height (and on the first and last layers).
WALL_STEP = 0.5
# Kinds whose XY extents bound what is printed (inner walls, skin and infill lie inside them), in
# the engine's words (Cura's): each reader's `marks` names what it prints with them.
OUTLINE_TYPES = ("WALL-OUTER", "SKIRT", "SUPPORT", "SUPPORT-INTERFACE", "SUPPORT-INFILL", "PRIME-TOWER",
                 "SUPPORT-ROOF", "SUPPORT-BOTTOM")
# Kinds that hold an object up (a raft too) but are not the object: a layer of only these does
# not print its object (PrusaSlicer prints them inside the object's label, Cura as NONMESH).
SUPPORT_TYPES = ("SUPPORT", "SUPPORT-INTERFACE", "SUPPORT-INFILL", "SUPPORT-ROOF", "SUPPORT-BOTTOM")


class SectionScanner:
    #: The reader's layer marker: it begins each layer section.
    SECTION = b"\n;LAYER:"
    NO_LAYERS = "the file has no layer markers, so its layers cannot be found"
    #: The reader's comment parser (see state.cura_marks), and the lines it reads on the regex path.
    marks = staticmethod(cura_marks)
    MARKS = re.compile(rb"\n;(?:TYPE|MESH):[^\r\n]*")

    def __init__(self, info):
        self.info = info
        self.state = State()
        self.layers = []
        self.meshes = []
        self.groups = 0
        self.relative_e = False
        self.fw_retraction = False
        self.max_z = 0.0
        self.saw_end = False
        self.processed = info["processed"]
        self.settings = {}
        self.measured_top = float("-inf")

    # -- one section: the start G-code, a layer (from its marker on), or the last layer and the end
    def section(self, data, offset, final):
        """Read the section `data` found at byte `offset`; `final`: the file's last."""
        if mark.BLOCK in data:  # an injection block: processed once already
            self.processed = True
        self._count(data)
        if not data.startswith(self.SECTION):
            self._slow(data)  # start G-code
            if final:
                raise GcodeError(self.NO_LAYERS)
            return
        layer = self._new_layer(data)
        end = len(data) + 1  # after the newline that ends this layer's last line
        tail = b""
        if final:
            end = self._last_end(data)  # where the end G-code begins
            tail, data = data[end:], data[:end]
            self.saw_end = True
        layer.end = offset + end
        if self.processed and b";MAGNETOPHORETIC BEGIN layer" in data:
            data = _BLOCK.sub(b"", data)
        self._layer(data, layer, final)
        layer.state = self.state.copy()
        self.layers.append(layer)
        if tail:
            self._slow(tail)
            self.settings = self._settings(tail)

    # the reader's parts of a section
    def _count(self, data):
        """Count what a section tells before its layer is read (Cura: mesh groups)."""

    def _new_layer(self, data):
        """The `layers.Layer` that the layer section `data` begins (its end is set after)."""
        raise NotImplementedError

    def _last_end(self, data):
        """Where in the last layer's section `data` the end G-code begins; GcodeError if it does not."""
        raise NotImplementedError

    def _settings(self, tail):
        """{key: value} of the slicer's settings in the end of the file `tail`."""
        return {}

    # -- a layer: the regex path where it can follow the layer, else the exact one
    def _layer(self, data, layer, final):
        specials = [(m.start(), m.group()) for m in _SPECIAL.finditer(data)]
        if (not self.state.absolute_xyz or any(tok not in _FAST_OK for _, tok in specials)
                or (specials and _G92_XYZ.search(data))):
            self._slow(data, layer)
        else:
            self._fast(data, layer, final, specials)

    def _mark(self, match, mesh, kind):
        """(mesh, kind) after the comment line `match` of `MARKS` (read by `marks`)."""
        state = State(mesh=mesh, type=kind)
        self.marks(match.group(0).strip().decode("utf-8", "replace"), state)
        self._add_mesh(state.mesh)
        return state.mesh, state.type

    # -- exact path
    def _slow(self, data, layer=None):
        tracker = Tracker(self.state, self.marks)
        for raw in data.split(b"\n"):
            tracker.feed(raw.decode("utf-8", "replace"))
        for name in tracker.names:
            self._add_mesh(name)
        self.state = tracker.state
        if not self.state.absolute_e:
            self.relative_e = True
        if self.state.fw_retracted or b"\nG10" in data:
            self.fw_retraction = True
        if layer is None:
            return
        tops = [z for z, _, _, _, _ in tracker.extrusions]
        if tops:
            layer.top = max(tops)
            self.max_z = max(self.max_z, layer.top)
        for z, x, y, mesh, kind in tracker.extrusions:
            if mesh and mesh != "NONMESH" and kind not in SUPPORT_TYPES:
                layer.meshes.add(mesh)
            if kind == "WALL-OUTER" and mesh and mesh != "NONMESH":
                layer.walls[mesh] = grow_box(layer.walls.get(mesh), x, y, x, y)
                layer.samples.setdefault(mesh, []).append((x, y))
            if kind in OUTLINE_TYPES:
                layer.outline = grow_box(layer.outline, x, y, x, y)
        for mesh, pts in layer.samples.items():
            layer.samples[mesh] = _thin(np.array(pts, dtype=np.float64))

    # -- regex path for plain layers (absolute XYZ, no mode changes)
    def _fast(self, data, layer, final, specials):
        start = self.state
        end = start.copy()
        fw = [tok for _, tok in specials if tok != b"\nG92"]
        if fw:
            end.fw_retracted = fw[-1] == b"\nG10"
        zs = []
        for m in _ZWORD.finditer(data):
            begin = data.rfind(b"\n", 0, m.start()) + 1
            if data[begin:begin + 3] in (b"G0 ", b"G1 ") and data.find(b";", begin, m.start()) < 0:
                zs.append((begin, float(m.group(1))))
        bounds = [0] + [p for p, _ in zs] + [len(data)]
        values = [start.z] + [z for _, z in zs]
        top = None
        for i, z in enumerate(values):
            if z is not None and (top is None or z > top) and _EXTRUDE.search(data, bounds[i], bounds[i + 1]):
                top = z
        if zs:
            end.z = zs[-1][1]
        layer.top = top
        if top is not None:
            self.max_z = max(self.max_z, top)
        measure = final or layer.index < 2 or top is None or top - self.measured_top >= WALL_STEP
        if measure and top is not None:
            self.measured_top = top
        # sections by the reader's marks (walls are measured on some layers only)
        marks = list(self.MARKS.finditer(data))
        mesh, kind = start.mesh, start.type
        cuts = [0] + [m.start() for m in marks] + [len(data)]
        for i in range(len(cuts) - 1):
            if i > 0:
                mesh, kind = self._mark(marks[i - 1], mesh, kind)
            if (mesh and mesh != "NONMESH" and mesh not in layer.meshes and kind not in SUPPORT_TYPES
                    and _EXTRUDE.search(data, cuts[i], cuts[i + 1])):
                layer.meshes.add(mesh)
            if measure and (kind == "WALL-OUTER" and mesh and mesh != "NONMESH" or kind in OUTLINE_TYPES):
                box, pts = _xy_box(data, cuts[i], cuts[i + 1])
                if box is None:
                    continue
                if kind == "WALL-OUTER" and mesh and mesh != "NONMESH":
                    layer.walls[mesh] = merge_box(layer.walls.get(mesh), box)
                    old = layer.samples.get(mesh)
                    layer.samples[mesh] = _thin(pts if old is None else np.vstack([old, pts]))
                if kind in OUTLINE_TYPES:
                    layer.outline = merge_box(layer.outline, box)
        end.mesh, end.type = mesh, kind
        _end_position(data, start, end)
        self.state = end

    # -- two-process scans
    def export(self):
        return {"layers": self.layers, "meshes": self.meshes, "groups": self.groups, "relative_e": self.relative_e,
                "fw_retraction": self.fw_retraction, "max_z": self.max_z, "saw_end": self.saw_end,
                "processed": self.processed, "settings": self.settings}

    def join(self, other, handle, split, size, feed):
        """Append the child's scan of the rest of the file. The child began with an unknown printer
        state, so its first layers are scanned again here (`feed(handle, scanner, start, stop,
        progress, size, final)` feeds bytes) until the states agree."""
        layers = other["layers"]
        base_groups = self.groups
        adopted = None
        shift = 0.0
        for i, theirs in enumerate(layers):
            start = layers[i - 1].end - 1 if i else split
            last = i == len(layers) - 1
            stop = size if last else theirs.end - 1
            feed(handle, self, start, stop, None, size, final=last)
            if last:
                break
            mine = self.layers[-1]
            if not mine.state.absolute_e:
                # relative E: the coordinate is a running sum the child began from 0
                shift = mine.state.e - theirs.state.e
                theirs.state = theirs.state.copy(e=mine.state.e)
            if mine.end == theirs.end and mine.state == theirs.state and mine.top == theirs.top:
                adopted = i + 1
                break
        if adopted is not None:
            for theirs in layers[adopted:]:
                theirs.index = len(self.layers)
                theirs.group += base_groups
                if shift and not theirs.state.absolute_e:
                    theirs.state = theirs.state.copy(e=theirs.state.e + shift)
                self.layers.append(theirs)
            self.state = layers[-1].state
            self.settings = other["settings"]
            self.saw_end = other["saw_end"]
        for name in other["meshes"]:
            self._add_mesh(name)
        self.groups = base_groups + other["groups"]
        self.relative_e = self.relative_e or other["relative_e"]
        self.fw_retraction = self.fw_retraction or other["fw_retraction"]
        self.max_z = max(self.max_z, other["max_z"])
        self.processed = self.processed or other["processed"]

    def _add_mesh(self, name):
        if name and name != "NONMESH" and name not in self.meshes:
            self.meshes.append(name)

    def result(self, size):
        if not self.layers:
            raise GcodeError("the file has no %s markers" % self.SECTION[1:].decode())
        if not self.saw_end:
            raise GcodeError("the file is truncated: the end G-code is missing")
        return Scan(size=size, line_ending=self.info["line_ending"], generator=self.info["generator"],
                    flavor=self.info["flavor"], layers=self.layers, meshes=self.meshes,
                    groups=max(self.groups, 1), processed=self.processed, header_end=self.info["header_end"],
                    relative_e=self.relative_e, firmware_retraction=self.fw_retraction, max_z=self.max_z,
                    settings=self.settings, slicer=self.info.get("slicer", "Cura"))


#: Outer-wall points kept per layer and mesh for comparing the shape with the design.
SAMPLES = 96


def _thin(points):
    if len(points) <= SAMPLES:
        return points
    return points[np.linspace(0, len(points) - 1, SAMPLES).round().astype(int)]




def _xy_box(data, lo, hi):
    pairs = _XYE.findall(data, lo, hi)
    if not pairs:
        return None, None
    arr = np.array(b" ".join(pairs).translate(None, b"XY").split(), dtype=np.float64).reshape(-1, 2)
    mins = arr.min(axis=0)
    maxs = arr.max(axis=0)
    return [mins[0], mins[1], maxs[0], maxs[1]], arr


def _end_position(data, start, end):
    """Fill X, Y, E, F, firmware-retraction and retraction state of `end` from the last lines of
    `data` (a layer without mode changes)."""
    for axis in (b" X", b" Y", b" F"):
        value = _last_word(data, axis)
        if value is not None:
            setattr(end, axis[1:].decode().lower(), value)
    begin, code = _last_e_event(data, len(data))
    if code is None:
        return
    if code.startswith(b"G92"):
        end.e = _word(code, b" E")
    elif start.absolute_e:
        end.e = _word(code, b" E")
    # the retraction state follows from the last E move and the E value before it
    while code is not None and code.startswith(b"G92"):
        begin, code = _last_e_event(data, begin)
    if code is None:
        return
    if b" X" in code or b" Y" in code or b" Z" in code:
        end.retracted = 0.0
        return
    value = _word(code, b" E")
    if start.absolute_e:
        _, before = _last_e_event(data, begin)
        delta = value - (_word(before, b" E") if before is not None else start.e)
    else:
        delta = value
    if delta < 0:
        end.retracted = -delta
    elif delta > 0:
        end.retracted = 0.0


def _line_at(data, pos):
    begin = data.rfind(b"\n", 0, pos) + 1
    stop = data.find(b"\n", pos)
    return begin, data[begin:stop if stop >= 0 else len(data)]


def _last_word(data, word):
    pos = len(data)
    while True:
        pos = data.rfind(word, 0, pos)
        if pos < 0:
            return None
        begin, line = _line_at(data, pos)
        comment = line.find(b";")
        if line[:3] in (b"G0 ", b"G1 ") and (comment < 0 or pos - begin < comment):
            return _word(line, word)
        pos = begin


def _last_e_event(data, stop):
    """(line start, code) of the last G1 … E or G92 E line before `stop`, or (-1, None)."""
    pos = stop
    while True:
        pos = data.rfind(b" E", 0, pos)
        if pos < 0:
            return -1, None
        begin, line = _line_at(data, pos)
        code = line.split(b";", 1)[0]
        if (line[:3] == b"G1 " or line[:4] == b"G92 ") and b" E" in code:
            return begin, code
        pos = begin


def _word(line, word):
    code = line.split(b";", 1)[0]
    i = code.find(word) + len(word)
    j = i
    while j < len(code) and code[j:j + 1] not in (b" ", b"\t", b"\r"):
        j += 1
    return float(code[i:j])
