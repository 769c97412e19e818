"""The plugin's two slicers without OctoPrint: the command lines `slicer` (CuraEngine) and
`prusaslicer` build, run for real, and what the engine makes of their output."""

import math
import os
import re

import pytest

from verify import body_path, process
from octoprint_magnetophoretic.slicers import cura as slicer
from octoprint_magnetophoretic.slicers import prusaslicer

ENDER = {"volume": {"width": 235, "depth": 235, "height": 250, "origin": "lowerleft"},
         "extruder": {"nozzleDiameter": 0.4}}


@pytest.fixture(scope="module")
def panel(panel_factory):
    return panel_factory(name="slicers", width=30.0, height=30.0, shape="square", size=5.0, gap=1.2, depth=2.0,
                         screen=0.6)


def _body(design_path):
    from geometry.bundle import load_design

    return load_design(design_path), body_path(design_path)


# -- Cura's start/end G-code tokens

def test_every_cura_printer_gets_its_start_and_end_gcode_filled_in(curaengine):
    """CuraEngine's command line leaves {machine_depth}-style tokens as they are; the plugin fills in
    what Cura's front end would, so no command of any printer definition keeps one."""
    defs = curaengine.definitions()
    machines = sorted(f[:-len(".def.json")] for f in os.listdir(os.path.join(defs, "definitions")))
    tokens = 0
    for machine in machines:
        values = slicer.machine_settings(defs, machine)
        for key in ("machine_start_gcode", "machine_end_gcode"):
            text = str(values.get(key, ""))
            tokens += len(re.findall(r"\{[a-z_]", text))
            out = slicer.expand(text, values)
            for line in out.split("\n"):
                assert "{" not in line.partition(";")[0], (machine, key, line)
    assert len(machines) > 100 and tokens > 300  # the tokens were there to fill in


def test_cura_tokens_take_the_values_the_slice_uses():
    values = {"material_print_temperature": 205.0, "material_bed_temperature": 60, "machine_depth": 220,
              "speed_travel": 150.0}
    out = slicer.expand("M190 S{print_bed_temperature}\nM109 S{material_print_temperature, 0}\n"
                        "G1 X0 Y{machine_depth} F{travel_speed} ; {print_time} {unknown}", values)
    assert out.split("\n") == ["M190 S60", "M109 S205", "G1 X0 Y220 F150 ; {print_time} {unknown}"]
    with pytest.raises(ValueError, match=r"\{machine_nozzle_size\}"):
        slicer.expand("G1 E{machine_nozzle_size}", values)


def test_the_cura_slicer_writes_no_template_token(curaengine, panel, tmp_path):
    d, body = _body(panel)
    out = str(tmp_path / "cura.gcode")
    cmd = slicer.command(slicer.find_engine(), curaengine.definitions(), {}, body, out)
    seen = []
    code, log = slicer.run(cmd, curaengine.definitions(), on_progress=seen.append)
    assert code == 0, log
    # the slice's progress is CuraEngine's share of the whole, rising to 1 (each of its stages
    # counts to its own total: read alone, the quick first stages would say 100 % at once)
    assert seen and seen == sorted(seen) and seen[-1] == 1.0, seen[:20]
    assert sum(1 for f in seen if f < 0.5) > 1 and seen[0] < 0.2, seen[:20]
    text = open(out).read()
    assert "G1 X0 Y220 ;Present print" in text  # the Ender 3 Pro's machine_depth
    assert not re.search(r"^[^;\n]*\{", text, re.M)


@pytest.mark.usefixtures("prusaslicer")
def test_a_slicer_child_is_stopped_at_its_deadline_and_held_to_its_memory(curaengine, panel, tmp_path):
    """Like the engine's children: a slice over slicer.timeout is killed and says so; one over
    slicer.memory_mb fails instead of taking the printer's host down."""
    d, body = _body(panel)
    out = str(tmp_path / "late.gcode")
    cmd = slicer.command(slicer.find_engine(), curaengine.definitions(), {"layer_height": 0.04}, body, out)
    code, log = slicer.run(cmd, curaengine.definitions(), timeout=0.02)
    assert code != 0 and log.splitlines()[-1] == "it took longer than 0.02 s (setting slicer.timeout)"
    code, log = slicer.run(cmd, curaengine.definitions(), memory=48 << 20)
    assert code != 0
    exe = prusaslicer.find_executable()
    ini = str(tmp_path / "p.ini")
    prusaslicer.write_ini(prusaslicer.config({}, ENDER, prusaslicer.version(exe)), ini)
    code, log = prusaslicer.run(prusaslicer.command(exe, ini, body, out, (117.5, 117.5)), timeout=0.05)
    assert code != 0 and log.splitlines()[-1].startswith("it took longer than")
    code, log = prusaslicer.run(prusaslicer.command(exe, ini, body, out, (117.5, 117.5)), memory=48 << 20)
    assert code != 0


# -- PrusaSlicer's settings

def test_prusaslicer_settings_are_the_papers_and_the_printer_profiles():
    values = prusaslicer.config({}, ENDER, (2, 5))
    assert values["infill_speed"] == pytest.approx(50 * 0.55)
    assert values["perimeter_speed"] == values["external_perimeter_speed"] == values["bridge_speed"] == \
        pytest.approx(50 * 0.55 / 2)
    assert values["support_material_buildplate_only"] == 1 and values["gcode_label_objects"] == 1
    assert values["complete_objects"] == 0 and values["binary_gcode"] == 0
    assert values["bed_shape"] == "0x0,235x0,235x235,0x235" and values["max_print_height"] == 250
    assert "Y235 " in values["end_gcode"]
    assert prusaslicer.config({}, ENDER, (2, 7))["gcode_label_objects"] == "octoprint"
    shape, center, _, _ = prusaslicer.bed({"volume": {"width": 300, "depth": 200, "height": 300, "origin": "center"}})
    assert shape.startswith("-150x-100,") and center == (0.0, 0.0)
    round_bed, center, _, _ = prusaslicer.bed({"volume": {"width": 200, "depth": 200, "formFactor": "circular",
                                                          "origin": "center"}})
    radii = [math.hypot(*map(float, p.split("x"))) for p in round_bed.split(",")]
    assert len(radii) == 48 and max(abs(r - 100) for r in radii) < 0.01
    # a broken printer profile: OctoPrint's default cube
    assert prusaslicer.bed({"volume": {"width": "nan", "depth": None}})[0] == "0x0,200x0,200x200,0x200"


@pytest.mark.parametrize("profile, message", [
    ({"extra": {"complete_objects": 1}}, "complete_objects is set by the plugin"),
    ({"extra": {"gcode_label_objects": 0}}, "gcode_label_objects is set by the plugin"),
    ({"extra": {"post_process": "/bin/sh -c id"}}, "post_process is set by the plugin"),
    ({"extra": {"gcode_flavor": "klipper"}}, "gcode_flavor must be one of"),
    ({"gcode_flavor": "reprapfirmware"}, "gcode_flavor must be one of"),
    ({"extra": {"Bad Key": 1}}, "not a PrusaSlicer setting name"),
    ({"extra": {"fill_angle": float("inf")}}, "fill_angle must be a finite number"),
    ({"extra": {"fill_angle": [1, 2]}}, "fill_angle must be a number, true/false or a text"),
    ({"layer_height": 0.0005}, "layer_height = 0.0005 mm is out of range"),
    ({"layer_height": float("nan")}, "layer_height must be a finite number"),
    ({"speed_factor": "fast"}, "speed_factor must be a number"),
    ({"layer_height": 5}, "layer_height = 5 mm is out of range"),
    ({"extra": [1]}, "extra must be a mapping"),
])
def test_prusaslicer_profiles_that_cannot_be_used_are_refused(profile, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        prusaslicer.config(profile, ENDER, (2, 5))


@pytest.mark.parametrize("profile, message", [
    ({"speed_factor": "nan"}, "speed_factor must be a finite number"),
    ({"speed_factor": -5}, "speed_factor = -5  is out of range"),
    ({"layer_height": 0.0005}, "layer_height = 0.0005 mm is out of range"),
    ({"infill_sparse_density": 250}, "infill_sparse_density = 250 % is out of range"),
    ({"adhesion_type": "glue"}, "adhesion_type must be one of skirt, brim, raft, none"),
    ({"support_enable": "maybe"}, "support_enable must be true or false"),
    ({"machine": "../../etc/passwd"}, "is not a definition name"),
    ({"extra": {"speed_print": float("nan")}}, "speed_print must be a finite number"),
    ({"extra": {"speed_print": "inf"}}, "speed_print must be a finite number"),
    ({"extra": {"machine_gcode_flavor": "RepRap (RepRap)"}}, "machine_gcode_flavor is set by the plugin"),
    ({"extra": {"Bad Key": 1}}, "not a Cura setting name"),
    ({"extra": {"material_print_temperature": {"a": 1}}}, "must be a number, true/false or a text"),
    ({"extra": [1]}, "extra must be a mapping"),
])
def test_cura_profiles_that_cannot_be_used_are_refused(curaengine, profile, message):
    """Every value of a CuraEngine profile through its row (the extra settings: finite, plain):
    CuraEngine crashed on a NaN speed and sliced 3 901 layers of 0.0005 mm for minutes."""
    with pytest.raises(ValueError, match=re.escape(message)):
        slicer.command("CuraEngine", curaengine.definitions(), profile, "m.stl", "m.gcode")


def _prusa_slice(panel, tmp_path, profile=None, center=(117.5, 117.5)):
    d, body = _body(panel)
    exe = prusaslicer.find_executable()
    ini, out = str(tmp_path / "p.ini"), str(tmp_path / "prusa.gcode")
    prusaslicer.write_ini(prusaslicer.config(profile or {}, ENDER, prusaslicer.version(exe)), ini)
    seen = []
    code, log = prusaslicer.run(prusaslicer.command(exe, ini, body, out, center), seen.append)
    assert code == 0, log
    return d, out, seen


@pytest.mark.parametrize("profile", [{}, {"layer_height": 0.1, "extra": {"use_relative_e_distances": 1}}],
                         ids=["default", "0.1mm-relative-e"])
def test_prusaslicer_slices_a_design_the_engine_injects(prusaslicer, panel, tmp_path, profile):
    d, out, seen = _prusa_slice(panel, tmp_path, profile)
    assert seen == sorted(seen) and seen[-1] >= 0.9  # progress only goes forward
    text = open(out).read()
    assert "; printing object %s id:0 copy 0" % d.body_file in text
    assert "; support_material_buildplate_only = 1" in text
    layer = profile.get("layer_height", 0.2)
    assert "; layer_height = %g" % layer in text
    # every extrusion at most the paper's 55 % of 50 mm/s (the first layer's 30 mm/s × 55 % below it)
    feeds = [float(f) for f in re.findall(r"^G1 X[-\d.]+ Y[-\d.]+ E[-\d.]+ F([\d.]+)", text, re.M)]
    feeds += [float(f) for f in re.findall(r"^G1 F([\d.]+)\n(?=G1 X[-\d.]+ Y[-\d.]+ E)", text, re.M)]
    assert feeds and max(feeds) <= 50 * 0.55 * 60 + 1e-6
    report, _ = process(out, panel, tmp_path)
    assert report["totals"]["cells_injected"] == report["totals"]["cells"] == len(d.cells) > 4
    assert report["registration"]["mesh"] == d.body_file


def test_prusaslicer_centres_the_body_where_asked(prusaslicer, panel, tmp_path):
    d, out, _ = _prusa_slice(panel, tmp_path, center=(60.0, 150.0))
    xs, ys = [], []
    inside = False
    for line in open(out):
        if line.startswith("; printing object"):
            inside = True
        elif line.startswith("; stop printing object"):
            inside = False
        elif inside and line.startswith("G1 X") and " E" in line:
            m = re.match(r"G1 X([-\d.]+) Y([-\d.]+)", line)
            xs.append(float(m.group(1)))
            ys.append(float(m.group(2)))
    assert abs((min(xs) + max(xs)) / 2 - 60) < 0.5 and abs((min(ys) + max(ys)) / 2 - 150) < 0.5


def test_cura_definitions_are_found_where_dev_unpacks_them_without_the_variable():
    """Without MAGNETOPHORETIC_CURA_DEFINITIONS (the CLI or bench/ run by hand in a checkout), the
    definitions ./dev unpacked into the checkout's .cache are found (the move into slicers/ had
    pointed one folder too deep)."""
    from conftest import ROOT
    from octoprint_magnetophoretic.slicers import cura

    assert cura.DEFINITION_DIRS[-1] == os.path.join(ROOT, ".cache", "cura", "usr", "share", "cura", "resources")
