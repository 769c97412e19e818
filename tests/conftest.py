import json
import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import cura  # noqa: E402
import prusa  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODELS = os.path.join(os.path.dirname(ROOT), "shared", "models")
ARTIFACTS = os.path.join(ROOT, "artifacts")


def pytest_report_header(config):
    """The Python and the resolved versions of the main dependencies, at the top of every run."""
    sys.path.insert(0, os.path.join(ROOT, "tools"))
    from versions import report

    return [report()]


@pytest.fixture(scope="session")
def curaengine():
    """The real CuraEngine; in CI its absence is a failure, elsewhere a skip."""
    if not cura.available():
        if os.environ.get("CI"):
            pytest.fail("CuraEngine or Cura's definitions are missing (./dev setup installs them)")
        pytest.skip("CuraEngine is not installed (./dev setup installs it)")
    return cura


@pytest.fixture(scope="session")
def prusaslicer():
    """The real PrusaSlicer; in CI its absence is a failure, elsewhere a skip."""
    if not prusa.available():
        if os.environ.get("CI"):
            pytest.fail("PrusaSlicer is missing (./dev setup installs it)")
        pytest.skip("PrusaSlicer is not installed (./dev setup installs it)")
    return prusa


@pytest.fixture(scope="session")
def bunny(tmp_path_factory):
    """The bundled Stanford bunny designed with the defaults (60 mm, Y up, 4 mm hexagons)."""
    import gzip
    import shutil

    from geometry import job

    folder = tmp_path_factory.mktemp("bunny")
    model = str(folder / "stanford-bunny.obj")
    with gzip.open(os.path.join(ROOT, "samples", "stanford-bunny.obj.gz"), "rb") as src, open(model, "wb") as dst:
        shutil.copyfileobj(src, dst)
    params = job.check({"model_size": 60, "up": "y"})
    mesh, repairs = job.load(model, params)
    return job.run(mesh, params, str(folder / "design"), "stanford-bunny", repairs=repairs)[0]


@pytest.fixture(scope="session")
def klippy():
    """The real Klipper host (klippy-check); in CI its absence is a failure, elsewhere a skip."""
    import klipper

    if not klipper.available():
        if os.environ.get("CI"):
            pytest.fail("klippy-check, gcc or make is missing (%s)" % klipper.CHECK)
        pytest.skip("klippy-check is not available")
    return klipper


@pytest.fixture(scope="session")
def panel_factory(tmp_path_factory):
    """Build (and cache) panel designs: panel_factory(**params) -> design json path."""
    from geometry.bundle import write_design
    from geometry.panel import make_panel

    cache = {}

    def build(name="panel", **params):
        key = (name, json.dumps(params, sort_keys=True))
        if key not in cache:
            folder = tmp_path_factory.mktemp("design")
            body, cells, info = make_panel(**params)
            cache[key] = write_design(str(folder), name, body, cells, parameters=info["parameters"],
                                      dump=info["dump"], model_bounds=info["model_bounds"])
        return cache[key]

    return build


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """A real `octoprint serve` with the plugin and the Virtual Printer, one per test module."""
    from octoserver import Server

    srv = Server(tmp_path_factory.mktemp("octoprint"))
    srv.start()
    yield srv
    srv.stop()


@pytest.fixture(scope="session")
def browser():
    """Headless Debian Chromium (Playwright); in CI its absence is a failure, elsewhere a skip."""
    from browser import CHROMIUM, FLAGS

    if not CHROMIUM:
        if os.environ.get("CI"):
            pytest.fail("chromium is missing (./dev setup installs it)")
        pytest.skip("chromium is not installed")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)
        yield b
        b.close()
