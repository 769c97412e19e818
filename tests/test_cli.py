"""The magnetophoretic command as a user runs it."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE = os.path.join(ROOT, "samples", "panel40")


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "octoprint_magnetophoretic.cli"] + list(args), cwd=cwd or ROOT,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=300)


def test_inject_the_bundled_sample(tmp_path):
    out, rep = tmp_path / "o.gcode", tmp_path / "r.json"
    settings = tmp_path / "s.yaml"
    settings.write_text("syringe:\n  purge_ul: 50\n")
    p = run("inject", os.path.join(SAMPLE, "panel.gcode"), "--design", os.path.join(SAMPLE, "panel.design.json"),
            "-o", str(out), "--report", str(rep), "--settings", str(settings), "-q")
    assert p.returncode == 0, p.stderr
    assert "49 of 49 cells injected" in p.stdout
    report = json.loads(rep.read_text())
    assert report["totals"]["cells_injected"] == 49
    assert report["totals"]["mixture_g"]["iron_powder"] > 0
    assert {"id", "x", "y", "z", "layer", "volume_ul"} <= set(report["cells"][0])
    assert out.read_text().count(";MAGNETOPHORETIC INJECT") == 49


@pytest.mark.parametrize("args,message", [
    (["nope.gcode"], "no such G-code file"),
    ([os.path.join(SAMPLE, "panel.design.json")], "not G-code"),
])
def test_errors_are_one_line_and_leave_no_output(tmp_path, args, message):
    out = tmp_path / "o.gcode"
    p = run("inject", *args, "--design", os.path.join(SAMPLE, "panel.design.json"), "-o", str(out), "-q")
    assert p.returncode == 2
    assert message in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert not out.exists()
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".part")]


def test_bad_settings_file(tmp_path):
    s = tmp_path / "s.yaml"
    s.write_text("injector:\n  needle_gauge: 40\n")
    p = run("inject", os.path.join(SAMPLE, "panel.gcode"), "--design", os.path.join(SAMPLE, "panel.design.json"),
            "-o", str(tmp_path / "o.gcode"), "--settings", str(s), "-q")
    assert p.returncode == 2 and "injector.needle_gauge" in p.stderr


def test_panel_command_writes_a_bundle(tmp_path):
    p = run("panel", "-o", str(tmp_path), "--shape", "hexagon", "--size", "5")
    assert p.returncode == 0, p.stderr
    names = sorted(os.listdir(tmp_path))
    assert names == ["panel.body.stl", "panel.cells.3mf", "panel.design.json"]
    p = run("panel", "-o", str(tmp_path / "x"), "--size", "8")
    assert p.returncode == 2 and "wider than 6.5 mm" in p.stderr


def test_settings_command_lists_every_key():
    from octoprint_magnetophoretic.engine.settings import TABLE

    p = run("settings")
    assert p.returncode == 0
    for spec in TABLE:
        assert "\n%s: " % spec.key in "\n" + p.stdout


def test_design_command_writes_a_bundle_from_a_model(tmp_path):
    import trimesh

    model = tmp_path / "tube.stl"
    trimesh.creation.cylinder(radius=10.0, height=14.0, sections=48).export(str(model))
    p = run("design", str(model), "-o", str(tmp_path / "out"), "--shape", "circle", "--cell-size", "4",
            "--depth", "3")
    assert p.returncode == 0, p.stderr
    assert "cells" in p.stdout and "shell" in p.stderr  # progress of the long steps on stderr
    names = sorted(os.listdir(tmp_path / "out"))
    assert names == ["tube.body.stl", "tube.cells.3mf", "tube.design.json"]
    design = json.loads((tmp_path / "out" / "tube.design.json").read_text())
    assert design["counts"]["cells"] > 20 and design["dump"] is not None
    # the eraser's reach from inside, per cell in the bundle and as a share on the command line
    erase = design["parameters"]["erase"]
    assert len(erase["cells"]) == design["counts"]["cells"]
    assert "erasable from inside: %d of %d cells" % (erase["erasable"], design["counts"]["cells"]) in p.stdout
    flexible = run("design", str(model), "-o", str(tmp_path / "flex"), "--shape", "circle", "--cell-size", "4",
                   "--depth", "3", "--stick", "flexible:200")
    bent = json.loads((tmp_path / "flex" / "tube.design.json").read_text())["parameters"]
    assert bent["stick"] == "flexible" and bent["stick_length"] == 200.0
    assert bent["erase"]["erasable"] >= erase["erasable"]
    off = run("design", str(model), "-o", str(tmp_path / "off"), "--shape", "circle", "--cell-size", "4",
              "--depth", "3", "--eraser", "0", "--access-at", "0", "-10", "7")
    assert off.returncode == 0 and "erasable" not in off.stdout
    # the opening where --access-at asked: in the tube's side facing -y, pointing in
    opening = json.loads((tmp_path / "off" / "tube.design.json").read_text())["parameters"]["opening"]
    assert opening["axis"][1] > 0.99
    p = run("design", str(tmp_path / "missing.stl"), "-o", str(tmp_path / "x"))
    assert p.returncode == 2 and "cannot read" in p.stderr


def test_output_is_an_ordinary_file(tmp_path):
    out = tmp_path / "o.gcode"
    p = run("inject", os.path.join(SAMPLE, "panel.gcode"), "--design", os.path.join(SAMPLE, "panel.design.json"),
            "-o", str(out), "-q")
    assert p.returncode == 0
    umask = os.umask(0)
    os.umask(umask)
    assert (out.stat().st_mode & 0o777) == (0o666 & ~umask)


def test_design_fine_region_needs_a_size(tmp_path):
    import trimesh

    model = tmp_path / "b.stl"
    trimesh.creation.box([20, 20, 20]).export(str(model))
    p = run("design", str(model), "-o", str(tmp_path / "o"), "--fine-box", "-10", "-10", "0", "10", "10", "10")
    assert p.returncode == 2 and "--fine-size" in p.stderr
