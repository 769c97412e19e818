"""The per-cell injection search against the paper's rule looked up layer by layer."""

import numpy as np
import pytest

from geometry.injection import Injection, NotInjectable, _inscribed, find_injection
from geometry.meshes import section_polygons, to_manifold, to_trimesh


def paper_rule(cell, layers, needle_od, min_fill):
    """The rule as the paper states it, every layer from the top down: the volume below each
    layer, the largest inscribed circle of each opening."""
    total = cell.volume()
    bbox = cell.bounding_box()
    zmin, zmax = bbox[2], bbox[5]
    mids = layers[:, 0] - layers[:, 1] / 2.0
    candidates = np.nonzero((mids > zmin) & (mids < zmax))[0]
    widest = 0.0
    for i in candidates[np.argsort(-layers[candidates, 0], kind="stable")]:
        top, thick = layers[i]
        below = cell.trim_by_plane([0.0, 0.0, -1.0], -top).volume() if top < zmax else total
        if below < min_fill * total:
            break
        centre, diameter = _inscribed(section_polygons(cell, top - thick / 2.0))
        if diameter > needle_od:
            return ("inject", int(i), centre, below, diameter)
        widest = max(widest, diameter)
    return ("no", round(widest, 2))


def cells():
    """Cells that open in many ways: tilted cylinders and boxes, a cone, a cell whose opening
    narrows again (an hourglass), one lying on its side."""
    import trimesh

    out = []
    for tilt in (0.0, 25.0, 55.0, 80.0, 90.0):
        for shape in ("cylinder", "box", "cone"):
            if shape == "cylinder":
                m = trimesh.creation.cylinder(radius=2.2, height=4.0, sections=32)
            elif shape == "box":
                m = trimesh.creation.box((4.4, 3.0, 4.0))
            else:
                m = trimesh.creation.cone(radius=3.0, height=4.5, sections=32)
            m.apply_transform(trimesh.transformations.rotation_matrix(np.radians(tilt), [1, 0, 0]))
            m.apply_translation([0, 0, 5.0 - m.bounds[0][2]])
            out.append(m)
    # an hourglass: wide, narrow, wide
    stem = to_manifold(trimesh.creation.cylinder(radius=1.0, height=4.0, sections=32))
    for dz in (1.4, -1.4):
        stem = stem + to_manifold(trimesh.creation.cylinder(radius=2.6, height=1.2, sections=32)
                                  .apply_translation([0, 0, dz]))
    glass = to_trimesh(stem)
    glass.apply_translation([0, 0, 5.0 - glass.bounds[0][2]])
    out.append(glass)
    return [to_manifold(m) for m in out]


@pytest.mark.parametrize("height", [0.3, 0.12, 0.06])
@pytest.mark.parametrize("needle_od,min_fill", [(2.11, 0.8), (3.3, 0.8), (2.11, 0.97), (4.2, 0.6)])
def test_the_search_finds_what_looking_at_every_layer_finds(height, needle_od, min_fill):
    tops = 0.3 + height * np.arange(0, int(12 / height))
    layers = np.column_stack([tops, np.full(len(tops), height)])
    seen = set()
    for cell in cells():
        want = paper_rule(cell, layers, needle_od, min_fill)
        got = find_injection(cell, layers, needle_od, min_fill)
        if want[0] == "inject":
            assert isinstance(got, Injection), (want, got)
            assert (got.layer, (got.x, got.y), got.opening) == (want[1], want[2], want[4]), (want, got)
            # the volume below by the divergence theorem on the triangles, against manifold's trim
            assert got.volume == pytest.approx(want[3], rel=1e-6), (want, got)
        else:
            assert isinstance(got, NotInjectable), (want, got)
            assert got.reason.endswith("the widest is %.2f mm" % want[1]), (want, got)
        seen.add(want[0])
    assert "inject" in seen
    if needle_od > 3 or min_fill > 0.9:  # the hard cases reach the reasons too
        assert "no" in seen
