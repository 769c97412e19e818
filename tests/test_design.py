"""Designs from models: closed cavities, volumes that add up, and the whole path to injected G-code."""

import os

import numpy as np
import pytest
import trimesh

from verify import verify_processed
from geometry.bundle import load_design, write_design
from geometry.design import make_design
from geometry.meshes import to_manifold
from octoprint_magnetophoretic.engine import inject_file
from octoprint_magnetophoretic.engine.settings import Settings


@pytest.fixture(scope="module")
def cup(tmp_path_factory):
    mesh = trimesh.creation.cylinder(radius=12.0, height=20.0, sections=64)
    mesh.apply_translation([0, 0, 10])
    body, cells, info = make_design(mesh, shape="square", size=4.0, gap=1.0, depth=3.0, screen=0.6, grid=1.0)
    folder = tmp_path_factory.mktemp("cup")
    path = write_design(str(folder), "cup", body, cells, dump=info["dump"], model_bounds=info["model_bounds"])
    return body, cells, info, path


def test_every_cell_is_a_closed_cavity_of_the_body(cup):
    body, cells, info, _ = cup
    assert body.is_watertight and len(cells) > 40
    assert info["checks"]["status"] == "NoError"
    assert abs(info["checks"]["volume_error_mm3"]) < 1e-6
    solid = to_manifold(body)
    for _, cell, axis in cells:
        c = to_manifold(cell)
        assert (c ^ solid).volume() < 1e-6  # inside no material
        assert abs(np.linalg.norm(axis) - 1.0) < 1e-6
    assert body.bounds[0][2] == pytest.approx(0.0)


def test_cells_keep_the_minimum_wall(cup):
    _, cells, _, _ = cup
    solids = [to_manifold(c) for _, c, _ in cells]
    centres = np.array([c.centroid for _, c, _ in cells])
    for i in range(len(solids)):
        for j in range(i + 1, len(solids)):
            if np.linalg.norm(centres[i] - centres[j]) < 12.0:
                assert solids[i].min_gap(solids[j], 0.4) >= 0.4 - 1e-6


def test_design_to_injected_gcode(curaengine, cup, tmp_path):
    _, cells, _, path = cup
    d = load_design(path)
    src = curaengine.slice_models([os.path.join(d.folder, d.body_file)], str(tmp_path / "cup.gcode"))
    out = str(tmp_path / "cup.mag.gcode")
    settings = Settings()
    report = inject_file(src, d, settings, out)
    assert report["totals"]["cells_injected"] >= 0.9 * len(cells)
    verify_processed(src, out, path, settings, report)


def test_out_of_bounds_parameters_are_refused():
    mesh = trimesh.creation.box([20, 20, 20])
    from geometry.cells import CellBoundsError

    with pytest.raises(CellBoundsError, match="wider than 6.5 mm"):
        make_design(mesh, shape="circle", size=7.0)
    with pytest.raises(CellBoundsError, match="screen"):
        make_design(mesh, screen=0.3)
    with pytest.raises(CellBoundsError, match="depth"):
        make_design(mesh, depth=6.0)


def test_same_input_same_cells():
    mesh = trimesh.creation.cylinder(radius=9.0, height=12.0, sections=48)
    mesh.apply_translation([0, 0, 6])
    a = make_design(mesh, shape="hexagon", size=4.0, depth=3.0, access=0.0, dump_tray=False)
    b = make_design(mesh, shape="hexagon", size=4.0, depth=3.0, access=0.0, dump_tray=False)
    ca = np.array([c.centroid for _, c, _ in a[1]])
    cb = np.array([c.centroid for _, c, _ in b[1]])
    assert len(ca) == len(cb) > 10 and np.allclose(ca, cb)
    assert a[0].volume == pytest.approx(b[0].volume)


def test_preview_outlines_lie_on_the_surface():
    from geometry.preview import preview
    from geometry.sdf import SignedDistance

    mesh = trimesh.creation.icosphere(subdivisions=4, radius=15.0)
    p = preview(mesh, shape="hexagon", size=4.0, gap=1.0)
    n = len(p["centres"])
    assert n > 80 and len(p["outlines"]) == n and len(p["status"]) == n
    assert all(o.shape == (6, 3) for o in p["outlines"])
    d = SignedDistance(mesh)(p["centres"])
    assert np.abs(d).max() < 1e-6  # centres are surface points
    # outlines sit in the tangent plane: their corners are (size/2) from the centre
    r = np.linalg.norm(np.array(p["outlines"]) - p["centres"][:, None, :], axis=2)
    assert np.allclose(r, np.hypot(2.0, 0.05), atol=1e-6)
    assert set(p["status"]) <= {"ok", "adjusted", "not_injectable", "too_close"}


def test_region_and_finer_cells_inside_it():
    mesh = trimesh.creation.cylinder(radius=12.0, height=24.0, sections=64)
    mesh.apply_translation([0, 0, 12])
    front = {"direction": [0, -1, 0], "angle": 50}
    fine = {"size": 3.0, "box": [[-20, -20, 12], [20, 0, 30]]}
    body, cells, info = make_design(mesh, shape="square", size=5.0, gap=1.0, depth=3.0, region=front, fine=fine,
                                    access=0.0, dump_tray=False)
    assert len(cells) > 10 and info["checks"]["status"] == "NoError"
    axes = np.array([a for _, _, a in cells])
    assert np.all(axes @ np.array([0, -1, 0]) >= np.cos(np.radians(50)) - 1e-9)
    vols = np.array([c.volume for _, c, _ in cells])
    z = np.array([c.centroid[2] for _, c, _ in cells])
    edge = 12.0 + 3.0 + 0.6  # the fine box starts at z = 12 in the model; the body stands 3.6 mm higher
    high, low = z > edge + 1.5, z < edge - 1.5
    assert high.any() and low.any()
    assert vols[high].max() < vols[low].min()  # 3 mm cells above, 5 mm cells below


def test_cell_outer_ends_keep_apart_in_concave_regions():
    # the inside of a torus's hole is concave: cells' outer ends converge there
    from scipy.spatial import cKDTree

    from geometry.placement import place_cells

    mesh = trimesh.creation.torus(major_radius=14.0, minor_radius=6.0, major_sections=96, minor_sections=48)
    spacing, depth = 5.0, 4.0

    def closest_ends(placed):
        ends = np.array([p[0] + depth * p[1] for p in placed])
        return cKDTree(ends).query(ends, k=2)[0][:, 1].min()

    naive = place_cells(mesh, "hexagon", 4.0, 1.0)
    aware = place_cells(mesh, "hexagon", 4.0, 1.0, depth=depth)
    assert closest_ends(naive) < 0.8 * spacing  # the problem is real on this shape
    assert closest_ends(aware) >= 0.8 * spacing - 1e-6
    feet = np.array([p[0] for p in aware])
    assert cKDTree(feet).query(feet, k=2)[0][:, 1].min() > 0.8 * spacing
    assert len(aware) > 0.7 * len(naive)  # spread wider, not emptied


def test_kept_cells_are_injectable_and_fixes_are_reported():
    from geometry.injection import find_injection
    from geometry.needle import outer_diameter

    mesh = trimesh.creation.torus(major_radius=14.0, minor_radius=6.0, major_sections=96, minor_sections=48)
    mesh.apply_translation([0, 0, 6.0])
    body, cells, info = make_design(mesh, shape="hexagon", size=4.0, gap=1.0, depth=3.0, access=0, dump_tray=False)
    assert sum(info["dropped_why"].values()) == info["dropped"]
    assert set(info["adjusted"]) <= {cid for cid, _, _ in cells} and len(info["adjusted"]) <= info["fixes"]
    top = body.bounds[1][2]
    layers = np.column_stack([np.arange(0.2, top + 0.2, 0.2), np.full(int(round(top / 0.2)) + 1, 0.2)[:len(np.arange(0.2, top + 0.2, 0.2))]])
    bad = [cid for cid, m, _ in cells if not hasattr(find_injection(to_manifold(m), layers, outer_diameter(14)), "volume")]
    assert len(bad) <= 0.05 * len(cells), bad


def test_design_parameters_are_checked_with_the_parameter_named():
    from geometry import job
    from geometry.cells import CellBoundsError

    assert job.check_parameters({})["cell_size"] == 4.0
    for raw, words in (({"cell_size": 8.0}, "6.5"), ({"depth": 6}, "depth"), ({"screen": 0.3}, "screen"),
                       ({"shape": "star"}, "shape"), ({"gap": "wide"}, "gap"), ({"colour": 1}, "colour"),
                       ({"fine_size": 3.0}, "fine region"), ({"fine_region": "+z"}, "fine_size"),
                       ({"region_box": [[0, 0, 0], [-1, 1, 1]]}, "region_box"), ({"cell_size": float("nan")}, "finite")):
        with pytest.raises(CellBoundsError, match=words):
            job.check_parameters(raw)
    lo, hi = job.size_bounds("hexagon", 14)
    job.check_parameters({"shape": "hexagon", "cell_size": lo})
    job.check_parameters({"shape": "hexagon", "cell_size": hi})
    with pytest.raises(CellBoundsError):
        job.check_parameters({"shape": "hexagon", "cell_size": lo - 0.02})
    region, fine = job.selections(job.check_parameters({"region": "-y", "fine_size": 3.0, "fine_region": "+z"}))
    assert region["direction"] == (0, -1, 0) and fine["size"] == 3.0 and fine["direction"] == (0, 0, 1)


def test_a_model_stored_in_metres_is_refused_with_the_reason(tmp_path):
    """A scan stored in metres (the bunny, 0.16 m across, read as 0.16 mm) is refused in words, not
    with numpy's 'zero-size array'."""
    import trimesh

    from geometry.cells import CellBoundsError

    tiny = trimesh.creation.icosphere(subdivisions=2, radius=0.08)
    tiny.apply_translation([0, 0, 0.08])
    with pytest.raises(CellBoundsError, match="too small for cells of 4 mm: scale it up"):
        make_design(tiny, shape="hexagon", size=4.0)


def test_cells_the_eraser_cannot_reach_are_warned_of_or_left_out(tmp_path):
    """A tall narrow box: a straight stick through the base reaches the cells on the top, not those
    low on the sides (the opening's wall keeps it steep); the design warns of them or drops them."""
    from geometry import erase
    from geometry.erase import Eraser

    mesh = trimesh.creation.box((24.0, 24.0, 40.0))
    mesh.apply_translation([0, 0, 20])
    kw = dict(shape="square", size=4.0, gap=1.0, depth=3.0, screen=0.6, grid=1.0, eraser=Eraser())
    _, cells, info = make_design(mesh, **kw)
    answers = info["erase"]["cells"]
    assert len(answers) == len(cells) and 0 < info["erase"]["erasable"] < len(cells)
    assert set(answers) - {None} <= {erase.OUT_OF_LINE, erase.NO_ROOM, erase.NOT_CONNECTED, erase.TOO_FAR}
    assert any("cannot be erased from inside" in w for w in info["warnings"])
    # the ones reached: on the top; the ones not: lower down the sides
    high = [c.bounds[0][2] > 30.0 for _, c, _ in cells]
    reached = [a is None for a in answers]
    assert np.mean([r for r, h in zip(reached, high) if h]) > np.mean([r for r, h in zip(reached, high) if not h])
    _, kept, dropped = make_design(mesh, unerasable="drop", **kw)
    assert len(kept) == info["erase"]["erasable"] and dropped["erase"]["cells"] == [None] * len(kept)
    assert dropped["dropped_why"]["not erasable"] == len(cells) - len(kept)


def test_a_round_bottom_gets_its_whole_access_opening_into_the_hollow():
    """A ball touches the bed at a point: its first tenth of a millimetre holds no room for an
    opening, so the opening's footprint is looked for higher up; it still leads into the hollow
    (the eraser on a straight stick reaches the cells on top through it)."""
    from geometry.erase import Eraser

    ball = trimesh.creation.icosphere(subdivisions=4, radius=15.0)
    ball.apply_translation([0, 0, 15.0])
    _, cells, info = make_design(ball, shape="hexagon", size=4.0, gap=1.0, depth=3.0, screen=0.6, grid=1.0,
                                 access=10.0, eraser=Eraser())
    opening = info["opening"]
    assert opening is not None and opening["radius"] == pytest.approx(5.0)
    top = [a is None for (_, c, _), a in zip(cells, info["erase"]["cells"]) if c.bounds[0][2] > 25.0]
    assert top and all(top)


def test_the_access_opening_never_pierces_a_thin_base():
    """A 2 mm plate: the opening would reach through the plate's top (it did: 2 mm up from the
    bottom); the design leaves it out rather than cut a hole through the display."""
    plate = trimesh.creation.box((40.0, 40.0, 2.0))
    plate.apply_translation([0, 0, 1.0])
    _, _, info = make_design(plate, shape="square", size=4.0, gap=1.0, depth=2.0, screen=0.6, grid=1.0, access=10.0)
    assert info["opening"] is None
    thick = trimesh.creation.box((40.0, 40.0, 8.0))
    thick.apply_translation([0, 0, 4.0])
    _, _, info = make_design(thick, shape="square", size=4.0, gap=1.0, depth=2.0, screen=0.6, grid=1.0, access=10.0)
    assert info["opening"] is not None and info["opening"]["radius"] == pytest.approx(5.0)


def test_the_dump_tray_stands_on_the_side_asked():
    """The tray beside the model on each side: clear of the model's box by the gap, a closed part of
    the body; and the editor's time estimate follows it (the side nearest the fork and the brush,
    where every block goes, costs the least travel)."""
    from geometry.panel import TRAY_GAP, TRAY_SIDES, TRAY_SIZE
    from octoprint_magnetophoretic.engine.estimate import added_seconds
    from octoprint_magnetophoretic.engine.plan import after_cells
    from octoprint_magnetophoretic.engine.settings import Settings

    plate = trimesh.creation.box((30.0, 20.0, 4.0))
    plate.apply_translation([0, 0, 2.0])
    for side in TRAY_SIDES:
        body, _, info = make_design(plate, shape="square", size=4.0, gap=1.0, depth=2.0, screen=0.6, grid=1.0,
                                    access=0.0, dump_side=side)
        lo, hi = np.asarray(info["model_bounds"])  # the shell's box: the model and its cells
        cavity = np.array([info["dump"]["min"], info["dump"]["max"]])
        centre = cavity.mean(axis=0)
        outside = {"front": centre[1] < lo[1], "back": centre[1] > hi[1], "left": centre[0] < lo[0],
                   "right": centre[0] > hi[0]}
        assert outside[side] and sum(outside.values()) == 1, (side, centre)
        gap = {"front": lo[1] - cavity[1, 1], "back": cavity[0, 1] - hi[1], "left": lo[0] - cavity[1, 0],
               "right": cavity[0, 0] - hi[0]}[side]
        assert gap == pytest.approx(TRAY_GAP + 1.6)  # the gap and the tray's wall
        assert body.is_watertight and body.extents[2] == pytest.approx(hi[2] - lo[2], abs=0.05)
        assert body.extents[0] + body.extents[1] >= (hi - lo)[:2].sum() + TRAY_GAP + TRAY_SIZE - 0.05
    s = Settings()
    xy = [(x, y) for x in (-10.0, 0.0, 10.0) for y in (-5.0, 5.0)]
    seconds = {side: added_seconds([1.0] * 6, [20.0] * 6, 0.2, s, xy=xy, dump_side=side) for side in TRAY_SIDES}
    fork = np.asarray(after_cells(s))  # the needle tip where the fork is, in the bed's frame
    # the model at the bed's centre (as the estimate places it): the side facing the fork is cheapest
    from octoprint_magnetophoretic.engine.estimate import BED_CENTRE
    towards = fork - np.asarray(BED_CENTRE)
    nearest = ("right" if towards[0] > 0 else "left") if abs(towards[0]) > abs(towards[1]) else \
        ("back" if towards[1] > 0 else "front")
    assert min(seconds, key=seconds.get) == nearest, seconds
