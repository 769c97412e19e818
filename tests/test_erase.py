"""Which cells the erasing magnet reaches from inside: shapes with known answers, and an
independent check of the straight stick's answers with the boxes' distances worked out by hand
(not the signed distance and lattice the analysis uses)."""

import os

import numpy as np
import pytest
import trimesh

from geometry import erase
from geometry.erase import Eraser, erasability, summary
from geometry.meshes import to_manifold, to_trimesh

SCREEN = 0.6
#: A vertical opening up through the base, as the design records one: from z = -1.6 to 2.0 at x = y = 0.
OPENING = {"start": (0.0, 0.0, -1.6), "axis": (0.0, 0.0, 1.0), "length": 3.6, "radius": 5.0}
TOP = OPENING["start"][2] + OPENING["length"]


def box(x=40.0, y=40.0, z=40.0):
    mesh = trimesh.creation.box((x, y, z))
    mesh.apply_translation([0.0, 0.0, z / 2.0])
    return mesh


def top_cells(mesh, xs):
    """Cells on the top face at (x, 0): their feet and (upward) axes."""
    top = mesh.bounds[1][2]
    feet = np.array([[x, 0.0, top] for x in xs])
    return feet, np.tile([0.0, 0.0, 1.0], (len(xs), 1))


#: The shelf: x from -20 to 15 (open beyond), all y, z 19-21 (inside the 40 mm box).
SHELF = (np.array([-20.0, -20.0, 19.0]), np.array([15.0, 20.0, 21.0]))


def with_baffle(mesh):
    """The box with a solid shelf across its inside (`SHELF`), open only beyond x = 15: a flexible
    stick goes round it, a straight one from the opening does not."""
    lo, hi = SHELF
    shelf = to_manifold(trimesh.creation.box(hi - lo)).translate((lo + hi) / 2.0)
    return to_trimesh(to_manifold(mesh) - shelf)


def _sphere(r, count=160):
    """(count, 3) points spread over a sphere of radius r about the origin (a Fibonacci lattice)."""
    k = np.arange(count) + 0.5
    z = 1.0 - 2.0 * k / count
    phi = np.pi * (1.0 + 5 ** 0.5) * k
    return r * np.column_stack([np.sqrt(1.0 - z * z) * np.cos(phi), np.sqrt(1.0 - z * z) * np.sin(phi), z])


def _in_free_space(points, shelf):
    """Whether each point lies in the 40 mm box's hollow (the box, base on z = 0, shrunk by the
    screen; minus the shelf) or in the opening (a cylinder up from below)."""
    lo, hi = np.array([-20.0, -20.0, 0.0]) + SCREEN, np.array([20.0, 20.0, 40.0]) - SCREEN
    hollow = np.all((points >= lo) & (points <= hi), axis=1)
    if shelf:
        s_lo, s_hi = SHELF[0] - SCREEN, SHELF[1] + SCREEN
        hollow &= ~np.all((points > s_lo) & (points < s_hi), axis=1)
    hole = (np.hypot(points[:, 0] - OPENING["start"][0], points[:, 1] - OPENING["start"][1]) <= OPENING["radius"]) \
        & (points[:, 2] <= TOP)
    return hollow | hole


def independent_straight(foot, axis, eraser, shelf=False):
    """True if the magnet, led in on a straight stick from below the opening's centre, reaches
    within `reach` of the cell's back with the whole magnet in free space all along (worked out
    by hand: points on the magnet's sphere tested against the box, the shelf and the opening)."""
    r = eraser.magnet / 2.0
    back = foot - axis * SCREEN
    target = back - axis * (r + 0.5 * eraser.reach)
    start = np.array(OPENING["start"]) - [0.0, 0.0, 2.0]
    line = start + (target - start) * np.linspace(0.0, 1.0, 300)[:, None]
    ball = (line[:, None, :] + _sphere(r * 0.98)[None, :, :]).reshape(-1, 3)
    return bool(_in_free_space(ball, shelf).all())


def test_a_hollow_box_is_erasable_everywhere_by_a_straight_stick():
    mesh = box()
    feet, axes = top_cells(mesh, np.linspace(-15.0, 15.0, 7))
    reasons = erasability(mesh, feet, axes, SCREEN, OPENING)
    assert reasons == [None] * 7
    assert all(independent_straight(f, a, Eraser()) for f, a in zip(feet, axes))
    assert summary(reasons) == {"erasable": 7, "share": 1.0, "why": {}}
    # a stick too short for the box's height reaches none
    short = erasability(mesh, feet, axes, SCREEN, OPENING, Eraser(length=20.0))
    assert short == [erase.TOO_FAR] * 7


def test_a_baffle_hides_cells_from_a_straight_stick_but_not_a_flexible_one():
    mesh = with_baffle(box())
    xs = np.array([-15.0, -5.0, 5.0])  # above the shelf, away from its gap (x > 15)
    feet, axes = top_cells(mesh, xs)
    straight = erasability(mesh, feet, axes, SCREEN, OPENING)
    flexible = erasability(mesh, feet, axes, SCREEN, OPENING, Eraser(stick="flexible"))
    assert straight == [erase.OUT_OF_LINE] * 3
    assert flexible == [None] * 3
    # the independent check agrees: the shelf is in every straight line to them
    assert not any(independent_straight(f, a, Eraser(), shelf=True) for f, a in zip(feet, axes))


def test_no_room_behind_the_cells_of_a_thin_wall():
    slab = box(60.0, 60.0, 4.0)  # 4 mm: the magnet needs 2 x (0.6 + 1.5) = 4.2 mm of hollow
    feet, axes = top_cells(slab, [-20.0, 12.0, 25.0])  # away from the opening (which the magnet enters)
    assert erasability(slab, feet, axes, SCREEN, OPENING, Eraser(stick="flexible")) == [erase.NO_ROOM] * 3
    # a magnet of 2 mm on a 2 mm stick finds room (2 x (0.6 + 1.0) = 3.2 mm); on the 3 mm stick, not
    small = Eraser(magnet=2.0, stick_diameter=2.0, stick="flexible")
    assert erasability(slab, feet, axes, SCREEN, OPENING, small) == [None] * 3
    assert erasability(slab, feet, axes, SCREEN, OPENING, Eraser(magnet=2.0, stick="flexible")) == [erase.NO_ROOM] * 3


def test_without_an_opening_or_through_a_narrow_one_nothing_is_erasable():
    mesh = box()
    feet, axes = top_cells(mesh, [0.0])
    assert erasability(mesh, feet, axes, SCREEN, None) == [erase.NO_OPENING]
    narrow = dict(OPENING, radius=1.0)
    assert erasability(mesh, feet, axes, SCREEN, narrow) == [erase.NARROW_OPENING]


def test_an_opening_in_a_side_reaches_what_the_base_cannot():
    """A tall box: a straight stick up through the base cannot reach cells low on a side wall; an
    opening put in the opposite wall (`access_at`) looks straight at them."""
    from geometry.design import make_design

    mesh = box(30.0, 30.0, 50.0)
    kw = dict(shape="square", size=4.0, gap=1.0, depth=3.0, screen=0.6, grid=1.0, eraser=Eraser(), dump_tray=False)
    _, cells, base = make_design(mesh, **kw)
    _, side_cells, side = make_design(mesh, access_at=(-15.0, 0.0, 12.0), **kw)
    opening = side["opening"]
    assert opening is not None and np.allclose(opening["axis"], [1.0, 0.0, 0.0], atol=1e-6)
    assert opening["radius"] == np.float64(5.0)

    def low_on_plus_x(cell_list, answers):
        return [a for (_, c, axis), a in zip(cell_list, answers) if axis[0] > 0.9 and c.centroid[2] < 20.0]

    through_base = low_on_plus_x(cells, base["erase"]["cells"])
    through_side = low_on_plus_x(side_cells, side["erase"]["cells"])
    assert through_base and through_side
    assert sum(a is None for a in through_side) / len(through_side) > \
        sum(a is None for a in through_base) / len(through_base) + 0.3


def test_an_opening_on_a_side_chosen_by_its_direction(tmp_path):
    """The editor's "Opening at" choice: the side facing -x of a box gets the opening, pointing in."""
    import json

    from geometry import job

    mesh = box(30.0, 30.0, 50.0)
    params = job.check_parameters({"access_side": "-x"})
    point = job.access_point(params, mesh)
    assert point[0] < -30.0 and abs(point[1]) < 1e-9  # far out on -x, level with the centre
    assert job.access_point(job.check_parameters({}), mesh) is None  # the base
    assert job.access_point(job.check_parameters({"access_side": "-x", "access_at": [1, 2, 3]}), mesh) == [1, 2, 3]
    params = job.check_parameters({"access_side": "-x", "shape": "square", "cell_size": 5, "depth": 3,
                                   "model_size": 0, "dump_tray": False})
    path, _ = job.run(mesh, params, str(tmp_path), "box")
    with open(path) as handle:
        opening = json.load(handle)["parameters"]["opening"]
    assert np.allclose(opening["axis"], [1.0, 0.0, 0.0], atol=1e-6) and opening["start"][0] < -15.0


def test_the_compiled_line_test_says_what_numpy_says(monkeypatch):
    """The straight-stick test's lines through the free lattice, in C, against numpy's sampling of
    every line whole: the same answer on lines that leave the lattice, graze blocked nodes and
    end at samples halfway between nodes."""
    if erase._lattice is None:
        if os.environ.get("CI"):
            pytest.fail("geometry._lattice was not built (setup.py compiles it)")
        pytest.skip("geometry._lattice is not built here (no C compiler): numpy is the only path")
    rng = np.random.default_rng(7)
    free = rng.random((23, 17, 29)) > 0.08
    lo, h = np.array([-3.0, 1.5, -7.25]), 0.75
    span = lo + h * (np.array(free.shape) - 1)
    entries = rng.uniform(lo - 2.0, span + 2.0, (13, 3))
    targets = np.vstack([rng.uniform(lo, span, (40, 3)),
                         lo + h * (rng.integers(0, 16, (10, 3)) + 0.5)])  # exactly between nodes
    numpy_only = {}
    for steps in (2, 7, 40):
        got = erase._open_lines(free, lo, h, entries, targets, steps)
        monkeypatch.setattr(erase, "_lattice", None)
        numpy_only[steps] = erase._open_lines(free, lo, h, entries, targets, steps)
        monkeypatch.undo()
        assert got.dtype == bool and np.array_equal(got, numpy_only[steps]), steps
    assert 0 < numpy_only[40].sum() < numpy_only[40].size  # some lines blocked, some open
