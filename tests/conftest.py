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


#: Tiers (pytest.ini registers the markers): a test's tier follows from what it uses, so a new test
#: that takes the server, the browser or klippy is in the right tier without a mark of its own.
TIER_FIXTURES = {"server": "server", "browser": "browser", "klippy": "klipper"}
#: Fixtures whose tests are slow whatever else they do (a real design of a curved model).
SLOW_FIXTURES = {"bunny", "showcase"}


def pytest_collection_modifyitems(config, items):
    """Mark each test with its tiers (server, browser, klipper; slow for any of them, or for the
    big designs); tests sharing a module's server stay on one pytest-xdist worker (loadgroup)."""
    for item in items:
        names = set(getattr(item, "fixturenames", ()))
        tiers = {mark for fixture, mark in TIER_FIXTURES.items() if fixture in names}
        tiers |= {m.name for m in item.iter_markers() if m.name in TIER_FIXTURES.values()}
        for mark in sorted(tiers):
            item.add_marker(getattr(pytest.mark, mark))
        if tiers or names & SLOW_FIXTURES:
            item.add_marker(pytest.mark.slow)
        if "server" in names:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))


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
    """The bundled Stanford bunny designed with the defaults (60 mm, Y up, 4 mm hexagons), once per run."""

    def build(folder):
        import gzip
        import shutil

        from geometry import job

        model = str(folder / "stanford-bunny.obj")
        with gzip.open(os.path.join(ROOT, "samples", "stanford-bunny.obj.gz"), "rb") as src, open(model, "wb") as dst:
            shutil.copyfileobj(src, dst)
        params = job.check_parameters({"model_size": 60, "up": "y"})
        mesh, repairs = job.load(model, params)
        return job.run(mesh, params, str(folder / "design"), "stanford-bunny", repairs=repairs)[0]

    return shared_build(tmp_path_factory, "bunny", build)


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
    """Build (and cache) panel designs: panel_factory(**params) -> design json path. The cache is
    keyed by the normalised parameters (make_panel's defaults filled in, numbers as floats), so
    panel_factory(size=4) and panel_factory(shape="square", size=4.0) are one build."""
    import inspect

    from geometry.bundle import write_design
    from geometry.panel import make_panel

    defaults = {k: p.default for k, p in inspect.signature(make_panel).parameters.items()}
    cache = {}

    def build(name="panel", **params):
        unknown = set(params) - set(defaults)
        if unknown:
            raise TypeError("make_panel has no parameter %s" % ", ".join(sorted(unknown)))
        full = dict(defaults, **params)
        full = {k: float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and k != "needle_gauge" else v
                for k, v in full.items()}
        key = (name, json.dumps(full, sort_keys=True))
        if key not in cache:
            folder = tmp_path_factory.mktemp("design")
            body, cells, info = make_panel(**full)
            cache[key] = write_design(str(folder), name, body, cells, parameters=info["parameters"],
                                      dump=info["dump"], model_bounds=info["model_bounds"])
        return cache[key]

    return build


def shared_build(tmp_path_factory, key, build):
    """`build(folder) -> result` (JSON-able) run once per test run, whichever pytest-xdist worker
    asks first; the others wait for it and get the same result (files in the shared folder)."""
    import fcntl

    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the run's folder, shared by the workers
    folder = root / ("shared-" + key)
    done = root / ("shared-" + key + ".json")
    with open(str(root / ("shared-" + key + ".lock")), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            folder.mkdir(exist_ok=True)
            result = build(folder)
            done.write_text(json.dumps(result))
    return json.loads(done.read_text())


@pytest.fixture(scope="session")
def showcase(tmp_path_factory):
    """The paper's showcase designs (examples/showcase.py), each built once per run on first use:
    showcase(name) -> design json path."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("showcase", os.path.join(ROOT, "examples", "showcase.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    built = {}

    def get(name):
        if name not in built:
            built[name] = shared_build(tmp_path_factory, "showcase-" + name,
                                       lambda folder: module.build(name, str(folder))[0])
        return built[name]

    get.names = list(module.SHOWCASE)
    get.module = module
    return get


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
