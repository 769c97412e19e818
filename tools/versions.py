"""The Python and the installed versions of the main dependencies, one line (./dev prints it before
every test run; the test suite's header shows it too)."""

import sys
from importlib import metadata

# setup.py bounds each of these
REPORTED = ("manifold3d", "trimesh", "numpy", "scipy", "shapely", "OctoPrint", "pydantic", "pyserial", "PyYAML",
            "lxml", "networkx", "Pillow", "svgelements")


def report():
    found = []
    for name in REPORTED:
        try:
            found.append("%s %s" % (name, metadata.version(name)))
        except metadata.PackageNotFoundError:
            found.append("%s -" % name)
    try:
        from geometry import _bvh  # noqa: F401

        bvh = "built"
    except ImportError:
        bvh = "not built (numpy fallback)"
    return "python %s; %s; geometry._bvh %s" % (sys.version.split()[0], ", ".join(found), bvh)


if __name__ == "__main__":
    print(report())
