"""The printer draws a picture: planned by the engine (engine/draw.py), replayed by an independent
simulator (tests/draw_sim.py) against the part's mesh where its G-code put it."""

import json
import os

import numpy as np
import pytest

from conftest import ROOT
from draw_sim import replay
from geometry import picture
from geometry.bundle import load_design
from octoprint_magnetophoretic.engine.draw import DrawError, plan_drawing, registration_offset, render_drawing
from octoprint_magnetophoretic.engine.settings import Settings

SAMPLE = os.path.join(ROOT, "samples", "panel40")


def _draw(design, gcode, darkness, settings, **fit):
    offset = registration_offset(gcode, design, settings)
    drawing = plan_drawing(design, offset, darkness, settings, **fit)
    lines, seconds = render_drawing(drawing, settings, design_name=design.name)
    tri = design.body_triangles().reshape(-1, 3, 3) + offset
    cells = [dict(c, centre=list(np.asarray(c["centre"]) + offset)) for c in design.cells]
    # the print's end G-code left the nozzle 10 mm over the part at the back left (Cura's Creality end)
    result = replay(lines, tri, cells, settings, settings.volume, start=(0.0, 220.0, drawing.top + 10.0))
    return drawing, lines, seconds, result


def _assert_drawn(drawing, result, settings):
    dark = {p.id for p in drawing.pixels if p.on and p.reachable}
    assert result.darkened == dark, (sorted(result.darkened - dark), sorted(dark - result.darkened))
    for cid in dark:
        assert result.held.get(cid, 0.0) >= settings["magnet.dwell_ms"] / 1000.0 - 1e-9, cid
    assert result.min_gap >= settings["magnet.working_distance"] - 0.05


def test_a_checkerboard_on_the_panel_is_exact():
    """The 40 mm panel's 7 x 7 cells from a 7 x 7 checkerboard: every cell right, dark top left."""
    design = load_design(os.path.join(SAMPLE, "panel.design.json"))
    s = Settings()
    drawing, lines, seconds, result = _draw(design, os.path.join(SAMPLE, "panel.gcode"),
                                            picture.builtin_picture("checkerboard", n=7), s)
    xs = sorted({round(p.surface[0], 3) for p in drawing.pixels})
    ys = sorted({round(p.surface[1], 3) for p in drawing.pixels}, reverse=True)
    assert len(xs) == len(ys) == 7
    expected = {p.id for p in drawing.pixels
                if (xs.index(round(p.surface[0], 3)) + ys.index(round(p.surface[1], 3))) % 2 == 0}
    assert {p.id for p in drawing.pixels if p.on} == expected and len(expected) == 25
    _assert_drawn(drawing, result, s)
    assert lines[1:4] == ["M104 S0", "M140 S0", "M109 R50 ; wait until the hotend has cooled"]
    # the path the editor shows passes the face through each dark cell's holding point, and the
    # report gives each cell's state
    for p in drawing.pixels:
        if p.on:
            held = p.surface + np.array([0.0, 0.0, p.standoff])
            assert np.min(np.linalg.norm(drawing.path - held, axis=1)) < 1e-6, p.id
    from octoprint_magnetophoretic.engine.draw import drawing_report

    report = drawing_report(drawing, seconds)
    assert sorted(state for _, state, _ in report["pixels"]) == ["dark"] * 25 + ["light"] * 24
    assert np.allclose(np.array(report["path"]) + drawing.offset, drawing.path, atol=1e-3)
    assert 0 < seconds < 120


def test_the_editors_thumbnails_agree_with_the_cells():
    """The picture thumbnail beside the cells (the picture where it lies over them, as fit) is
    dark where a cell turns dark and light where one stays light, also turned and moved."""
    import base64

    from octoprint_magnetophoretic.engine.draw import preview_file

    design = load_design(os.path.join(SAMPLE, "panel.design.json"))
    board = picture.builtin_picture("checkerboard", n=7)
    for fit in ({}, {"rotate": 90.0}, {"shift": (4.0, 0.0), "scale": 0.8}):
        report = preview_file(design, board, Settings(), os.path.join(SAMPLE, "panel.gcode"), **fit)
        pic = report["picture"]
        image = np.frombuffer(base64.b64decode(pic["data"]), dtype=np.uint8).reshape(pic["height"], pic["width"])
        assert max(image.shape) == 96 and len(report["uv"]) == len(report["pixels"]) == 49
        u0, v0, u1, v1 = report["box"]
        for (cid, state, _), (u, v) in zip(report["pixels"], report["uv"]):
            col = int((u - u0) / (u1 - u0) * pic["width"])
            row = int((v1 - v) / (v1 - v0) * pic["height"])
            value = image[min(row, pic["height"] - 1), min(col, pic["width"] - 1)]
            assert (value >= 128) == (state == "dark"), (fit, cid, state, value)


def test_the_inverse_picture_and_a_letter():
    design = load_design(os.path.join(SAMPLE, "panel.design.json"))
    s = Settings()
    gcode = os.path.join(SAMPLE, "panel.gcode")
    inverse, _, _, result = _draw(design, gcode, 1.0 - picture.builtin_picture("checkerboard", n=7), s)
    assert sum(p.on for p in inverse.pixels) == 24
    _assert_drawn(inverse, result, s)
    letter, _, _, result = _draw(design, gcode, picture.builtin_picture("letter"), s)
    dark = sum(p.on for p in letter.pixels)
    assert 10 <= dark <= 30
    _assert_drawn(letter, result, s)


def test_a_gradient_dithers_to_its_mean_darkness(panel_factory):
    design_path = panel_factory(name="fine", width=60.0, height=60.0, shape="square", size=3.0, gap=1.0, depth=2.0,
                                screen=0.6)
    design = load_design(design_path)
    from octoprint_magnetophoretic.engine.draw import plan_drawing as plan

    offset = np.array([80.0, 80.0, 0.0])
    gradient = picture.builtin_picture("gradient")
    drawing = plan(design, offset, gradient, Settings(), dither=True)
    on = np.array([p.on for p in drawing.pixels])
    u = np.array([p.surface[0] for p in drawing.pixels])
    assert abs(on.mean() - 0.5) < 0.08
    # darker to the right: each third of the panel darker than the one before
    thirds = np.array_split(np.argsort(u), 3)
    share = [on[t].mean() for t in thirds]
    assert share[0] < share[1] < share[2], share
    plain = plan(design, offset, gradient, Settings())
    assert abs(np.mean([p.on for p in plain.pixels]) - 0.5) < 0.1


def test_cells_the_magnet_cannot_reach_are_named():
    design = load_design(os.path.join(SAMPLE, "panel.design.json"))
    # a magnet facing +x sees no upward face of a flat panel
    s = Settings({"magnet.direction": "x+"})
    with pytest.raises(DrawError, match="reaches none of the 49 cells"):
        plan_drawing(design, np.array([110.0, 110.0, 0.0]), picture.builtin_picture("checkerboard"), s)
    # a magnet mounted so far to the side that the nozzle leaves the bed for the far cells
    s = Settings({"magnet.offset_x": -120.0})
    d = plan_drawing(design, np.array([110.0, 110.0, 0.0]), picture.builtin_picture("checkerboard"), s)
    out = [p for p in d.pixels if not p.reachable]
    assert out and all("volume" in p.why for p in out) and len(out) < 49


def test_the_cli_draws_a_test_picture(tmp_path):
    import subprocess
    import sys

    out, report = str(tmp_path / "draw.gcode"), str(tmp_path / "draw.json")
    p = subprocess.run([sys.executable, "-m", "octoprint_magnetophoretic.cli", "draw",
                        os.path.join(SAMPLE, "panel.design.json"), "--test-picture", "checkerboard",
                        "--gcode", os.path.join(SAMPLE, "panel.gcode"), "-o", out, "--report", report],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert "25 of 49 cells dark" in p.stdout
    r = json.load(open(report))
    assert r["drawn"] == 25 and r["reachable"] == 49
    # --append: the print, unchanged, then the drawing
    both = str(tmp_path / "print-and-draw.gcode")
    p = subprocess.run([sys.executable, "-m", "octoprint_magnetophoretic.cli", "draw",
                        os.path.join(SAMPLE, "panel.design.json"), "--test-picture", "checkerboard",
                        "--gcode", os.path.join(SAMPLE, "panel.gcode"), "-o", both, "--append"],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    printed = open(os.path.join(SAMPLE, "panel.gcode"), "rb").read()
    joined = open(both, "rb").read()
    assert joined.startswith(printed) and joined[len(printed):] == open(out, "rb").read()
    # a line of text
    p = subprocess.run([sys.executable, "-m", "octoprint_magnetophoretic.cli", "draw",
                        os.path.join(SAMPLE, "panel.design.json"), "--text", "HI",
                        "--gcode", os.path.join(SAMPLE, "panel.gcode"), "-o", out],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert 5 <= int(p.stdout.split(" of 49 cells dark")[0]) <= 30, p.stdout  # "HI": its strokes (font-dependent)
    # not a picture, a bad number: one clear line each, no output
    bad = tmp_path / "not.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)
    for extra in (["--image", str(bad)], ["--test-picture", "gradient", "--threshold", "nan"],
                  ["--text", "\x07bell"]):
        out2 = str(tmp_path / "no.gcode")
        p = subprocess.run([sys.executable, "-m", "octoprint_magnetophoretic.cli", "draw",
                            os.path.join(SAMPLE, "panel.design.json"), "--gcode", os.path.join(SAMPLE, "panel.gcode"),
                            "-o", out2] + extra, capture_output=True, text=True, cwd=ROOT)
        assert p.returncode != 0 and not os.path.exists(out2)
        assert len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_pictures_are_read_as_darkness(tmp_path):
    from PIL import Image

    img = Image.new("RGBA", (4, 2), (255, 255, 255, 255))
    img.putpixel((0, 0), (0, 0, 0, 255))
    img.putpixel((1, 0), (0, 0, 0, 0))  # transparent: white
    img.save(tmp_path / "p.png")
    dark = picture.load_image(str(tmp_path / "p.png"))
    assert dark.shape == (2, 4) and dark[0, 0] == 1.0 and dark[0, 1] == 0.0 and dark[1, 3] == 0.0
    with pytest.raises(picture.PictureError, match="at most"):
        picture.load_image(str(tmp_path / "p.png"), max_pixels=4)
    Image.new("L", (3000, 30), 0).save(tmp_path / "wide.png")
    assert picture.load_image(str(tmp_path / "wide.png")).shape == (10, 1024)
    (tmp_path / "x.png").write_text("<svg onload=alert(1)>")
    with pytest.raises(picture.PictureError, match="cannot read the picture"):
        picture.load_image(str(tmp_path / "x.png"))


def test_a_klipper_drawing_runs_on_klipper(klippy, tmp_path):
    design = load_design(os.path.join(SAMPLE, "panel.design.json"))
    s = Settings({"firmware.flavor": "klipper"})
    drawing, lines, _, result = _draw(design, os.path.join(SAMPLE, "panel.gcode"),
                                      picture.builtin_picture("checkerboard"), s)
    assert "TEMPERATURE_WAIT SENSOR=extruder MAXIMUM=50" in lines
    _assert_drawn(drawing, result, s)
    path = tmp_path / "k.gcode"
    # after a print the axes are homed: the file alone starts with G28 for klippy's batch mode
    path.write_text("G28\nG1 Z20 F600\n" + "\n".join(lines) + "\n")
    assert klippy.problems(str(path)) == {}


def test_a_side_magnet_draws_the_cups_front(curaengine, showcase, tmp_path):
    """The espresso cup from the showcase, its front facing -Y, drawn by a magnet facing +Y on a
    60 mm arm below the nozzle: the cells that face it and that the dump tray does not hide."""
    design = load_design(showcase("cup"))
    gcode = curaengine.slice_models([os.path.join(design.folder, design.body_file)], str(tmp_path / "cup.gcode"))
    s = Settings({"magnet.direction": "y+", "magnet.offset_x": 0.0, "magnet.offset_y": 0.0, "magnet.offset_z": -60.0})
    drawing, lines, seconds, result = _draw(design, gcode, picture.builtin_picture("checkerboard", n=8), s)
    summary = drawing.summary()
    assert summary["facing"] == 80 and 20 <= summary["reachable"] <= 80, summary
    whys = {p.why for p in drawing.pixels if not p.reachable}
    assert "faces away" in whys and "the print is in the magnet's way" in whys  # the tray stands in front
    _assert_drawn(drawing, result, s)


@pytest.mark.parametrize("flavor", ["marlin", "klipper"])
def test_a_processed_print_is_found_where_its_slice_is(tmp_path, flavor):
    """What is printed is the processed file: its injection blocks (syringe moves to the dump area
    and the cells) are not the body's walls, so the drawing registers it as its slice."""
    from octoprint_magnetophoretic.engine.rewrite import inject_file

    design = load_design(os.path.join(SAMPLE, "panel.design.json"))
    s = Settings({"firmware.flavor": flavor})
    processed = str(tmp_path / "panel.mag.gcode")
    inject_file(os.path.join(SAMPLE, "panel.gcode"), design, s, processed)
    assert ";MAGNETOPHORETIC BEGIN layer" in open(processed).read()
    sliced = registration_offset(os.path.join(SAMPLE, "panel.gcode"), design, s)
    assert np.allclose(registration_offset(processed, design, s), sliced, atol=1e-6)


def test_a_line_of_text_is_a_picture(tmp_path):
    """Text set in Pillow's own font (scalable on Pillow 10.1+, its bitmap font scaled up before):
    dark strokes on white, wider than tall; control characters and long texts refused."""
    dark = picture.text_picture("HI 42")
    assert dark.shape[0] >= 96 and dark.shape[1] > 2 * dark.shape[0]
    assert 0.05 < dark.mean() < 0.6 and dark.max() == 1.0 and dark[0].max() == 0.0  # a white margin
    assert np.array_equal(picture.text_picture("HI   42\n"), dark)  # white space runs are one space
    for bad, word in (("\x1b[31mred", "control character"), ("x" * 41, "at most 40"), ("  ", "no text"),
                      (b"HI", "string")):
        with pytest.raises(picture.PictureError, match=word):
            picture.text_picture(bad)
    with pytest.raises(picture.PictureError, match="one picture"):
        picture.darkness_of(text="A", test_picture="letter")
    # a "T" on the 7 x 7 panel: its bar and stem dark, the rest light
    design = load_design(os.path.join(SAMPLE, "panel.design.json"))
    drawing = plan_drawing(design, np.array([110.0, 110.0, 0.0]), picture.text_picture("T"), Settings())
    on = {p.id for p in drawing.pixels if p.on}
    assert 5 <= len(on) <= 25, len(on)
