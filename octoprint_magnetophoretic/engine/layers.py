"""What a scan of slicer G-code finds: its layers (real tops, extents, the printer state at each
insertion point) and the errors of files the engine cannot process. Slicer-neutral data; the
readers (`cura`, `prusa`) fill it in.
"""

from dataclasses import dataclass, field

from .state import State


class GcodeError(ValueError):
    """The file is not G-code this engine can process; the message says why."""


class ForeignGcode(GcodeError):
    """G-code from another slicer: the plugin passes it through untouched."""


@dataclass
class Layer:
    index: int                 # order of appearance, 0-based
    number: int                # the slicer's layer number (Cura's ;LAYER:), negative for raft layers
    group: int                 # mesh group (more than one with "one at a time")
    end: int                   # byte offset of the insertion point after this layer
    top: float = None          # highest Z of the layer's extrusion, mm (None: no extrusion)
    state: State = None        # printer state at `end`
    meshes: set = field(default_factory=set)   # meshes printed in this layer
    walls: dict = field(default_factory=dict)  # mesh name -> [minx, miny, maxx, maxy] of its outer walls
    samples: dict = field(default_factory=dict)  # mesh name -> (n, 2) float: some outer-wall points, mm
    outline: list = None       # [minx, miny, maxx, maxy] of every outline-type extrusion
    height: float = None       # the layer's thickness as the slicer states it (PrusaSlicer's ;HEIGHT:), mm
    clock: float = None        # the slicer's print clock at the layer's end, s (only differences count:
                               # Cura's ;TIME_ELAPSED, less PrusaSlicer's M73 remaining time, or without
                               # M73 its estimate of the print shared out by `moves_s`; None: not given)
    moves_s: float = None      # PrusaSlicer without M73: the time of the layer's moves at their feed rates, s;
                               # kept only where the clock was estimated from it (None otherwise)


@dataclass
class Scan:
    size: int
    line_ending: bytes
    generator: str
    flavor: str
    layers: list
    meshes: list
    groups: int
    processed: bool
    header_end: int            # byte offset after the slicer's header line(s) (where our header goes)
    relative_e: bool
    firmware_retraction: bool
    max_z: float
    settings: dict = field(default_factory=dict)  # the slicer's settings in the file (Cura's ;SETTING_3, PrusaSlicer's config block)
    slicer: str = "Cura"       # the slicer family: "Cura" or "PrusaSlicer" (SuperSlicer, OrcaSlicer)

    def body_layers(self, mesh):
        return [layer for layer in self.layers if mesh in layer.meshes]

    def extents(self, mesh):
        """[minx, miny, maxx, maxy] of `mesh`'s outer walls over all layers, or None."""
        boxes = [layer.walls[mesh] for layer in self.layers if mesh in layer.walls]
        return union_boxes(boxes)

    def footprint(self):
        """[minx, miny, maxx, maxy] of everything printed (outer walls, skirt, brim, support)."""
        return union_boxes([layer.outline for layer in self.layers if layer.outline] +
                           [b for layer in self.layers for b in layer.walls.values()])


# boxes are [minx, miny, maxx, maxy] in mm; None is the empty box
def grow_box(box, x0, y0, x1, y1):
    if box is None:
        return [x0, y0, x1, y1]
    return [min(box[0], x0), min(box[1], y0), max(box[2], x1), max(box[3], y1)]


def merge_box(box, other):
    return grow_box(box, *other)


def union_boxes(boxes):
    box = None
    for b in boxes:
        if b is not None:
            box = merge_box(box, b)
    return box
