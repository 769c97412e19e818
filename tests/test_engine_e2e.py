"""The injection engine on real CuraEngine output, replayed by the Marlin simulator."""

import os

import pytest

from verify import process
from geometry.bundle import load_design
from octoprint_magnetophoretic.engine import inject_file
from octoprint_magnetophoretic.engine.registration import RegistrationError
from octoprint_magnetophoretic.engine.settings import Settings


def _slice(curaengine, design_path, tmp_path, name="out.gcode", extra_models=(), groups=None, **cura_settings):
    design = load_design(design_path)
    body = os.path.join(design.folder, design.body_file)
    out = str(tmp_path / name)
    if groups:
        return curaengine.slice_models([], out, groups=[[body]] + [list(g) for g in groups], **cura_settings)
    return curaengine.slice_models([body] + list(extra_models), out, **cura_settings)



VARIANTS = {
    "default": {},
    "relative_extrusion": {"relative_extrusion": True},
    "z_hop": {"retraction_hop_enabled": True, "retraction_hop": 1.0},
    "adaptive_layers": {"adaptive_layer_height_enabled": True},
    "raft": {"adhesion_type": "raft"},
    "firmware_retraction": {"machine_firmware_retract": True},
    "brim": {"adhesion_type": "brim"},
    "layer_0.12": {"layer_height": 0.12},
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_cura_variants_inject_every_cell(curaengine, panel_factory, tmp_path, variant):
    design = panel_factory(shape="square", size=4.0, gap=1.0, depth=3.0, screen=0.6)
    src = _slice(curaengine, design, tmp_path, **VARIANTS[variant])
    report, _ = process(src, design, tmp_path)
    assert report["totals"]["cells_injected"] == report["totals"]["cells"] == 49
    assert report["totals"]["blocks"] >= 1
    # a flat panel's cells are all ready in the last layer below the top screen
    tops = {c["z"] for c in report["cells"]}
    assert len(tops) == 1 and max(tops) <= 0.6 + 3.0 + 1e-6 + report["registration"]["bottom"]


@pytest.mark.parametrize("shape,size", [("circle", 4.0), ("hexagon", 5.0), ("square", 3.0)])
def test_shapes(curaengine, panel_factory, tmp_path, shape, size):
    design = panel_factory(shape=shape, size=size, gap=1.0, depth=2.5, screen=0.8)
    src = _slice(curaengine, design, tmp_path)
    report, _ = process(src, design, tmp_path)
    assert report["totals"]["cells_not_injectable"] == 0
    assert report["totals"]["cells_injected"] > 20


def test_two_objects_on_the_plate(curaengine, panel_factory, tmp_path):
    import trimesh

    design = panel_factory(shape="square", size=4.0)
    other = str(tmp_path / "other.stl")
    trimesh.creation.box([15, 15, 8]).apply_translation([70, 20, 4]).export(other)
    src = _slice(curaengine, design, tmp_path, extra_models=[other])
    report, _ = process(src, design, tmp_path)
    assert report["totals"]["cells_injected"] == 49


def test_one_at_a_time_is_refused(curaengine, panel_factory, tmp_path):
    import trimesh

    design = panel_factory(shape="square", size=4.0)
    other = str(tmp_path / "other.stl")
    trimesh.creation.box([10, 10, 5]).apply_translation([70, 20, 2.5]).export(other)
    src = _slice(curaengine, design, tmp_path, groups=[[other]], print_sequence="one_at_a_time")
    with pytest.raises(RegistrationError, match="one at a time"):
        inject_file(src, load_design(design), Settings(), str(tmp_path / "x.gcode"))
    assert not os.path.exists(tmp_path / "x.gcode")


def test_refill_pause_when_syringe_runs_low(curaengine, panel_factory, tmp_path):
    design = panel_factory(shape="square", size=4.0)
    src = _slice(curaengine, design, tmp_path)
    settings = Settings.from_mapping({"syringe": {"initial_ml": 1.0, "reserve_ml": 0.2}})
    report, out = process(src, design, tmp_path, settings)
    assert report["totals"]["refills"] == 1
    text = open(out).read()
    assert "@pause" in text and "M117 Refill syringe" in text


def test_firmware_e_steps_mode_and_long_purge_split(curaengine, panel_factory, tmp_path):
    design = panel_factory(shape="square", size=4.0)
    src = _slice(curaengine, design, tmp_path)
    # 93 shared steps per unit: one E unit is 86 µl; a 9 ml purge is 105 units, over a 40-unit limit
    # (9 ml is more than the printed tray holds: purge into a fixed container off the print)
    settings = Settings.from_mapping({"syringe": {"e_steps_mode": "firmware", "purge_ul": 9000.0},
                                      "marlin": {"extrude_maxlength": 40.0},
                                      "dump": {"source": "fixed", "x": 40.0, "y": 10.0, "z": 10.0}})
    report, out = process(src, design, tmp_path, settings)
    text = open(out).read()
    assert "M92 T1" not in text
    purge = text.split(";MAGNETOPHORETIC PURGE", 1)[1].split("G4", 1)[0]
    assert purge.count("G1 E") == 3  # the simulator refuses any single move over 40 units
    assert report["totals"]["cells_injected"] == 49


def test_processing_twice_is_a_no_op(curaengine, panel_factory, tmp_path):
    design = panel_factory(shape="square", size=4.0)
    src = _slice(curaengine, design, tmp_path)
    _, out = process(src, design, tmp_path)
    again = str(tmp_path / "again.gcode")
    report = inject_file(out, load_design(design), Settings(), again)
    assert report["already_processed"] is True
    assert open(again, "rb").read() == open(out, "rb").read()


def test_crlf_line_endings(curaengine, panel_factory, tmp_path):
    design = panel_factory(shape="square", size=4.0)
    src = _slice(curaengine, design, tmp_path)
    crlf = str(tmp_path / "crlf.gcode")
    with open(src, "rb") as f, open(crlf, "wb") as g:
        g.write(f.read().replace(b"\n", b"\r\n"))
    report, out = process(crlf, design, tmp_path)
    data = open(out, "rb").read()
    assert data.count(b"\n") == data.count(b"\r\n")
    assert report["totals"]["cells_injected"] == 49


@pytest.fixture(scope="module")
def wall_design(tmp_path_factory):
    """An upright wall whose cells are horizontal cylinders: openings change from layer to layer."""
    import manifold3d as m3

    from geometry.bundle import write_design
    from geometry.meshes import to_trimesh
    from geometry.panel import tray

    width, depth, screen, height = 40.0, 3.0, 0.8, 30.0
    thickness = depth + 2 * screen
    plate = m3.Manifold.cube([width, thickness, height])
    cells = []
    for i, x in enumerate(range(6, 36, 6)):
        for j, z in enumerate(range(6, 28, 6)):
            cyl = m3.Manifold.cylinder(depth, 2.0, 2.0, 48).rotate([-90, 0, 0]).translate([x, screen, z])
            cells.append(cyl)
    body = m3.Manifold.batch_boolean([plate] + cells, m3.OpType.Subtract)
    t, cavity = tray(5.0, -25.0, height)
    folder = tmp_path_factory.mktemp("wall")
    return write_design(str(folder), "wall", to_trimesh(body + t),
                        [(k, to_trimesh(c), (0.0, 1.0, 0.0)) for k, c in enumerate(cells)], dump=cavity,
                        model_bounds=[[0, 0, 0], [width, thickness, height]])


def test_horizontal_cells_are_injected_near_their_top(curaengine, wall_design, tmp_path):
    src = _slice(curaengine, wall_design, tmp_path)
    report, _ = process(src, wall_design, tmp_path)
    assert report["totals"]["cells_injected"] == 20
    # each row of cylinders (centre z = 6, 12, 18, 24) is injected in one block, where the chord
    # across the cylinder still exceeds the needle: 2 * sqrt(2^2 - 1.054^2) -> up to 1.70 mm above the axis
    assert report["totals"]["blocks"] == 4
    for cell in report["cells"]:
        axis_z = 6.0 * (1 + cell["id"] % 4)
        assert axis_z + 1.2 < cell["z"] - report["registration"]["bottom"] <= axis_z + 1.70 + 0.2
        assert 0.93 < cell["fill"] < 1.0


def test_cells_narrower_than_the_needle_are_reported(curaengine, panel_factory, tmp_path):
    design = panel_factory(shape="square", size=3.0)  # 3 mm openings
    src = _slice(curaengine, design, tmp_path)
    settings = Settings.from_mapping({"injector": {"needle_gauge": 11}})  # 3.05 mm outer diameter
    out = str(tmp_path / "o.gcode")
    report = inject_file(src, load_design(design), settings, out)
    assert report["totals"]["cells_injected"] == 0
    assert len(report["not_injectable"]) == report["totals"]["cells"]
    assert "wider than the needle (3.05 mm)" in report["not_injectable"][0]["reason"]
    assert ";MAGNETOPHORETIC NOT_INJECTABLE cell=0 reason=" in open(out).read()
    assert ";MAGNETOPHORETIC INJECT" not in open(out).read()


def test_dump_tray_overflow_is_refused(curaengine, panel_factory, tmp_path):
    from octoprint_magnetophoretic.engine.plan import PlanError

    design = panel_factory(shape="square", size=4.0)
    src = _slice(curaengine, design, tmp_path)
    # the panel's block runs at 3.5 mm: the tray (floor 1 mm) holds 26.8^2 * 2.5 mm ~ 1.8 ml by then
    settings = Settings.from_mapping({"syringe": {"purge_ul": 2500.0}})
    with pytest.raises(PlanError, match="dump tray would overflow"):
        inject_file(src, load_design(design), settings, str(tmp_path / "x.gcode"))
    assert not os.path.exists(tmp_path / "x.gcode")


@pytest.fixture(scope="module")
def stair_design(tmp_path_factory):
    """An upright wall of horizontal cylinders whose axes climb 0.2 mm from one to the next: the
    paper's rule gives each height its own stop, while their windows overlap."""
    import manifold3d as m3

    from geometry.bundle import write_design
    from geometry.meshes import to_trimesh
    from geometry.panel import tray

    width, depth, screen, height = 46.0, 3.0, 0.8, 22.0
    plate = m3.Manifold.cube([width, depth + 2 * screen, height])
    cells = []
    for row, z0 in enumerate((6.0, 14.0)):
        for i in range(7):
            axis = z0 + 0.2 * i
            cells.append(m3.Manifold.cylinder(depth, 2.0, 2.0, 48).rotate([-90, 0, 0]).translate([5.0 + 6.0 * i,
                                                                                                   screen, axis]))
    body = m3.Manifold.batch_boolean([plate] + cells, m3.OpType.Subtract)
    t, cavity = tray(5.0, -25.0, height)
    folder = tmp_path_factory.mktemp("stair")
    return write_design(str(folder), "stair", to_trimesh(body + t),
                        [(k, to_trimesh(c), (0.0, 1.0, 0.0)) for k, c in enumerate(cells)], dump=cavity,
                        model_bounds=[[0, 0, 0], [width, depth + 2 * screen, height]])


def test_fewest_stops_merges_overlapping_windows(curaengine, stair_design, tmp_path):
    """planning.strategy fewest_stops: fewer blocks than the paper's rule, every cell still over the
    minimum fill and no higher than the paper's layer, the whole file replayed by the simulator."""
    src = _slice(curaengine, stair_design, tmp_path)
    for name in ("highest", "fewest"):
        (tmp_path / name).mkdir()
    highest, _ = process(src, stair_design, tmp_path / "highest")
    fewest, _ = process(src, stair_design, tmp_path / "fewest", Settings({"planning.strategy": "fewest_stops"}))
    assert highest["totals"]["cells_injected"] == fewest["totals"]["cells_injected"] == 14
    assert highest["totals"]["blocks"] >= 10  # the heights climb by a layer: a stop for nearly each
    assert fewest["totals"]["blocks"] <= 4
    paper = {c["id"]: c for c in highest["cells"]}
    for cell in fewest["cells"]:
        assert cell["fill"] >= 0.8 - 1e-9
        assert cell["z"] <= paper[cell["id"]]["z"] + 1e-9
    # fewer stops: less purged liquid and less added time
    assert fewest["totals"]["liquid_ml"] < highest["totals"]["liquid_ml"]
    assert fewest["totals"]["added_time_s"] < highest["totals"]["added_time_s"]
