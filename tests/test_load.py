"""Loading and repairing real models (the shared test meshes) and refusing broken input."""

import os

import pytest

from geometry.load import ModelError, load_model
from geometry.meshes import to_manifold

MODELS = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "shared",
                      "models")


def model(name):
    path = os.path.join(MODELS, name)
    if not os.path.isfile(path):
        if os.environ.get("CI"):
            pytest.fail("the shared models are missing: %s" % path)
        pytest.skip("shared models not present")
    return path


def test_bunny_holes_are_closed_and_it_is_placed_on_the_bed():
    mesh, repairs = load_model(model("stanford-bunny.obj"), size=60.0, up="y")
    assert "closed 5 holes" in repairs
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert max(mesh.extents) == pytest.approx(60.0)
    assert mesh.bounds[0][2] == pytest.approx(0.0)
    assert abs(mesh.bounds.mean(axis=0)[0]) < 1e-6
    # the paper's bunny at 60 mm: about 43 cm³ once closed
    assert 42000 < mesh.volume < 44500
    to_manifold(mesh)


def test_a_3mf_model_loads(tmp_path):
    """3MF models (the editor accepts them) are read by trimesh, which needs lxml and networkx:
    install_requires must bring both."""
    load_model(model("spot.obj"), size=20.0)[0].export(str(tmp_path / "spot.3mf"))
    mesh, _ = load_model(str(tmp_path / "spot.3mf"), size=40.0)
    assert mesh.is_watertight and mesh.volume > 0 and max(mesh.extents) == pytest.approx(40.0)


@pytest.mark.parametrize("name", ["cow.obj", "fandisk.obj", "rocker-arm.obj", "homer.obj", "spot.obj"])
def test_closed_models_load_as_solids(name):
    mesh, _ = load_model(model(name), size=50.0)
    assert mesh.is_watertight and mesh.volume > 0
    to_manifold(mesh)


def test_teapot_with_several_open_bodies_is_repaired():
    mesh, repairs = load_model(model("teapot.obj"), size=60.0)
    assert any(r.startswith("closed") for r in repairs) and any(r.startswith("united") for r in repairs)
    assert mesh.is_watertight and mesh.volume > 0


def test_torn_surface_is_refused_with_the_reason():
    with pytest.raises(ModelError, match="not simple holes"):
        load_model(model("suzanne.obj"))


@pytest.mark.parametrize("content,suffix,message", [
    (b"", ".stl", "cannot read|no triangles"),
    (b"solid x\nendsolid x\n", ".stl", "no triangles|cannot read"),
    (b"hello", ".txt", "not a model file"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", ".obj", "no triangles"),
])
def test_bad_files(tmp_path, content, suffix, message):
    path = tmp_path / ("bad" + suffix)
    path.write_bytes(content)
    with pytest.raises(ModelError, match=message):
        load_model(str(path))


@pytest.mark.parametrize("name, up", [("stanford-bunny.obj", "y"), ("teapot.obj", "y"), ("homer.obj", "y")])
def test_the_up_axis_is_guessed_from_a_flat_base(name, up):
    """Scans stored Y-up stand on a flat base at their lowest Y: the editor starts them that way up."""
    mesh, _ = load_model(os.path.join(MODELS, name), up="z")
    assert mesh.metadata["up_guess"][0] == up


def test_the_up_axis_guess_takes_the_largest_flat_face_and_keeps_z_without_one(tmp_path):
    import numpy as np
    import trimesh

    flat = trimesh.creation.box([40, 30, 10])  # lying on its largest face: Z up
    flat.export(str(tmp_path / "flat.stl"))
    on_side = flat.copy()  # the same box turned so that its largest face looks down -Y
    on_side.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    on_side.export(str(tmp_path / "side.stl"))
    trimesh.creation.icosphere(3, 10).export(str(tmp_path / "ball.stl"))
    guesses = {n: load_model(str(tmp_path / (n + ".stl")))[0].metadata["up_guess"] for n in ("flat", "side", "ball")}
    assert guesses["flat"][0] == "z" and guesses["flat"][1] > 0.3
    assert guesses["side"][0] == "y" and guesses["side"][1] > 0.3
    assert guesses["ball"] == ("z", guesses["ball"][1]) and guesses["ball"][1] < 0.005  # nothing to go by
    # loading it the guessed way up puts that base on the bed
    mesh, _ = load_model(str(tmp_path / "side.stl"), up=guesses["side"][0])
    assert mesh.extents[2] == pytest.approx(10.0)


def test_the_one_sort_edge_checks_agree_with_trimesh_on_damaged_surfaces():
    """`edge_use` (closed, winding, bodies from one sort of the edges) says what trimesh's own
    watertight, winding and split checks say, on a closed model and on copies broken each way."""
    import numpy as np
    import trimesh

    from geometry.load import edge_use, signed_volume

    cow, _ = load_model(model("cow.obj"), size=50.0)
    far = cow.copy()
    far.apply_translation([200.0, 0.0, 0.0])
    flipped = cow.copy()
    flipped.faces[:40] = flipped.faces[:40, ::-1]
    cases = {"closed": cow, "open": trimesh.Trimesh(cow.vertices, cow.faces[1:], process=False),
             "two bodies": trimesh.util.concatenate([cow, far]), "flipped patch": flipped,
             "inside out": trimesh.Trimesh(cow.vertices, cow.faces[:, ::-1], process=False)}
    for name, mesh in cases.items():
        closed, consistent, bodies = edge_use(mesh.faces)
        assert closed == mesh.is_watertight, name
        if closed:
            assert consistent == mesh.is_winding_consistent, name
            assert bodies == len(mesh.split(only_watertight=False)), name
            if consistent:  # (trimesh's volume of a surface wound both ways is its own)
                assert signed_volume(mesh.vertices, mesh.faces) == pytest.approx(mesh.volume, rel=1e-9), name
        else:
            assert consistent is None and bodies is None, name
    assert [edge_use(cases[k].faces)[1:] for k in ("closed", "two bodies", "flipped patch")] == [
        (True, 1), (True, 2), (False, 1)]
    assert signed_volume(cases["inside out"].vertices, cases["inside out"].faces) < 0 < np.float64(cow.volume)
