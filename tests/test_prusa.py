"""The injection engine on real PrusaSlicer output (Debian's prusa-slicer, headless), replayed by the
Marlin simulator with the same invariants as Cura's files; the reader against the exact tracker."""

import os
import re

import pytest
import trimesh

from verify import body_path, process
from geometry.bundle import load_design
from octoprint_magnetophoretic.engine import inject_file, progress, prusa, scan, sections
from octoprint_magnetophoretic.engine.registration import RegistrationError
from octoprint_magnetophoretic.engine.settings import Settings

VARIANTS = {
    "default": {},
    "layer_0.1": {"layer_height": 0.1},
    "relative_e": {"use_relative_e_distances": True, "layer_gcode": "G92 E0"},
    "lift": {"retract_lift": 0.6},
    "firmware_retraction": {"use_firmware_retraction": True},
    "wipe": {"wipe": True},
    "raft": {"raft_layers": 2},
    "brim": {"brim_width": 4},
}




@pytest.fixture(scope="module")
def panel(panel_factory):
    return panel_factory(shape="square", size=4.0, gap=1.0, depth=3.0, screen=0.6)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_prusaslicer_variants_inject_every_cell(prusaslicer, panel, tmp_path, variant):
    src = prusaslicer.slice_models([body_path(panel)], str(tmp_path / "p.gcode"), **VARIANTS[variant])
    report, _ = process(src, panel, tmp_path)
    assert report["totals"]["cells_injected"] == report["totals"]["cells"] == 49
    assert report["registration"]["mesh"] == "panel.body.stl"
    tops = {c["z"] for c in report["cells"]}
    assert len(tops) == 1 and max(tops) <= 0.6 + 3.0 + 1e-6 + report["registration"]["bottom"]
    if variant == "raft":
        assert report["registration"]["bottom"] > 0.5  # the body stands on the raft


def test_insertion_points_are_layer_starts_and_the_end_gcode(prusaslicer, panel, tmp_path):
    src = prusaslicer.slice_models([body_path(panel)], str(tmp_path / "p.gcode"), layer_height=0.1)
    data = open(src, "rb").read()
    s = scan.scan_file(src)
    assert s.slicer == "PrusaSlicer" and s.flavor == "marlin2" and s.generator.startswith("PrusaSlicer 2.")
    for layer in s.layers[:-1]:
        assert data[layer.end:].startswith(b";LAYER_CHANGE\n")
    assert data[s.layers[-1].end:].startswith(b";TYPE:Custom\n")
    assert s.header_end == data.index(b"\n") + 1
    heights = [layer.height for layer in s.layers]
    assert heights[0] == pytest.approx(0.2) and heights[1:] == pytest.approx([0.1] * (len(heights) - 1), abs=1e-5)
    assert [layer.top for layer in s.layers] == pytest.approx([0.2 + 0.1 * i for i in range(len(s.layers))])


@pytest.mark.parametrize("variant", ["default", "relative_e", "firmware_retraction", "wipe", "lift"])
def test_fast_path_matches_exact_tracker(prusaslicer, panel, tmp_path, monkeypatch, variant):
    src = prusaslicer.slice_models([body_path(panel)], str(tmp_path / "p.gcode"), **VARIANTS[variant])
    fast = scan.scan_file(src)
    monkeypatch.setattr(sections, "_SPECIAL", re.compile(rb"\n"))  # every layer takes the exact path
    exact = scan.scan_file(src)
    assert len(fast.layers) == len(exact.layers) > 10 and fast.meshes == exact.meshes == ["panel.body.stl"]
    for a, b in zip(fast.layers, exact.layers):
        assert (a.number, a.end, a.top, a.meshes) == (b.number, b.end, b.top, b.meshes)
        for key in ("x", "y", "z", "f", "absolute_e", "absolute_xyz", "fw_retracted", "tool", "mesh", "type"):
            assert getattr(a.state, key) == getattr(b.state, key), (a.index, key)
        assert a.state.retracted == pytest.approx(b.state.retracted, abs=1e-6), a.index
        for mesh, box in a.walls.items():
            assert box == pytest.approx(b.walls[mesh], abs=1e-9)


def test_without_object_labels_the_outer_perimeters_are_thebody_path(prusaslicer, panel, tmp_path):
    src = prusaslicer.slice_models([body_path(panel)], str(tmp_path / "p.gcode"), label_objects=False)
    assert b"printing object" not in open(src, "rb").read()
    report, _ = process(src, panel, tmp_path)
    assert report["totals"]["cells_injected"] == 49
    assert any("label" in w.lower() for w in report["warnings"]), report["warnings"]


def _cube(tmp_path):
    path = str(tmp_path / "cube.stl")
    trimesh.creation.box((15, 15, 6)).export(path)
    return path


def test_two_labelled_objects_the_body_is_found_by_name(prusaslicer, panel, tmp_path):
    src = prusaslicer.slice_models([body_path(panel), _cube(tmp_path)], str(tmp_path / "two.gcode"))
    report, _ = process(src, panel, tmp_path)
    assert report["totals"]["cells_injected"] == 49 and report["registration"]["mesh"] == "panel.body.stl"


def test_two_objects_without_labels_are_refused_with_the_fix(prusaslicer, panel, tmp_path):
    src = prusaslicer.slice_models([body_path(panel), _cube(tmp_path)], str(tmp_path / "two.gcode"), label_objects=False)
    with pytest.raises(RegistrationError, match="[Ll]abel objects"):
        inject_file(src, load_design(panel), Settings(), str(tmp_path / "out.gcode"))
    assert not os.path.exists(tmp_path / "out.gcode")


def test_sequential_printing_is_refused(prusaslicer, panel, tmp_path):
    src = prusaslicer.slice_models([body_path(panel), _cube(tmp_path)], str(tmp_path / "seq.gcode"),
                                   complete_objects=True, extruder_clearance_radius=20, extruder_clearance_height=10)
    with pytest.raises(RegistrationError, match="one at a time"):
        inject_file(src, load_design(panel), Settings(), str(tmp_path / "out.gcode"))


def test_other_flavors_are_refused(prusaslicer, panel, tmp_path):
    src = prusaslicer.slice_models([body_path(panel)], str(tmp_path / "rrf.gcode"), gcode_flavor="reprapfirmware")
    with pytest.raises(scan.GcodeError, match="flavor"):
        scan.scan_file(src)



# SuperSlicer, OrcaSlicer and Cura 5 cannot run here: their files are made from a real slicer's by
# changing only the header and marker lines their sources and documentation describe, and must give
# the same plan as the file they were made from.
ORCA_KINDS = {"External perimeter": "Outer wall", "Perimeter": "Inner wall", "Overhang perimeter": "Overhang wall",
              "Solid infill": "Internal solid infill", "Internal infill": "Sparse infill",
              "Top solid infill": "Top surface", "Bridge infill": "Bridge", "Skirt/Brim": "Skirt"}


def _superslicer(text):
    text = re.sub(r"^; generated by PrusaSlicer [^ ]+", "; generated by SuperSlicer 2.5.59.13", text, count=1, flags=re.M)
    return text.replace("; prusaslicer_config = ", "; SuperSlicer_config = ")


def _orcaslicer(text):
    first, rest = text.split("\n", 1)
    text = "; HEADER_BLOCK_START\n%s\n; total layer number: 20\n; HEADER_BLOCK_END\n%s" % (
        first.replace("PrusaSlicer 2.5.0", "OrcaSlicer 2.1.1"), rest)
    text = re.sub(r"^;TYPE:(.*)$", lambda m: ";TYPE:" + ORCA_KINDS.get(m.group(1), m.group(1)), text, flags=re.M)
    text = text.replace("; prusaslicer_config = begin", "; CONFIG_BLOCK_START")
    return text.replace("; prusaslicer_config = end", "; CONFIG_BLOCK_END")


def _plan_of(report):
    return [(b["layer_index"], b["cells"]) for b in report["blocks"]], report["registration"]["offset"]


@pytest.mark.parametrize("fork", ["SuperSlicer", "OrcaSlicer"])
@pytest.mark.parametrize("labels", [True, False], ids=["labels", "no_labels"])
def test_prusaslicer_forks_by_their_documented_markers(prusaslicer, panel, tmp_path, fork, labels):
    src = prusaslicer.slice_models([body_path(panel)], str(tmp_path / "p.gcode"), label_objects=labels)
    want, _ = process(src, panel, tmp_path)
    text = open(src, encoding="utf-8").read()
    made = tmp_path / ("%s.gcode" % fork)
    made.write_text(_superslicer(text) if fork == "SuperSlicer" else _orcaslicer(text), encoding="utf-8")
    assert scan.scan_file(str(made)).slicer == fork
    got, out = process(str(made), panel, tmp_path)
    assert _plan_of(got) == _plan_of(want) and got["totals"]["cells_injected"] == 49
    if fork == "OrcaSlicer":  # our header goes after Orca's header block
        assert open(out, encoding="utf-8").read().split("; HEADER_BLOCK_END\n", 1)[1].startswith(";MAGNETOPHORETIC")


def test_cura_5_files_read_as_cura_4(curaengine, panel, tmp_path):
    src = curaengine.slice_models([body_path(panel)], str(tmp_path / "c.gcode"))
    want, _ = process(src, panel, tmp_path)
    text = open(src, encoding="utf-8").read()
    text = re.sub(r"^;Generated with Cura_SteamEngine [^\n]+", ";Generated with Cura_SteamEngine 5.7.1\n"
                  ";TARGET_MACHINE.NAME:Creality Ender-3 Pro", text, count=1, flags=re.M)
    made = tmp_path / "cura5.gcode"
    made.write_text(text, encoding="utf-8")
    got, _ = process(str(made), panel, tmp_path)
    assert _plan_of(got) == _plan_of(want) and got["totals"]["cells_injected"] == 49


def test_each_layer_carries_the_slicers_print_clock(prusaslicer, curaengine, panel, tmp_path):
    """The wait between two blocks (the purge scaled by idle time) comes from the slicer's clock at
    each layer's end: PrusaSlicer's M73 remaining minutes (its `remaining_times`, which the plugin's
    PrusaSlicer profile turns on), Cura's ;TIME_ELAPSED. Without M73 lines (PrusaSlicer's default,
    so most users' own profiles) the slicer's estimate of the print is shared out by the time of
    each layer's moves: the waits come out as the M73 clock's, not unknown (a full purge each)."""
    src = prusaslicer.slice_models([body_path(panel)], str(tmp_path / "p.gcode"), layer_height=0.1,
                                   remaining_times=True)
    text = open(src, encoding="utf-8").read()
    total = int(re.search(r"^M73 P0 R(\d+)", text, re.M).group(1))
    clocks = [layer.clock for layer in scan.scan_file(src).layers]
    assert None not in clocks and clocks == sorted(clocks), clocks[:10]
    assert clocks[0] >= -60.0 * total and clocks[-1] >= -60.0 and clocks[-1] > clocks[0]
    plain = prusaslicer.slice_models([body_path(panel)], str(tmp_path / "q.gcode"), layer_height=0.1)
    plain_text = open(plain, encoding="utf-8").read()
    assert "\nM73 " not in plain_text
    estimate = re.search(r"^; estimated printing time \(normal mode\) = (?:(\d+)h )?(?:(\d+)m )?(\d+)s", plain_text,
                         re.M)
    estimate = sum(int(v or 0) * k for v, k in zip(estimate.groups(), (3600, 60, 1)))
    estimated = [layer.clock for layer in scan.scan_file(plain).layers]
    assert len(estimated) == len(clocks) and None not in estimated and estimated == sorted(estimated)
    assert estimated[-1] == pytest.approx(estimate)
    if prusa._moves is not None:  # the C reader of the moves and its fallback read the file alike
        layers = plain_text.encode().split(b"\n;LAYER_CHANGE")[1:]
        compiled = [prusa.moves_seconds(b"\n;LAYER_CHANGE" + layer) for layer in layers]
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(prusa, "_moves", None)
            assert [prusa.moves_seconds(b"\n;LAYER_CHANGE" + layer) for layer in layers] == pytest.approx(compiled)
    # the wait from each layer to every later one, against the M73 clock (whole minutes)
    for i in range(0, len(clocks), 5):
        for j in range(i + 5, len(clocks), 5):
            want = clocks[j] - clocks[i]
            assert estimated[j] - estimated[i] == pytest.approx(want, rel=0.15, abs=90.0), (i, j)
    # processed, the file's blocks carry that clock to the print view: the time to the block as
    # with M73 (a file of bytes alone shares its total out by bytes)
    got, out = process(plain, panel, tmp_path)
    begin = re.search(r"^;MAGNETOPHORETIC BEGIN layer=\S+ .* clock_s=(\d+)$", open(out, encoding="utf-8").read(), re.M)
    first = got["blocks"][0]["layer_index"]
    assert begin is not None and float(begin.group(1)) == pytest.approx(estimated[first], abs=1)
    (tmp_path / "m73").mkdir()
    want, twin = process(src, panel, tmp_path / "m73")
    assert "clock_s=" not in open(twin, encoding="utf-8").read()  # the slicer's own clock is in the file
    in_s = [progress.state_at(progress.index_file(path), 0)["next_block"]["in_s"] for path in (out, twin)]
    assert in_s[0] == pytest.approx(float(begin.group(1)), abs=1)
    assert in_s[0] == pytest.approx(in_s[1], rel=0.15, abs=90.0)
    cura = curaengine.slice_models([body_path(panel)], str(tmp_path / "c.gcode"))
    elapsed = [float(v) for v in re.findall(r"^;TIME_ELAPSED:([\d.]+)", open(cura, encoding="utf-8").read(), re.M)]
    layers = scan.scan_file(cura).layers
    assert [layer.clock for layer in layers] == pytest.approx(elapsed[-len(layers):])
    assert layers[-1].clock == pytest.approx(elapsed[-1])
