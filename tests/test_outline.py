"""Own cell outlines from SVG files: the shipped examples, transforms and units honoured, hostile
files refused with the reason, and designs of concave cells closed, apart, injectable and injected
end to end through the real CuraEngine and the simulator."""

import os

import numpy as np
import pytest
import shapely
import trimesh

from verify import body_path, process
from geometry.bundle import write_design
from geometry.cells import CellBoundsError, Outline
from geometry.design import make_design, upright
from geometry.outline import MAX_BYTES, OutlineError, read_svg

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLES = os.path.join(ROOT, "samples", "outlines")
SVG = '<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" %s>%s</svg>'


def sample(name):
    with open(os.path.join(SAMPLES, name + ".svg"), "rb") as handle:
        return read_svg(handle.read(), name)


def svg(body, attrs='viewBox="0 0 100 100"'):
    return (SVG % (attrs, body)).encode()


@pytest.mark.parametrize("name, corners", [("star", 10), ("houndstooth", 10)])
def test_the_shipped_outlines_read_as_unit_sized_concave_cells(name, corners):
    outline = sample(name)
    poly = shapely.Polygon(outline.points)
    assert len(outline.points) == corners and poly.is_valid
    assert shapely.minimum_bounding_radius(poly) == pytest.approx(0.5, abs=1e-4)  # cell size: enclosing circle
    assert poly.exterior.is_ccw and poly.area < poly.convex_hull.area - 0.05  # concave
    # its opening (the largest inscribed circle) at size 1, from which the cell size's bounds follow
    assert 0.3 < outline.opening_per_size < 0.5


def test_transforms_viewbox_and_curves_are_honoured():
    # a rectangle stretched to 2:1 by a group transform, in a viewBox of other units
    wide = read_svg(svg('<g transform="scale(2, 1) rotate(0)"><rect x="10" y="10" width="20" height="20"/></g>',
                        'width="30mm" height="15mm" viewBox="0 0 300 150"'))
    xs, ys = np.asarray(wide.points).T
    assert (xs.max() - xs.min()) / (ys.max() - ys.min()) == pytest.approx(2.0, rel=1e-3)
    # a circle (arcs) comes out round: every corner on the enclosing circle
    round_ = read_svg(svg('<circle cx="50" cy="50" r="30"/>'))
    assert np.allclose(np.hypot(*np.asarray(round_.points).T), 0.5, atol=2e-3) and len(round_.points) >= 16
    # the first closed subpath of the first shape: a later shape does not count
    first = read_svg(svg('<polygon points="0,0 10,0 0,10"/><rect width="50" height="50"/>'))
    assert len(first.points) == 3


def test_hostile_and_broken_files_are_refused_with_the_reason(tmp_path):
    bomb = b'<?xml version="1.0"?><!DOCTYPE svg [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;">]>' \
           b'<svg xmlns="http://www.w3.org/2000/svg"><text>&b;</text></svg>'
    cases = [
        (bomb, "entities"),
        (b"x" * (MAX_BYTES + 1), "more than"),
        (b"not an svg at all", "not a readable SVG"),
        (svg('<polygon points="0,0 100,100 100,0 0,100"/>'), "not a simple outline"),  # a bow tie
        (svg('<polyline points="0,0 100,0 100,100"/>'), "no closed shape"),
        (svg('<path d="M0,0 ' + " ".join("L%d,%d" % (i, (i * 37) % 11) for i in range(1, 3000)) + ' Z"/>'),
         "corners"),
        (svg('<polygon points="0,0 10,0 nan,10"/>'), ""),
    ]
    for data, why in cases:
        with pytest.raises(CellBoundsError) as err:
            read_svg(data, "drawing.svg")
        assert why in str(err.value), (why, str(err.value))
    # scripts, images and references to other files are neither run nor fetched: the outline is
    # the shape's, and the file named stays unread
    secret = tmp_path / "secret.svg"
    secret.write_text(SVG % ("", '<rect id="r" width="1" height="1"/>'))
    os.utime(secret, (0, 0))
    outline = read_svg(svg('<script>alert(1)</script><image xlink:href="%s" width="9" height="9"/>'
                           '<use xlink:href="%s#r"/><polygon points="0,0 40,0 40,20 0,20"/>' % (secret, secret)))
    assert len(outline.points) == 4 and os.stat(secret).st_atime == 0


def test_an_outline_is_turned_so_the_needle_fits_its_cells():
    """The houndstooth as drawn has a hook on top of cells whose axis lies level: the needle fits
    only where too little of the cell lies below. The design turns it; on a ball its cells then all
    take the needle, against 70 % as drawn."""
    from geometry import needle
    from geometry.injection import Injection, find_injection
    from geometry.meshes import to_manifold

    drawn = sample("houndstooth")
    turned = upright(drawn, 8.0, 3.0)
    assert turned.points != drawn.points and turned.opening_per_size == drawn.opening_per_size
    assert shapely.Polygon(turned.points).area == pytest.approx(shapely.Polygon(drawn.points).area, rel=1e-4)
    ball = trimesh.creation.icosphere(subdivisions=4, radius=18.0)
    ball.apply_translation([0, 0, 18.0])
    shares = []
    for outline in (drawn, turned):
        body, cells, _ = make_design(ball, shape=outline, size=8.0, gap=1.0, depth=3.0, screen=0.6, dump_tray=False)
        tops = 0.3 + 0.2 * np.arange(int(body.bounds[1][2] / 0.2) + 2)
        layers = np.column_stack([tops, np.r_[0.3, np.full(len(tops) - 1, 0.2)]])
        shares.append(np.mean([isinstance(find_injection(to_manifold(c), layers, needle.outer_diameter(14), 0.8),
                                          Injection) for _, c, _ in cells]))
    assert shares[0] < 0.85 and shares[1] >= 0.95


def test_outline_points_from_a_request_are_checked():
    from geometry import job

    params = job.check_parameters({"outline": [[0, 0], [4, 0], [4, 4], [2, 1], [0, 4]], "cell_size": 9,
                                   "shape": "outline"})
    assert len(params["outline"]) == 5
    # the outline serves where the shape says so: the design's, a painted region's, or nowhere yet
    assert job.shape_of(dict(params, shape="hexagon")) == "hexagon"
    with pytest.raises(CellBoundsError, match="needs an own outline"):
        job.check_parameters({"shape": "outline"})
    with pytest.raises(CellBoundsError, match="needs an own outline"):
        job.check_parameters({"regions": [{"region": 1, "shape": "outline"}]})
    for bad in ([[0, 0], [1, 1]], [[0, 0], [1, "x"], [0, 1]], "M 0 0 L 1 1", [[0, 0], [1, 1], [1, 0], [0, 1]],
                [[0, 0], [1, 0], [float("inf"), 1]], [[0, 0]] * 5000):
        with pytest.raises(CellBoundsError):
            job.check_parameters({"outline": bad, "cell_size": 7})
    # the paper's bounds hold for the outline's opening: a star of 4 mm is too narrow for the needle
    with pytest.raises(CellBoundsError, match="needle"):
        job.check_parameters({"outline": [list(p) for p in sample("star").points], "cell_size": 4, "shape": "outline"})


@pytest.fixture(scope="module")
def houndstooth_ball(tmp_path_factory):
    """A ball of mixed shapes, painted: its back (region 1) in 8 mm houndstooths, its bottom
    (region 2) without cells, the rest in 5.5 mm hexagons."""
    from geometry.paint import Painted
    from geometry.placement import Group

    ball = trimesh.creation.icosphere(subdivisions=4, radius=18.0)
    ball.apply_translation([0, 0, 18.0])
    centres = ball.triangles_center
    regions = np.where(centres[:, 2] < 5.0, 2, np.where(centres[:, 1] > 4.0, 1, 0))
    painted = Painted(ball.triangles, regions)
    outline = upright(sample("houndstooth"), 8.0, 3.0)  # turned as a design job turns it
    groups = [Group((0,), "hexagon", 5.5, 1.0), Group((1,), outline, 8.0, 1.0)]
    body, cells, info = make_design(ball, shape="hexagon", size=5.5, gap=1.0, depth=3.0, screen=0.6,
                                    painted=(painted, groups))
    folder = tmp_path_factory.mktemp("houndstooth")
    path = write_design(str(folder), "ball", body, cells, dump=info["dump"], model_bounds=info["model_bounds"])
    return body, cells, info, path, painted.region_at(np.array(info["feet"]))


def test_concave_cells_are_closed_apart_and_injectable(houndstooth_ball):
    """Mixed shapes in one design: every cell closed and apart, the houndstooths on the back only and
    still concave, none on the bottom, and at least 95 % of them injectable."""
    from geometry import needle
    from geometry.injection import Injection, find_injection
    from geometry.meshes import to_manifold

    body, cells, info, _, regions = houndstooth_ball
    assert body.is_watertight and info["checks"]["status"] == "NoError" and len(cells) > 40
    assert abs(info["checks"]["volume_error_mm3"]) < 1e-3
    solids = [to_manifold(c) for _, c, _ in cells]
    feet = np.array(info["feet"])
    assert (regions == 1).sum() >= 8 and (regions == 0).sum() >= 20 and (regions == 2).sum() == 0
    assert np.all(feet[regions == 1][:, 1] > 4.0 - 1e-6) and np.all(feet[:, 2] > 5.0)
    # the houndstooths keep the outline's concave shape (well under their convex hull), the hexagons do not
    ratio = np.array([c.volume / c.convex_hull.volume for _, c, _ in cells])
    assert np.median(ratio[regions == 1]) < 0.85 < np.median(ratio[regions == 0])
    centres = np.array([c.centroid for _, c, _ in cells])
    for i in range(len(solids)):
        for j in range(i + 1, len(solids)):
            if np.linalg.norm(centres[i] - centres[j]) < 14.0:
                assert solids[i].min_gap(solids[j], 0.4) >= 0.4 - 1e-6
    tops = 0.3 + 0.2 * np.arange(int(body.bounds[1][2] / 0.2) + 2)
    layers = np.column_stack([tops, np.r_[0.3, np.full(len(tops) - 1, 0.2)]])
    found = [isinstance(find_injection(s, layers, needle.outer_diameter(14), 0.8), Injection) for s in solids]
    assert np.mean(found) >= 0.95


def test_concave_cells_are_injected_end_to_end(curaengine, houndstooth_ball, tmp_path):
    _, cells, _, path, _ = houndstooth_ball
    src = curaengine.slice_models([body_path(path)], str(tmp_path / "ball.gcode"))
    report, _ = process(src, path, tmp_path)  # with every invariant of verify.verify_processed
    assert report["totals"]["cells_injected"] >= 0.9 * len(cells)


def test_a_design_records_its_outline(tmp_path):
    import subprocess
    import json
    import sys

    model = tmp_path / "tube.stl"
    trimesh.creation.cylinder(radius=12.0, height=16.0, sections=48).export(str(model))
    p = subprocess.run([sys.executable, "-m", "octoprint_magnetophoretic.cli", "design", str(model), "-o",
                        str(tmp_path / "out"), "--outline", os.path.join(SAMPLES, "star.svg"), "--cell-size", "7",
                        "--depth", "3"], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    record = json.loads((tmp_path / "out" / "tube.design.json").read_text())["parameters"]
    assert [tuple(q) for q in record["outline"]] == list(sample("star").points)
    bad = tmp_path / "bow.svg"
    bad.write_bytes(svg('<polygon points="0,0 100,100 100,0 0,100"/>'))
    p = subprocess.run([sys.executable, "-m", "octoprint_magnetophoretic.cli", "design", str(model), "-o",
                        str(tmp_path / "x"), "--outline", str(bad)], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and "not a simple outline" in p.stderr
