"""The paper's showcase designs, built from generated models with the design back end.

    .venv/bin/python examples/showcase.py [-o OUTDIR] [cup] [strap] [tile]

- cup: an espresso cup whose front carries the paper's 16 x 10 square cells (4 mm, 1 mm gap);
- strap: a curved watch strap with square cells in straight rows along its outer face;
- tile: a flat hexagonal tile covered with tiled hexagon cells.

Each writes `<name>.model.stl` (the input) and the design bundle (`<name>.body.stl`,
`<name>.cells.3mf`, `<name>.design.json`) to OUTDIR, ready for Cura and `magnetophoretic inject`.
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def cup_model():
    """An espresso cup: 30 mm outer radius, 55 mm tall, 5 mm walls and base (mm, on the bed)."""
    import manifold3d as m3

    from geometry.meshes import to_trimesh

    outer = m3.Manifold.cylinder(55.0, 30.0, 30.0, 160)
    inner = m3.Manifold.cylinder(55.0, 25.0, 25.0, 160).translate([0.0, 0.0, 5.0])
    return to_trimesh(outer - inner)


def strap_model():
    """A watch strap bent over a 30 mm radius through 150°: 24 mm wide, 6 mm thick (mm, on the bed)."""
    import shapely
    import trimesh

    angles = np.radians(np.linspace(15.0, 165.0, 121))
    outer = np.column_stack([33.0 * np.cos(angles), 33.0 * np.sin(angles)])
    inner = np.column_stack([27.0 * np.cos(angles[::-1]), 27.0 * np.sin(angles[::-1])])
    section = shapely.Polygon(np.vstack([outer, inner]))
    mesh = trimesh.creation.extrude_polygon(section, 24.0)
    # the section lies in x-z (the strap bends over the y axis), its ends on the bed
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    mesh.apply_translation(-mesh.bounds[0] * [0, 0, 1] - [0, -12.0, 0])
    return mesh


def tile_model():
    """A hexagonal tile, 70 mm across corners and 8 mm thick (mm, on the bed)."""
    import trimesh

    from geometry.cells import outline

    return trimesh.creation.extrude_polygon(outline("hexagon", 70.0, angle=np.pi / 6), 8.0)


SHOWCASE = {
    # the front of the cup: the outside (the inner wall at the back faces -y too) facing -y within
    # 74° and between 3 and 50 mm high; the lattice fitted to it holds 16 columns x 10 rows
    "cup": (cup_model, {"model_size": 0, "shape": "square", "layout": "grid", "cell_size": 4.0, "gap": 1.0,
                        "depth": 3.0, "screen": 0.6, "region": "-y", "region_angle": 74.0,
                        "region_box": [[-40, -40, 3.0], [40, 0, 50.0]], "access": 0}),
    "strap": (strap_model, {"model_size": 0, "shape": "square", "layout": "grid", "cell_size": 4.0, "gap": 1.0,
                            "depth": 3.0, "screen": 0.6, "region": "+z", "region_angle": 70.0, "access": 0}),
    "tile": (tile_model, {"model_size": 0, "shape": "hexagon", "layout": "grid", "cell_size": 6.0, "gap": 1.0,
                          "depth": 3.0, "screen": 0.6, "region": "+z", "region_angle": 10.0, "access": 0}),
}


def build(name, out, progress=None):
    """Write the model and the design of showcase `name` to `out`; returns (design json, summary)."""
    from geometry import job

    make, raw = SHOWCASE[name]
    mesh = make()
    os.makedirs(out, exist_ok=True)
    mesh.export(os.path.join(out, name + ".model.stl"))
    params = job.check_parameters(raw)
    return job.run(mesh, params, out, name, progress=progress, model_name=name + ".model.stl")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("names", nargs="*", help="any of %s (default: all)" % ", ".join(SHOWCASE))
    parser.add_argument("-o", "--output", default=os.path.join("artifacts", "showcase"))
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in SHOWCASE]
    if unknown:
        parser.error("unknown showcase %s" % ", ".join(unknown))
    for name in args.names or list(SHOWCASE):
        start = time.time()
        path, s = build(name, args.output)
        print("%-6s %4d cells (%d adjusted, %d dropped), %.2f ml, body %d triangles, %.1f s -> %s"
              % (name, s["cells"], s["adjusted"], s["dropped"], s["liquid_ml"], s["triangles"],
                 time.time() - start, path))
    return 0


if __name__ == "__main__":
    sys.exit(main())
