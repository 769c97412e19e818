"""Signed distance and shell offsets against shapes whose distances are known exactly."""

import math

import numpy as np
import pytest
import trimesh

from geometry.sdf import SignedDistance, closest_on_triangles


def test_closest_point_regions():
    a, b, c = (np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]]))
    cases = {(0.2, 0.2, 1.0): ((0.2, 0.2, 0), 0), (-1, -1, 0): ((0, 0, 0), 4), (2, -0.5, 0): ((1, 0, 0), 5),
             (0.5, -1, 0): ((0.5, 0, 0), 1), (-1, 0.5, 0): ((0, 0.5, 0), 3), (1, 1, 0): ((0.5, 0.5, 0), 2)}
    for p, (q, region) in cases.items():
        got, reg = closest_on_triangles(np.array([p], dtype=float), a, b, c)
        assert got[0] == pytest.approx(q) and reg[0] == region, p


def test_sphere_and_torus_distances_and_signs():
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
