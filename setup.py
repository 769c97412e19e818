"""OctoPrint-Magnetophoretic: an OctoPrint plugin and CLI for printing magnetophoretic displays."""

import os

from setuptools import Extension, find_namespace_packages, setup

setup(
    name="OctoPrint-Magnetophoretic",
    version="0.1.0",
    description="Print magnetophoretic displays: Cura G-code + cell design in, injected G-code out",
    long_description=open("README.md", encoding="utf-8").read(),
    long_description_content_type="text/markdown",
    author="octoprint-magnetophoretic developers",
    license="AGPLv3",
    python_requires=">=3.9,<4",
    # namespace packages: the asset folders (static, templates, translations) are packages too, so
    # setuptools takes their files as package data without a warning per folder
    packages=find_namespace_packages(include=["octoprint_magnetophoretic", "octoprint_magnetophoretic.*",
                                              "geometry", "geometry.*"]),
    include_package_data=True,
    package_data={"octoprint_magnetophoretic": ["templates/*", "static/**/*", "translations/**/*"]},
    zip_safe=False,
    # closest points on a mesh in C (about 3x the numpy search's speed); optional: where it does
    # not build (no compiler), geometry.sdf falls back to numpy; and the time of G-code's moves at
    # their feeds (about 10x the regular expressions' speed), where engine.prusa falls back the same way
    ext_modules=[Extension("geometry._bvh", ["geometry/_bvh.c"], optional=True, extra_compile_args=["-O3"],
                           libraries=[] if os.name == "nt" else ["m"]),
                 # (no fused multiply-add: the lines are sampled exactly where erase's numpy samples them)
                 Extension("geometry._lattice", ["geometry/_lattice.c"], optional=True,
                           extra_compile_args=["-O3", "-ffp-contract=off"], libraries=[] if os.name == "nt" else ["m"]),
                 Extension("octoprint_magnetophoretic.engine._moves", ["octoprint_magnetophoretic/engine/_moves.c"],
                           optional=True, extra_compile_args=["-O3"], libraries=[] if os.name == "nt" else ["m"])],
    # lower bounds: the versions .ci/oldest.txt pins, tested by .ci/run on Python 3.9; upper
    # bounds: below the next major nobody has tested (a fresh install takes the newest allowed,
    # which .ci/run tests too)
    install_requires=[
        "trimesh>=4.0,<6",
        "manifold3d>=3.4,<5",  # 3.4: the oldest .ci/oldest.txt tests
        "numpy>=1.22,<3",
        "scipy>=1.8,<2",
        "shapely>=2.0,<3",
        "pyserial>=3.5,<4",
        "PyYAML>=6.0.2,<7",
        # the design bundle's schema (OctoPrint 1.11 brings it too)
        "pydantic>=2.10.6,<3",
        # trimesh reads 3MF models with these
        "lxml>=4.9,<7",
        "networkx>=2.8,<4",
        # pictures for the magnet to draw (PNG, JPEG, ...)
        "Pillow>=9.5,<14",
        # own cell outlines from SVG files (pure Python: viewBox, units, transforms, arcs and curves)
        "svgelements>=1.9.6,<2",
    ],
    extras_require={
        # the plugin itself; the engine and the CLI run without it
        "octoprint": ["OctoPrint>=1.11,<2"],
        # pytest-xdist: ./dev test runs the suite on every core (up to 4), tests that share a
        # server kept on one worker
        "test": ["pytest>=7.4,<10", "pytest-xdist>=3.5,<4", "OctoPrint>=1.11,<2", "playwright>=1.40,<2",
                 "requests>=2.32.3,<3", "vermin>=1.6,<2"],
    },
    entry_points={
        "octoprint.plugin": ["magnetophoretic = octoprint_magnetophoretic",
                             "magnetophoretic_prusaslicer = octoprint_magnetophoretic.slicers.prusa_plugin"],
        "console_scripts": ["magnetophoretic = octoprint_magnetophoretic.cli:main"],
    },
)
