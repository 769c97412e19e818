"""What pip (and OctoPrint's Plugin Manager, which uses pip) installs from an archive of the repo."""

import os
import re
import shutil
import subprocess
import sys
import zipfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_wheel_holds_the_plugin_and_its_assets(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w",
                    str(tmp_path), ROOT], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wheel = [f for f in os.listdir(tmp_path) if f.endswith(".whl")][0]
    with zipfile.ZipFile(tmp_path / wheel) as z:
        names = set(z.namelist())
        entry = next(n for n in names if n.endswith("entry_points.txt"))
        entry_points = z.read(entry).decode()
    for path in ("octoprint_magnetophoretic/plugin.py", "octoprint_magnetophoretic/engine/scan.py",
                 "geometry/design.py", "octoprint_magnetophoretic/templates/magnetophoretic_settings.jinja2",
                 "octoprint_magnetophoretic/static/js/magnetophoretic.js",
                 "octoprint_magnetophoretic/translations/de/LC_MESSAGES/messages.mo"):
        assert path in names, path
    assert "magnetophoretic = octoprint_magnetophoretic" in entry_points
    # PrusaSlicer's SlicerPlugin is a second plugin (OctoPrint takes one slicer per plugin)
    assert "magnetophoretic_prusaslicer = octoprint_magnetophoretic.slicers.prusa_plugin" in entry_points
    assert "magnetophoretic = octoprint_magnetophoretic.cli:main" in entry_points


def test_engine_imports_without_octoprint():
    code = ("import sys; sys.modules['octoprint'] = None; sys.modules['flask'] = None; "
            "import octoprint_magnetophoretic.engine, octoprint_magnetophoretic.cli, geometry.design; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.stdout.strip() == "ok", out.stderr


def test_code_needs_no_newer_python_than_claimed():
    """vermin reads every module and names anything newer than setup.py's python_requires allows
    (OctoPi 1.0 ships Python 3.9; only the newest Python may run here)."""
    with open(os.path.join(ROOT, "setup.py"), encoding="utf-8") as f:
        claimed = re.search(r'python_requires=">=(\d+\.\d+)', f.read()).group(1)
    vermin = shutil.which("vermin", path=os.path.dirname(sys.executable)) or shutil.which("vermin")
    if vermin is None:
        if os.environ.get("CI"):
            pytest.fail("vermin is missing (the test extra installs it)")
        pytest.skip("vermin is not installed")
    out = subprocess.run([vermin, "-q", "--no-tips", "--violations", "--eval-annotations", "-t=%s-" % claimed,
                          "geometry", "octoprint_magnetophoretic", "tests", "bench", "examples", "tools", "setup.py"],
                         cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0 and not out.stdout.strip(), out.stdout + out.stderr
