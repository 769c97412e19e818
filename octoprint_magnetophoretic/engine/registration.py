"""Find the design in the G-code's frame from the G-code itself.

A slicer moves the body on the bed (CuraEngine's command line by half the bed), drops it to
z = 0 and may lift it onto a raft; it never rotates or scales it without being asked. So the frame is a
translation: XY from the body's outer-wall extents, Z from the first body layer. Sizes and a few
cross-sections are compared with the design, and anything else (a rotated, scaled or different
model) is refused.
"""

import re
from dataclasses import dataclass, field

import numpy as np

from .prusa import UNLABELED
from .scan import GcodeError
from .text import shown

#: Outer walls are printed half a line width inside the model outline, mm.
WALL_INSET = 0.2
#: Cross-sections compared with the design.
SHAPE_SAMPLES = 8


class RegistrationError(GcodeError):
    """The G-code was not sliced from this design's body (or not as it was designed)."""


@dataclass
class Registration:
    mesh: str                   # the body's name in the G-code (Cura's ;MESH:, PrusaSlicer's object label)
    offset: np.ndarray          # (3,) float, mm: print = design + offset
    bottom: float               # Z of the body's bottom in the print frame, mm
    layers: list                # body layers: [(scan.Layer, top, thickness)] in print order
    warnings: list = field(default_factory=list)

    def to_print(self, points):
        return np.asarray(points, dtype=float) + self.offset


def register(scan, design, tolerance=1.0, first_layer_height=None):
    """Return the Registration of `design` in `scan`, or raise RegistrationError."""
    warnings = []
    if scan.groups > 1:
        raise RegistrationError("the file prints %d objects one at a time; injection blocks would travel "
                                "over finished objects: slice with print sequence 'all at once'" % scan.groups)
    mesh = _pick_mesh(scan, design, warnings)
    ext = scan.extents(mesh)
    if ext is None:
        raise RegistrationError("the body %s has no outer walls in the G-code" % shown(mesh))
    lo, hi = design.body_bounds
    dsize = hi[:2] - lo[:2]
    gsize = np.array([ext[2] - ext[0], ext[3] - ext[1]]) + 2 * WALL_INSET
    if np.any(np.abs(gsize - dsize) > tolerance):
        swapped = np.all(np.abs(gsize[::-1] - dsize) <= tolerance)
        raise RegistrationError(
            "the sliced body is %.1f x %.1f mm but the design's body is %.1f x %.1f mm: %s"
            % (gsize[0], gsize[1], dsize[0], dsize[1],
               "it was rotated by 90 degrees in the slicer" if swapped else
               "the G-code does not label its objects, so everything on the plate counts as the body: turn on "
               "Label objects (PrusaSlicer: Print Settings > Output options)" if mesh == UNLABELED else
               "it was scaled in the slicer, or the G-code belongs to another model"))
    centre_g = np.array([(ext[0] + ext[2]) / 2.0, (ext[1] + ext[3]) / 2.0])
    centre_d = (lo[:2] + hi[:2]) / 2.0
    body = scan.body_layers(mesh)
    if not body:
        raise RegistrationError("the body %s prints in no layer" % shown(mesh))
    raft = any(layer.number < 0 for layer in scan.layers)
    first = body[0]
    height = hi[2] - lo[2]
    if not raft:
        bottom = 0.0
    else:
        t0 = first_layer_height or first.height or _setting(scan, "layer_height_0")
        if t0:
            bottom = first.top - t0
        else:
            # Cura keeps a layer when its middle lies inside the model: the top layer's top is
            # within half a layer of the model's top.
            bottom = body[-1].top - height
            warnings.append("raft without the first layer height in the file: Z registered from the body's "
                            "top, within half a layer")
    last_top = max(layer.top for layer in body if layer.top is not None)
    thickness = _layer_thickness(scan)
    if abs((last_top - bottom) - height) > max(tolerance, thickness):
        raise RegistrationError("the sliced body is %.2f mm tall but the design's body is %.2f mm: it was "
                                "scaled in the slicer, or the G-code belongs to another model"
                                % (last_top - bottom, height))
    offset = np.array([centre_g[0] - centre_d[0], centre_g[1] - centre_d[1], bottom - lo[2]])
    layers = []
    previous = bottom
    for layer in scan.layers[first.index:]:
        if layer.top is None:
            continue
        layers.append((layer, layer.top, max(layer.top - previous, 1e-3)))
        previous = layer.top
    reg = Registration(mesh=mesh, offset=offset, bottom=bottom, layers=layers, warnings=warnings)
    _check_shape(scan, design, reg, tolerance)
    return reg


def _pick_mesh(scan, design, warnings):
    names = scan.meshes
    wanted = design.body_file
    for name in names:
        if _base(name) == wanted:
            return name
    if names == [UNLABELED]:
        warnings.append("the G-code does not label its objects: its outer perimeters are taken as the body (turn "
                        "on Label objects in PrusaSlicer's Print Settings > Output options to be sure)")
        return names[0]
    if len(names) == 1:
        warnings.append("the G-code's body is %s, the design's is %r; using it" % (shown(names[0]), wanted))
        return names[0]
    if not names:
        raise RegistrationError("the G-code names no objects (Cura's ;MESH:, PrusaSlicer's object labels), so the "
                                "body cannot be found")
    raise RegistrationError("the G-code holds %d meshes (%s) and none is the design's body %r"
                            % (len(names), ", ".join(shown(_base(n)) for n in names[:5]), wanted))


def _base(name):
    return re.split(r"[\\/]", name)[-1]


def _setting(scan, key):
    value = scan.settings.get(key)
    try:
        return float(value) if value is not None else None
    except ValueError:
        return None


def _layer_thickness(scan):
    tops = sorted({round(layer.top, 4) for layer in scan.layers if layer.top is not None})
    if len(tops) < 2:
        return 0.3
    return float(np.median(np.diff(tops)))


def _check_shape(scan, design, reg, tolerance):
    """Compare a few layers' outer-wall points with the design body's cross-sections there.

    Extents alone miss a body turned by 180 degrees or mirrored; wall points that do not lie on
    the design's outline at that height do not.
    """
    import shapely

    from geometry.meshes import section_segments

    measured = [(layer, top, thick) for layer, top, thick in reg.layers if reg.mesh in layer.samples]
    if len(measured) < 3:
        return
    picks = np.unique(np.linspace(1, len(measured) - 2, min(SHAPE_SAMPLES, len(measured) - 2)).round().astype(int))
    body = design.body_triangles()
    spans = body[:, :, 2].min(axis=1), body[:, :, 2].max(axis=1)
    for i in picks:
        layer, top, thick = measured[i]
        z = top - thick / 2.0 - reg.offset[2]
        segments = section_segments(body, z, spans)
        if len(segments) == 0:
            continue
        outline = shapely.multilinestrings(shapely.linestrings(segments))
        pts = np.asarray(layer.samples[reg.mesh]) - reg.offset[:2]
        dist = shapely.distance(outline, shapely.points(pts))
        off = float(np.quantile(dist, 0.9))
        if off > tolerance + WALL_INSET:
            raise RegistrationError("at z = %.2f mm the sliced body's walls lie %.1f mm off the design's outline: it "
                                    "was rotated or mirrored in the slicer, or the G-code belongs to another model"
                                    % (top, off))
