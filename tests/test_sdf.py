"""Signed distance and shell offsets against shapes whose distances are known exactly."""

import math
import os

import numpy as np
import pytest
import trimesh

from geometry.sdf import SignedDistance, closest_on_triangles


def _require_compiled():
    import geometry.sdf as sdf

    if sdf._bvh is None:
        if os.environ.get("CI"):
            pytest.fail("geometry._bvh was not built (setup.py compiles it)")
        pytest.skip("geometry._bvh is not built")


@pytest.fixture(params=["compiled", "numpy"])
def search(request, monkeypatch):
    """Each test with the C closest-point search (geometry._bvh) and with its numpy fallback."""
    import geometry.sdf as sdf

    if request.param == "compiled":
        _require_compiled()
    else:
        monkeypatch.setattr(sdf, "_bvh", None)
    return request.param


def test_closest_point_regions():
    a, b, c = (np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]]))
    cases = {(0.2, 0.2, 1.0): ((0.2, 0.2, 0), 0), (-1, -1, 0): ((0, 0, 0), 4), (2, -0.5, 0): ((1, 0, 0), 5),
             (0.5, -1, 0): ((0.5, 0, 0), 1), (-1, 0.5, 0): ((0, 0.5, 0), 3), (1, 1, 0): ((0.5, 0.5, 0), 2)}
    for p, (q, region) in cases.items():
        got, reg = closest_on_triangles(np.array([p], dtype=float), a, b, c)
        assert got[0] == pytest.approx(q) and reg[0] == region, p


def test_compiled_search_finds_the_closest_of_all_faces():
    """The C search against brute force (every point against every face): the same distances
    and closest points, also for flat triangles (collinear corners, or all three in one point)."""
    _require_compiled()
    torus = trimesh.creation.torus(major_radius=10.0, minor_radius=3.0, major_sections=64, minor_sections=32)
    sd = SignedDistance(torus)
    p = np.random.default_rng(4).uniform(-16, 16, (1500, 3))
    q, _ = sd.closest(p)
    tri = torus.vertices[torus.faces]
    for lo in range(0, len(p), 100):
        rep = np.repeat(p[lo:lo + 100], len(tri), axis=0)
        t = np.tile(tri, (len(p[lo:lo + 100]), 1, 1))
        got, _ = closest_on_triangles(rep, t[:, 0], t[:, 1], t[:, 2])
        d = np.linalg.norm(rep - got, axis=1).reshape(-1, len(tri))
        assert np.linalg.norm(p[lo:lo + 100] - q[lo:lo + 100], axis=1) == pytest.approx(d.min(axis=1), abs=1e-9)
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0], [5, 5, 5]], [[0, 1, 2], [3, 3, 3]], process=False)
    d = SignedDistance(flat, signs=False).unsigned(np.array([[1.0, 1, 0], [3, 0, 0], [0.5, 0, 2], [5, 5, 6]]))
    assert d == pytest.approx([1.0, 1.0, 2.0, 1.0])
    # a soup of slivers (their corners a hair off one line) and ordinary triangles, many leaves
    # of them, probed close by and far off: a face is skipped only where it is provably farther
    # (a wrongly skipped one is off by about its size; a sliver's closest point is good to ~1e-7)
    rng = np.random.default_rng(5)
    base = rng.uniform(-10, 10, (600, 1, 3))
    along = rng.normal(size=(600, 1, 3))
    sliver = base + along * np.array([[0.0], [1.0], [2.0]]) + rng.normal(scale=1e-9, size=(600, 3, 3))
    plain = base + rng.normal(scale=0.7, size=(600, 3, 3))
    soup = np.concatenate([sliver, plain]).reshape(-1, 3)
    mesh = trimesh.Trimesh(soup, np.arange(len(soup)).reshape(-1, 3), process=False)
    near = soup[rng.integers(0, len(soup), 300)] + rng.normal(scale=1e-3, size=(300, 3))
    p = np.concatenate([rng.uniform(-14, 14, (300, 3)), near])
    got = SignedDistance(mesh, signs=False).unsigned(p)
    tri = soup.reshape(-1, 3, 3)
    rep = np.repeat(p, len(tri), axis=0)
    t = np.tile(tri, (len(p), 1, 1))
    brute = np.linalg.norm(rep - closest_on_triangles(rep, t[:, 0], t[:, 1], t[:, 2])[0], axis=1).reshape(len(p), -1)
    assert got == pytest.approx(brute.min(axis=1), abs=1e-6)


def test_distance_to_candidate_faces_is_to_the_nearest_of_them(search):
    """`distance_to_faces` (the shell's exact distances beyond the surface's own nodes): each
    point's distance to the nearest of its own candidate faces, not to the whole mesh."""
    torus = trimesh.creation.torus(major_radius=10.0, minor_radius=3.0, major_sections=48, minor_sections=24)
    sd = SignedDistance(torus, signs=False)
    rng = np.random.default_rng(6)
    p = rng.uniform(-16, 16, (400, 3))
    cands = rng.integers(0, len(torus.faces), (400, 5))
    tri = torus.vertices[torus.faces[cands.ravel()]]
    rep = np.repeat(p, 5, axis=0)
    brute = np.linalg.norm(rep - closest_on_triangles(rep, tri[:, 0], tri[:, 1], tri[:, 2])[0], axis=1)
    assert sd.distance_to_faces(p, cands) == pytest.approx(brute.reshape(400, 5).min(axis=1), abs=1e-5)
    # a candidate list that holds the closest face gives the true distance
    _, face = sd.closest(p)
    with_it = np.column_stack([cands[:, :2], face])
    assert sd.distance_to_faces(p, with_it) == pytest.approx(sd.unsigned(p), abs=1e-9)


def test_sphere_and_torus_distances_and_signs(search):
    rng = np.random.default_rng(3)
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=10.0)
    p = rng.uniform(-16, 16, (20000, 3))
    d = SignedDistance(sphere)(p)
    exact = 10.0 - np.linalg.norm(p, axis=1)
    assert np.abs(d - exact).max() < 0.02  # the icosphere's facets lie up to 0.012 mm inside
    torus = trimesh.creation.torus(major_radius=10.0, minor_radius=3.0, major_sections=128, minor_sections=64)
    p = rng.uniform(-15, 15, (20000, 3))
    d = SignedDistance(torus)(p)
    exact = 3.0 - np.hypot(np.hypot(p[:, 0], p[:, 1]) - 10.0, p[:, 2])
    assert np.abs(d - exact).max() < 0.02
    # the hole of the torus is outside, its tube inside
    assert np.all((d > 0) == (exact > 0)) or np.all(np.abs(exact[(d > 0) != (exact > 0)]) < 0.02)


def test_sphere_shell_offsets_are_accurate():
    from geometry.shell import make_shell

    r, depth, screen = 8.0, 3.0, 0.6
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=r)
    shell = make_shell(sphere, depth=depth, screen=screen, grid=1.0)
    assert shell.outer.volume() == pytest.approx(4 / 3 * math.pi * (r + depth) ** 3, rel=0.01)
    assert shell.wall.volume() == pytest.approx(4 / 3 * math.pi * ((r + depth + screen) ** 3 - (r - screen) ** 3),
                                                rel=0.01)
    assert shell.deviation["outer"]["max"] < 0.05 and shell.deviation["wall"]["max"] < 0.05


def test_winding_numbers_count_overlapping_parts():
    from geometry.winding import grid_winding, point_winding

    a = trimesh.creation.icosphere(subdivisions=3, radius=5.0)
    b = a.copy()
    b.apply_translation([4.0, 0, 0])
    both = trimesh.util.concatenate([a, b])  # one mesh whose surface passes through itself
    x, y, z = np.arange(-7, 11, 0.7) + 0.013, np.arange(-7, 7, 0.7) + 0.021, np.arange(-7, 7, 0.7) + 0.031
    winding, unsure = grid_winding(both.vertices, both.faces, x, y, z)
    pts = np.stack(np.meshgrid(x, y, z, indexing="ij"), axis=-1).reshape(-1, 3)
    expected = (SignedDistance(a)(pts) > 0).astype(int) + (SignedDistance(b)(pts) > 0)
    assert not unsure.any() and np.array_equal(winding.ravel(), expected) and (expected == 2).sum() > 100
    # faces exactly at node heights: a node on the top face is outside, one on the bottom inside
    # (a crossing counts for the nodes strictly below it), in every column
    cube = trimesh.creation.box(extents=[2.0, 2.0, 2.0])
    x, y = np.arange(-1.75, 1.8, 0.5), np.arange(-1.65, 1.8, 0.5)  # (no ray along a face's diagonal)
    z = np.arange(-2.0, 2.01, 0.25)
    winding, unsure = grid_winding(cube.vertices, cube.faces, x, y, z)
    inside = (np.abs(x)[:, None, None] < 1) & (np.abs(y)[None, :, None] < 1) & ((z >= -1) & (z < 1))[None, None, :]
    assert not unsure.any() and np.array_equal(winding, inside.astype(int))
    some = pts[::37]
    assert np.array_equal(point_winding(both.vertices, both.faces, some), expected[::37])


def test_overlapping_parts_are_offset_as_their_union():
    """A model whose surface passes through itself (parts pushed into each other, as in the shared
    cow): the offsets follow the union's outer surface, and no cell sits on a buried face."""
    from geometry.design import make_design
    from geometry.meshes import to_manifold, to_trimesh
    from geometry.shell import make_shell

    a = trimesh.creation.icosphere(subdivisions=4, radius=10.0)
    b = a.copy()
    b.apply_translation([12.0, 0, 0])
    both = trimesh.util.concatenate([a, b])
    both.apply_translation([0, 0, 10.0])
    union = to_trimesh(to_manifold(a) + to_manifold(b))
    union.apply_translation([0, 0, 10.0])
    exact = SignedDistance(union)
    shell = make_shell(both, depth=3.0, screen=0.6)
    assert shell.overlap > 0
    outer = shell.outer.to_mesh()
    d = exact(np.asarray(outer.vert_properties, dtype=np.float64)[:, :3])
    assert np.abs(d + 3.0).max() < 0.05  # on the union's offset, vertices exact up to float32
    body, cells, info = make_design(both, shape="hexagon", size=4.0, gap=1.0, depth=3.0, screen=0.6, dump_tray=False,
                                    access=0)
    assert info["dropped_why"]["buried"] > 0 and any("overlap" in w for w in info["warnings"])
    # every cell lies between the union's surface and its offset (none inside the other sphere)
    centres = np.array([c.centroid for _, c, _ in cells]) - np.array(info["shift"])
    assert np.all(exact(centres) < 0) and len(cells) > 20


def test_screens_keep_their_thickness_along_a_concave_edge():
    """Inside the concave edge of an L-shaped block the inner offset is a fillet of the screen's
    radius: flat faces between its vertices would thin the inner screen to about 0.5 mm, so they
    are split onto the offset."""
    import manifold3d as m3

    from geometry.meshes import parts, to_trimesh
    from geometry.shell import make_shell

    block = to_trimesh(m3.Manifold.cube([30, 20, 8]) + m3.Manifold.cube([8, 20, 30]))
    shell = make_shell(block, depth=3.0, screen=0.6)
    assert min(shell.deviation["screens"].values()) >= 0.55
    # one outer surface and the hollow's (negative) surface, nothing loose
    assert sorted(np.sign([p.volume() for p in parts(shell.wall)])) == [-1, 1]


def test_projections_that_pass_the_medial_axis_land_on_the_offset(search):
    """Above the concave edge of an L-shaped block, a point moved out to the offset can pass the
    plane where the closest face changes; whether it moved a little (checked against the faces
    already found) or far (searched anew), it must end on the offset."""
    import manifold3d as m3

    from geometry.meshes import to_trimesh

    block = to_trimesh(m3.Manifold.cube([30, 20, 8]) + m3.Manifold.cube([8, 20, 30]))
    sd = SignedDistance(block)
    rng = np.random.default_rng(5)
    # around the concave edge along y at (8, y, 8), where the offset by 2 mm is a fillet's
    # arc of radius 2 about the edge's normal lines' crossing at (10, y, 10)
    angle = rng.uniform(0.0, np.pi / 2.0, 4000)
    radius = 2.0 * np.concatenate([rng.uniform(0.99, 1.0, 2000), rng.uniform(0.5, 1.0, 2000)])
    p = np.column_stack([10.0 - radius * np.cos(angle), rng.uniform(2, 18, 4000), 10.0 - radius * np.sin(angle)])
    p[:, 0] += rng.normal(0.0, 0.5, 4000)  # off the crossing, so the two faces' normal lines part
    out = sd.project(p, -2.0)
    exact = np.abs(SignedDistance(block)(out, k=64))
    assert np.abs(exact - 2.0).max() < 1e-4

def test_marching_cubes_close_every_surface():
    """Level sets of rough fields (ambiguous faces everywhere), with lattice nodes exactly on the
    level and solids cut by the lattice's border, are closed 2-manifolds, consistently wound
    outward (manifold3d accepts them; no edge has more than two faces)."""
    import manifold3d as m3

    from geometry.levelset import level_set

    rng = np.random.default_rng(5)
    for trial in range(8):
        n = rng.integers(6, 16, size=3)
        values = np.round(rng.normal(size=tuple(n)), 1)  # many nodes exactly at 0.0
        verts, faces = level_set(values, np.zeros(3), 1.0, 0.0)
        solid = m3.Manifold(m3.Mesh(vert_properties=verts.astype(np.float32), tri_verts=faces.astype(np.uint32)))
        assert len(faces) and solid.status() == m3.Error.NoError, trial
        assert solid.volume() > 0
        mesh = trimesh.Trimesh(verts, faces, process=False)
        assert mesh.is_watertight and mesh.is_winding_consistent, trial
        edges = np.sort(mesh.edges, axis=1)
        assert np.unique(edges, axis=0, return_counts=True)[1].max() == 2, trial
    # a ball: the volume of the extracted solid approaches the ball's
    axis = np.arange(-8, 9) * 1.0
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1)
    verts, faces = level_set(6.0 - np.linalg.norm(grid, axis=-1), np.full(3, -8.0), 1.0, 0.0)
    ball = trimesh.Trimesh(verts, faces, process=False)
    assert ball.is_watertight and ball.volume == pytest.approx(4 / 3 * math.pi * 6.0 ** 3, rel=0.03)
    assert np.abs(np.linalg.norm(verts, axis=1) - 6.0).max() < 0.1  # on the lattice's cut edges


def test_reported_screens_are_the_thinnest_over_all_faces():
    """The rocker arm's offsets bend along saddles, where a face across a convex bend strays
    outward too; its screens hold 0.55 mm over every face of the wall, and the figures the shell
    reports are the thinnest found over all faces (not a rosier sample)."""
    from geometry.load import load_model
    from geometry.meshes import to_trimesh
    from geometry.shell import make_shell

    from conftest import MODELS

    mesh, _ = load_model(os.path.join(MODELS, "rocker-arm.obj"), size=60.0, up="z")
    sd = SignedDistance(mesh)
    shell = make_shell(mesh, depth=4.0, screen=0.6, surface=sd)
    wall = to_trimesh(shell.wall)
    centres = wall.triangles_center
    d = sd(centres)
    inner = d[d > 0].min()  # the hollow's surface, inside the model
    outer = SignedDistance(to_trimesh(shell.outer), signs=False).unsigned(centres[d < 0]).min()
    assert min(inner, outer) >= 0.55
    assert shell.deviation["screens"]["inner"] == pytest.approx(inner, abs=2e-3)
    assert shell.deviation["screens"]["outer"] <= outer + 2e-3


def test_an_offset_keeps_its_solid_parts_and_drops_voids_and_crumbs():
    """An inner offset can come out with a void (a closed surface facing inward) and crumbs (tiny
    separate solids in a crease): the shell keeps only the solid parts worth printing."""
    from geometry.shell import _clean

    big = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    void = trimesh.creation.icosphere(subdivisions=2, radius=4.0)
    void.invert()  # its faces point inward: a hollow inside the big sphere
    crumb = trimesh.creation.icosphere(subdivisions=1, radius=0.3)
    second = trimesh.creation.icosphere(subdivisions=2, radius=5.0)
    crumb.apply_translation([30.0, 0.0, 0.0])
    second.apply_translation([-30.0, 0.0, 0.0])
    parts = [big, void, crumb, second]
    verts = np.vstack([p.vertices for p in parts])
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    faces = np.vstack([p.faces + o for p, o in zip(parts, offsets)])
    solid, (kept_verts, kept_faces) = _clean(verts, faces)
    assert solid.volume() == pytest.approx(big.volume + second.volume, rel=1e-6)
    assert len(solid.decompose()) == 2  # the big sphere (solid, no void) and the second one
    # the surface it gives back (the screens are measured on it) is the solid's, not the void's
    assert len(kept_faces) == len(big.faces) + len(second.faces)
    assert trimesh.Trimesh(kept_verts, kept_faces).volume == pytest.approx(big.volume + second.volume, rel=1e-6)
    # a clean surface comes through whole
    assert _clean(big.vertices, big.faces)[0].volume() == pytest.approx(big.volume, rel=1e-6)


def test_a_model_too_thin_for_its_screens_is_told_so():
    """A plate thinner than twice the screen has no inner offset: the design says the model is too
    thin for its screens (not that some offset came out empty)."""
    from geometry.shell import make_shell

    plate = trimesh.creation.box(extents=(30.0, 30.0, 1.0))
    with pytest.raises(ValueError, match="too thin for its screens: nothing of it lies 0.60 mm inside"):
        make_shell(plate, depth=2.0, screen=0.6, grid=1.0)


def test_signed_queries_on_threads_share_one_making_of_the_pseudonormals(monkeypatch):
    """The shell's offsets query one search on three threads; its pseudonormals are made at the
    first signed query, so a query that comes while they are half made waits for them, and every
    thread gets what one thread alone gets."""
    import threading
    import time
    from concurrent.futures import ThreadPoolExecutor

    ball = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    points = np.random.default_rng(3).uniform(-12.0, 12.0, size=(300, 3))
    alone = SignedDistance(ball).project(points, -1.0)
    made, making = SignedDistance._pseudonormals, threading.Event()

    def slowly(self, tri):  # the vertex normals first, the edge normals a while later
        made(self, tri)
        en, self.en = self.en, None
        making.set()
        time.sleep(0.3)
        self.en = en

    monkeypatch.setattr(SignedDistance, "_pseudonormals", slowly)
    shared = SignedDistance(ball)

    def after_the_start():
        making.wait(5.0)
        return shared.project(points, -1.0)

    with ThreadPoolExecutor(3) as pool:
        jobs = [pool.submit(shared.project, points, -1.0)] + [pool.submit(after_the_start) for _ in range(2)]
        for job in jobs:
            assert np.allclose(job.result(), alone)
