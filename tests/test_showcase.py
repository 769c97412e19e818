"""The paper's showcase designs (examples/showcase.py): the cup front's 16 x 10 squares, a strap's
straight rows, a tile of hexagons — closed, injectable bundles whose cells form grids."""

import os

import numpy as np
import pytest
from scipy.spatial import cKDTree

from geometry.bundle import load_design
from geometry.placement import place_cells
from progress_walk import walk


@pytest.fixture(scope="module")
def built(showcase):
    return {name: load_design(showcase(name)) for name in showcase.names}


def _clusters(values, tol):
    values = np.sort(np.asarray(values))
    sizes, last = [1], values[0]
    for v in values[1:]:
        if v - last < tol:
            sizes[-1] += 1
        else:
            sizes.append(1)
        last = v
    return sizes


def test_cup_front_has_the_papers_16_by_10_squares(built):
    d = built["cup"]
    assert len(d.cells) == 160
    axes = np.array([c["axis"] for c in d.cells])
    assert np.abs(axes[:, 2]).max() < 1e-6 and (axes[:, 1] < 0).all()  # all on the front, facing out
    centres = np.array([c["centre"] for c in d.cells])
    assert _clusters(centres[:, 2], 0.2) == [16] * 10  # 10 rows of 16
    angles = np.degrees(np.arctan2(centres[:, 0], -centres[:, 1]))
    assert _clusters(angles, 2.0) == [10] * 16  # 16 columns of 10


def test_cup_squares_are_aligned_with_their_rows(showcase):
    mesh = showcase.module.cup_model()
    region = {"direction": (0, -1, 0), "angle": 74.0, "box": [[-40, -40, 3.0], [40, 0, 50.0]]}
    placed = place_cells(mesh, "square", 4.0, 1.0, region=region, layout="grid")
    u = np.array([p[4] for p in placed])
    assert np.abs(u[:, 2]).max() < 1e-6  # every square's edges run horizontally and vertically
    spread = place_cells(mesh, "square", 4.0, 1.0, region=region)
    assert len(placed) >= len(spread) * 0.95  # a grid packs at least as many


def test_strap_rows_run_straight_along_the_band(built):
    d = built["strap"]
    centres = np.array([c["centre"] for c in d.cells])
    rows = _clusters(centres[:, 1], 0.2)
    assert rows == [17] * 5  # 24 mm wide: 5 rows of 5 mm, 17 cells each along the bend
    axes = np.array([c["axis"] for c in d.cells])
    assert np.abs(axes[:, 1]).max() < 1e-3  # axes in the bend's plane: on the outer face


def test_tile_hexagons_tile(built):
    d = built["tile"]
    centres = np.array([c["centre"] for c in d.cells])
    step = 6.0 * np.sqrt(3.0) / 2.0 + 1.0
    dist, _ = cKDTree(centres).query(centres, k=7)
    # (cells reaching over the top's edge, 30.3 mm out, are clipped where M' rounds it: their
    # centroids move; cells within 22 mm have only whole cells around them)
    inner = np.linalg.norm(centres[:, :2], axis=1) < 22.0
    assert inner.sum() > 40
    assert dist[inner, 1] == pytest.approx(step, rel=0.01)  # nearest neighbour at the lattice step
    assert (dist[inner, 6] < step * 1.01).all()  # six neighbours each, flat to flat


def test_showcase_bundles_are_closed_and_injectable(built):
    from geometry.injection import find_injection
    from geometry.needle import outer_diameter

    for name, d in built.items():
        solids = d.cell_solids()
        top = d.body_bounds[1][2]
        tops = np.arange(0.2, top + 0.2, 0.2)
        layers = np.column_stack([tops, np.full(len(tops), 0.2)])
        bad = [cid for cid, s in solids.items()
               if not hasattr(find_injection(s, layers, outer_diameter(14)), "volume")]
        assert len(bad) <= 0.05 * len(solids), (name, bad)
        assert d.body_solid().status().name == "NoError"
        checks = d.parameters["checks"]  # the body's volume = the shell's minus every cell's
        assert checks["cavities"] == len(d.cells) and abs(checks["volume_error_mm3"]) < 1e-3, (name, checks)


@pytest.mark.parametrize("slicer", ["cura", "prusaslicer"])
def test_showcase_designs_print_from_both_slicers(built, request, tmp_path, slicer):
    """Each showcase body sliced for real (CuraEngine; PrusaSlicer with its objects labelled),
    processed, and replayed by the simulator with every invariant of verify.verify_processed."""
    from verify import verify_processed
    from octoprint_magnetophoretic.engine import inject_file
    from octoprint_magnetophoretic.engine.settings import Settings

    tool = request.getfixturevalue("curaengine" if slicer == "cura" else "prusaslicer")
    for name, d in built.items():
        src = tool.slice_models([os.path.join(d.folder, d.body_file)], str(tmp_path / ("%s.gcode" % name)))
        out = str(tmp_path / ("%s.mag.gcode" % name))
        design_path = os.path.join(d.folder, d.name + ".design.json")
        report = inject_file(src, load_design(design_path), Settings(), out)
        verify_processed(src, out, design_path, Settings(), report)
        assert report["totals"]["cells_injected"] >= 0.95 * len(d.cells), (name, report["totals"])
        # the live print view follows it: every block and cell in order, the times counting down
        index, _ = walk(out, report)
        assert index.total_s and index.total_s > sum(b["seconds"] for b in report["blocks"])
        assert all(z is not None for z in index.layers[2])
