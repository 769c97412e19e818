"""Own cell cross-sections from SVG files: a cell outline drawn in any vector editor.

The SVG is read with svgelements (pure Python, MIT; it applies the viewBox, units and every
transform, and turns each shape, arcs and curves included, into one path), never fetched from or
run: external references, images and scripts are not followed, and a file that declares entities
is refused before parsing (no entity expansion). The outline is the first closed subpath of the
first shape; it is normalised to the cells' own convention (`cells.Outline`).
"""

import io

import numpy as np

from .cells import CellBoundsError, Outline

#: Largest SVG file read, bytes.
MAX_BYTES = 1 << 20
#: Points per curved segment (arcs, Béziers) when flattened.
CURVE_STEPS = 16


class OutlineError(CellBoundsError):
    """An SVG file gives no usable cell outline; the message says why."""


def read_svg(data, name="the SVG file"):
    """The `cells.Outline` of an SVG file's first shape (`data`: bytes)."""
    if len(data) > MAX_BYTES:
        raise OutlineError("%s is %d kB, more than the %d kB an outline may take" % (name, len(data) // 1024,
                                                                                       MAX_BYTES // 1024))
    if b"<!ENTITY" in data or b"<!entity" in data:
        raise OutlineError("%s declares XML entities, which are not read (they can expand without bound)" % name)
    try:
        import svgelements
    except ImportError as exc:  # pragma: no cover - an install without the dependency
        raise OutlineError("reading SVG outlines needs svgelements: %s" % exc) from None
    try:
        svg = svgelements.SVG.parse(io.BytesIO(data))
        shapes = [e for e in svg.elements() if isinstance(e, svgelements.Shape)
                  and not isinstance(e, svgelements.Text)]
    except Exception as exc:  # the parser raises many kinds of errors on broken files
        raise OutlineError("%s is not a readable SVG file (%s)" % (name, str(exc)[:200] or type(exc).__name__)) from None
    for shape in shapes:
        points = _first_closed(svgelements, svgelements.Path(shape))
        if points is not None:
            return Outline.from_points(points, name)
    raise OutlineError("%s holds no closed shape (a path ending in Z, a polygon, rectangle, circle or ellipse)"
                       % name)


def _first_closed(svgelements, path):
    """(k, 2) points of the path's first closed subpath (curves flattened), or None."""
    points, closed = [], False
    for seg in path.segments():
        if isinstance(seg, svgelements.Move):
            if len(points) >= 3 and closed:
                break
            points, closed = [(seg.end.x, seg.end.y)], False
        elif isinstance(seg, svgelements.Close):
            closed = True
            break
        elif isinstance(seg, svgelements.Line):
            points.append((seg.end.x, seg.end.y))
        elif seg.end is not None:
            t = np.linspace(0.0, 1.0, CURVE_STEPS + 1)[1:]
            points.extend((p[0], p[1]) for p in np.asarray(seg.npoint(t)))
    if not closed or len(points) < 3:
        return None
    return np.asarray(points, dtype=np.float64)
