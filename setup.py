"""OctoPrint-Magnetophoretic: an OctoPrint plugin and CLI for printing magnetophoretic displays."""

import os

from setuptools import Extension, find_packages, setup

setup(
    name="OctoPrint-Magnetophoretic",
    version="0.1.0",
    description="Print magnetophoretic displays: Cura G-code + cell design in, injected G-code out",
    long_description=open("README.md", encoding="utf-8").read(),
    long_description_content_type="text/markdown",
    author="octoprint-magnetophoretic developers",
    license="AGPLv3",
    python_requires=">=3.9,<4",
    packages=find_packages(include=["octoprint_magnetophoretic", "octoprint_magnetophoretic.*",
                                    "geometry", "geometry.*"]),
    include_package_data=True,
    package_data={"octoprint_magnetophoretic": ["templates/*", "static/**/*", "translations/**/*"]},
    zip_safe=False,
    # closest points on a mesh in C (about 3x the numpy search's speed); optional: where it does
    # not build (no compiler), geometry.sdf falls back to numpy
    ext_modules=[Extension("geometry._bvh", ["geometry/_bvh.c"], optional=True, extra_compile_args=["-O3"],
                           libraries=[] if os.name == "nt" else ["m"])],
    install_requires=[
        "trimesh>=4.0",
        "manifold3d>=3.0",
        "numpy>=1.22",
        "scipy>=1.8",
        "shapely>=2.0",
        "pyserial>=3.4",
        "PyYAML>=5.1",
    ],
    extras_require={
        # the plugin itself; the engine and the CLI run without it
        "octoprint": ["OctoPrint>=1.10"],
        "test": ["pytest>=7", "lxml", "networkx", "OctoPrint>=1.10", "playwright>=1.40", "requests"],
    },
    entry_points={
        "octoprint.plugin": ["magnetophoretic = octoprint_magnetophoretic"],
        "console_scripts": ["magnetophoretic = octoprint_magnetophoretic.cli:main"],
    },
)
