"""Painted regions: PrusaSlicer's per-triangle encoding read as it documents it (TriangleSelector's
serialize: nibbles from the string's end, split sides, special side, children last first, states
of 3 and more in a second nibble), a 3MF painted as PrusaSlicer and OrcaSlicer write them loaded
with its painting as regions, and designs whose regions get their own cells (or none)."""

import json
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest
import trimesh

from geometry import job, paint

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# -- the encoding, written here from its documentation (not with the module under test) -----------

def leaf(state):
    return [state << 2] if state < 3 else [0b1100, state - 3]


def split(splits, special, children):
    """A node split on `splits` sides; `children` in TriangleSelector's order (stored last first)."""
    out = [splits | (special << 2)]
    for child in reversed(children):
        out += child
    return out


def code(nibbles):
    return "".join("%X" % n for n in reversed(nibbles))


def region_at(leaves, bary):
    """The region of the leaf holding the barycentric point `bary` (3,)."""
    for corners, state in leaves:
        w = np.linalg.solve(corners.T, bary)  # `bary` in the leaf's own corners
        if np.all(w >= -1e-9):
            return state
    raise AssertionError("no leaf holds %s" % (bary,))


def test_codes_decode_as_prusaslicer_documents_them():
    (corners, state), = paint.decode(code(leaf(1)))
    assert state == 1 and np.allclose(corners, np.eye(3))
    assert [s for _, s in paint.decode(code(leaf(2)))] == [2]
    assert [s for _, s in paint.decode(code(leaf(7)))] == [7]
    assert paint.whole(7) == code(leaf(7)) and paint.whole(1) == code(leaf(1))
    # four children: one at each corner, then the middle one
    leaves = paint.decode(code(split(3, 0, [leaf(1), leaf(2), leaf(3), leaf(0)])))
    assert sorted(s for _, s in leaves) == [0, 1, 2, 3]
    assert region_at(leaves, [0.9, 0.05, 0.05]) == 1
    assert region_at(leaves, [0.05, 0.9, 0.05]) == 2
    assert region_at(leaves, [0.05, 0.05, 0.9]) == 3
    assert region_at(leaves, [1 / 3, 1 / 3, 1 / 3]) == 0
    # one side split, the special side 1: the cut runs from vertex 1 to the middle of the side 2-0
    leaves = paint.decode(code(split(1, 1, [leaf(1), leaf(2)])))
    assert region_at(leaves, [0.05, 0.05, 0.9]) == 1 and region_at(leaves, [0.9, 0.05, 0.05]) == 2
    # two sides split, special side 2: the corner at vertex 2 is the first child
    leaves = paint.decode(code(split(2, 2, [leaf(5), leaf(0), leaf(0)])))
    assert region_at(leaves, [0.02, 0.02, 0.96]) == 5 and region_at(leaves, [0.9, 0.05, 0.05]) == 0
    # nested: a corner of a corner
    leaves = paint.decode(code(split(3, 0, [split(3, 0, [leaf(4), leaf(0), leaf(0), leaf(0)]),
                                            leaf(0), leaf(0), leaf(0)])))
    assert region_at(leaves, [0.95, 0.03, 0.02]) == 4 and region_at(leaves, [0.6, 0.2, 0.2]) == 0
    # the leaves cover the triangle once (barycentric corners: a leaf's share is |det|)
    assert sum(abs(np.linalg.det(c)) for c, _ in leaves) == pytest.approx(1.0)


@pytest.mark.parametrize("bad, why", [
    ("", "1 to"), ("4G", "not a hexadecimal"), ("3", "ends in the middle"), ("44", "goes on after"),
    ("C", "middle of a state"), ("7", "names no side"), ("F" * 1_000_001, "1 to"),
])
def test_broken_codes_are_refused_with_the_reason(bad, why):
    with pytest.raises(paint.PaintError, match=why):
        paint.decode(bad)


def test_a_painting_too_deep_or_of_another_model_is_refused():
    deep = leaf(1)
    for _ in range(paint.MAX_DEPTH + 1):
        deep = split(3, 0, [deep, leaf(0), leaf(0), leaf(0)])
    with pytest.raises(paint.PaintError, match="deeper"):
        paint.decode(code(deep))
    with pytest.raises(paint.PaintError, match="triangle 12"):
        paint.check({"faces": 12, "codes": {"12": "4"}})
    with pytest.raises(paint.PaintError, match="paint it again"):
        paint.check({"faces": 12, "codes": {"0": "4"}}, faces=10)
    with pytest.raises(Exception, match="regions"):
        job.check_parameters({"regions": [{"region": 1, "name": "<b>x</b>"}]})
    with pytest.raises(Exception, match="region 1"):
        job.check_parameters({"regions": [{"region": 1, "size": 9.0}]})  # an opening past 6.5 mm
    with pytest.raises(Exception, match="up to the design's"):
        job.check_parameters({"regions": [{"region": 1, "depth": 4.5}]})  # deeper than the shell


# -- painted 3MF files ------------------------------------------------------------------------------

def box_faces(mesh, normal):
    return np.nonzero(mesh.face_normals @ np.asarray(normal, dtype=float) > 0.99)[0]


def painted_3mf(path, layout):
    """A 40 x 40 x 20 mm box painted as `layout` ("prusa": PrusaSlicer's attribute on the build's
    object; "orca": OrcaSlicer's paint_color on a mesh in another part, reached by a component)
    writes it: the top region 1 (one triangle whole, one split in four), the +X side region 2.
    The build item turns the box 90 degrees about Z and moves it, so the painted side faces +Y."""
    box = trimesh.creation.box([40.0, 40.0, 20.0])
    codes = {}
    top = box_faces(box, [0, 0, 1])
    codes[top[0]] = code(leaf(1))
    codes[top[1]] = code(split(3, 0, [leaf(1), leaf(1), leaf(1), leaf(1)]))
    for f in box_faces(box, [1, 0, 0]):
        codes[f] = code(leaf(2))
    attr = "slic3rpe:mmu_segmentation" if layout == "prusa" else "paint_color"
    verts = "".join('<vertex x="%.6f" y="%.6f" z="%.6f"/>' % tuple(v) for v in box.vertices)
    tris = "".join('<triangle v1="%d" v2="%d" v3="%d"%s/>' % (a, b, c, ' %s="%s"' % (attr, codes[i]) if i in codes
                                                            else "") for i, (a, b, c) in enumerate(box.faces))
    mesh = '<object id="%d" type="model"><mesh><vertices>%s</vertices><triangles>%s</triangles></mesh></object>'
    head = ('<?xml version="1.0" encoding="UTF-8"?><model unit="millimeter" '
            'xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02" '
            'xmlns:slic3rpe="http://schemas.slic3r.org/3mf/2017/06" '
            'xmlns:p="http://schemas.microsoft.com/3dmanufacturing/production/2015/06"><resources>')
    item = '<build><item objectid="%d" transform="0 1 0 -1 0 0 0 0 1 5 -3 10"/></build></model>'
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("[Content_Types].xml", '<?xml version="1.0" encoding="UTF-8"?><Types xmlns="http://schemas.'
                   'openxmlformats.org/package/2006/content-types"><Default Extension="model" ContentType="application'
                   '/vnd.ms-package.3dmanufacturing-3dmodel+xml"/></Types>')
        if layout == "prusa":
            z.writestr("3D/3dmodel.model", head + mesh % (1, verts, tris) + "</resources>" + item % 1)
        else:
            z.writestr("3D/Objects/object_1.model", head + mesh % (1, verts, tris) + "</resources><build/></model>")
            z.writestr("3D/3dmodel.model", head + '<object id="2" type="model"><components><component '
                       'p:path="/3D/Objects/object_1.model" objectid="1"/></components></object></resources>'
                       + item % 2)


@pytest.mark.parametrize("layout", ["prusa", "orca"])
def test_a_painted_3mf_loads_with_its_regions_where_the_build_puts_them(tmp_path, layout):
    path = str(tmp_path / "box.3mf")
    painted_3mf(path, layout)
    params = job.check_parameters({"model_size": 0})
    mesh, repairs = job.load(path, params)
    painted = mesh.metadata["painted"]
    assert painted.used == [1, 2] and any("painting" in r for r in repairs)
    lo, hi = mesh.bounds
    centre = (lo + hi) / 2.0
    # the build item turned the box: the painted side faces +Y now, the top is still up
    probes = np.array([[centre[0], hi[1], centre[2]], [hi[0], centre[1], centre[2]],
                       [centre[0] + 7.0, centre[1] - 11.0, hi[2]], [centre[0] - 13.0, centre[1] + 5.0, hi[2]]])
    assert painted.region_at(probes).tolist() == [2, 0, 1, 1]


def test_an_unpainted_3mf_has_no_painting(tmp_path):
    path = str(tmp_path / "plain.3mf")
    trimesh.creation.box([20.0, 20.0, 10.0]).export(path)
    mesh, _ = job.load(path, job.check_parameters({}))
    assert "painted" not in mesh.metadata and paint.read_3mf(path) is None


def test_a_hostile_3mf_painting_is_refused(tmp_path):
    path = str(tmp_path / "bomb.3mf")
    entity = ('<?xml version="1.0"?><!DOCTYPE m [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;">]>'
              '<model xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02"><resources>'
              '<object id="1"><mesh><vertices/><triangles><triangle v1="0" v2="0" v3="0" paint_color="&b;"/>'
              '</triangles></mesh></object></resources><build><item objectid="1"/></build></model>')
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("3D/3dmodel.model", entity)
    with pytest.raises(paint.PaintError, match="document type"):
        paint.read_3mf(path)


@pytest.fixture(scope="module")
def painted_box(tmp_path_factory):
    """The painted box designed: its top (region 1) in 3 mm squares 2 mm deep, its +Y side (region 2) none,
    the rest in 5.5 mm hexagons; through the command line, as a user runs it."""
    folder = tmp_path_factory.mktemp("painted")
    path = str(folder / "box.3mf")
    painted_3mf(path, "orca")
    p = subprocess.run([sys.executable, "-m", "octoprint_magnetophoretic.cli", "design", path, "-o",
                        str(folder / "out"), "--cell-size", "5.5", "--eraser", "0", "--region",
                        "1:name=top,shape=square,size=3,depth=2", "--region", "2:none"],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    bundle = str(folder / "out" / "box.design.json")
    return bundle, json.loads(open(bundle).read()), p.stdout


def test_each_painted_region_gets_its_own_cells(painted_box):
    from geometry.bundle import load_design

    path, data, stdout = painted_box
    record = data["parameters"]
    design = load_design(path)
    regions = record["cell_regions"]
    assert len(regions) == len(design.cells) > 30
    found = {r["region"]: r["cells"] for r in record["regions_found"]}
    assert found[2] == 0 and found[1] >= 20 and found[0] >= 10, found
    assert "region 1 (top): %d cells" % found[1] in stdout
    for cell in design.cells:
        region = regions[cell["id"]]
        if region == 1:
            assert cell["volume"] < 45.0, cell      # 3 x 3 mm squares, 4 mm deep
        elif cell["id"] not in record["adjusted"]:
            assert region == 0 and cell["volume"] > 50.0, cell  # 5.5 mm hexagons
    # the top's cells are 2 mm deep (their bottoms raised, their outer screen where the others' is)
    solids = design.cell_solids()
    for cell in design.cells:
        lo, hi = np.array(solids[cell["id"]].bounding_box()).reshape(2, 3)
        if regions[cell["id"]] == 1:
            assert 1.7 < hi[2] - lo[2] < 2.3 and abs(hi[2] - top_of(design, solids)) < 0.05, (lo, hi)
    # the cells on the top are all the region's; none lies on the +Y side that region 2 covers
    centres = np.array([c["centre"] for c in design.cells])
    top = centres[:, 2] > centres[:, 2].max() - 1.0
    assert set(np.array(regions)[top]) == {1}
    facing = np.array([c["axis"] for c in design.cells]) @ np.array([[1, -1, 0, 0], [0, 0, 1, -1], [0, 0, 0, 0]])
    counts = (np.abs(facing) > 0.9) & (facing > 0)  # cells facing +X, -X, +Y, -Y
    assert counts[:, 2].sum() == 0 and min(counts[:, 0].sum(), counts[:, 1].sum(), counts[:, 3].sum()) >= 5


def top_of(design, solids):
    """The highest point of any cell (the top's cells end at M')."""
    return max(np.array(s.bounding_box())[5] for s in solids.values())


def test_regions_without_a_painting_are_refused(tmp_path):
    model = str(tmp_path / "cube.stl")
    trimesh.creation.box([30.0, 30.0, 30.0]).export(model)
    p = subprocess.run([sys.executable, "-m", "octoprint_magnetophoretic.cli", "design", model, "-o",
                        str(tmp_path / "o"), "--region", "1:size=3"], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and "need a painting" in p.stderr
    p = subprocess.run([sys.executable, "-m", "octoprint_magnetophoretic.cli", "design", model, "-o",
                        str(tmp_path / "o"), "--region", "1:colour=red"], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and "colour=red" in p.stderr


def test_a_painting_cleared_stays_cleared_in_the_kept_state(tmp_path):
    """The editor's state keeps the painting beside it for its model; a state saved without one
    (the user cleared it) has none when read again."""
    from octoprint_magnetophoretic.sessions import EditorSessions

    store = EditorSessions(str(tmp_path))
    painting = {"faces": 12, "codes": {"0": "4"}}
    store.write("ann", {"model": "box.stl", "params": {}, "paint": painting})
    assert store.read("ann")["paint"] == painting
    store.write("ann", {"model": "box.stl", "params": {"cell_size": 5}})
    assert "paint" not in store.read("ann") and store.read("ann")["params"] == {"cell_size": 5}
