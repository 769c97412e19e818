"""Finding the design in the G-code, and refusing G-code that was not sliced from it."""

import numpy as np
import pytest
import trimesh

from geometry.bundle import load_design
from octoprint_magnetophoretic.engine import scan
from octoprint_magnetophoretic.engine.registration import RegistrationError, register


@pytest.fixture(scope="module")
def design(panel_factory):
    # an asymmetric body: a 40 x 30 panel whose dump tray sits at one side
    return load_design(panel_factory(width=40.0, height=30.0, shape="square", size=4.0))


def _body(design):
    return trimesh.load(design.folder + "/" + design.body_file, force="mesh")


def test_translation_found_from_the_gcode(curaengine, design, tmp_path):
    src = curaengine.slice_models([design.folder + "/" + design.body_file], str(tmp_path / "a.gcode"))
    reg = register(scan.scan_file(src), design)
    # CuraEngine's command line puts model coordinates at the bed centre (110, 110)
    assert reg.offset == pytest.approx([110.0, 110.0, 0.0], abs=0.05)


def test_moved_on_the_bed_is_fine(curaengine, design, tmp_path):
    mesh = _body(design)
    mesh.apply_translation([-30.0, 25.0, 0.0])
    path = str(tmp_path / design.body_file)
    mesh.export(path)
    reg = register(scan.scan_file(curaengine.slice_models([path], str(tmp_path / "a.gcode"))), design)
    assert reg.offset == pytest.approx([80.0, 135.0, 0.0], abs=0.05)


@pytest.mark.parametrize("change,message", [
    ("rotate90", "rotated by 90"),
    ("rotate180", "rotated or mirrored"),
    ("scale", "scaled"),
    ("other", "another model"),
])
def test_wrong_gcode_is_refused(curaengine, design, tmp_path, change, message):
    mesh = _body(design)
    centre = mesh.bounds.mean(axis=0)
    if change == "rotate90":
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 0, 1], centre))
    elif change == "rotate180":
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi, [0, 0, 1], centre))
    elif change == "scale":
        mesh.apply_scale(1.1)
    else:
        mesh = trimesh.creation.box([40.0, 55.0, 4.2])
        mesh.apply_translation([20.0, 7.5, 2.1])
    mesh.apply_translation([0, 0, -mesh.bounds[0][2]])
    path = str(tmp_path / design.body_file)
    mesh.export(path)
    src = curaengine.slice_models([path], str(tmp_path / "a.gcode"))
    with pytest.raises(RegistrationError, match=message):
        register(scan.scan_file(src), design)


def test_raft_registers_z_from_the_first_layer(curaengine, design, tmp_path):
    src = curaengine.slice_models([design.folder + "/" + design.body_file], str(tmp_path / "r.gcode"),
                                  adhesion_type="raft")
    s = scan.scan_file(src)
    reg = register(s, design, first_layer_height=0.3)
    first_body = reg.layers[0][0]
    assert reg.bottom == pytest.approx(first_body.top - 0.3)
    assert reg.bottom > 0.5  # lifted onto the raft
