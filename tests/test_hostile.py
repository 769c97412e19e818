"""Hostile input for the core and the CLI: broken, oversized, non-finite, traversing, markup and
control characters. Each is refused with a one-line reason that names what is wrong and shows no
disk path; nothing is written; the user's files are not touched."""

import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from geometry.bundle import DesignError, load_design, parse_design

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE = os.path.join(ROOT, "samples", "panel40")


def sample_record():
    with open(os.path.join(SAMPLE, "panel.design.json"), encoding="utf-8") as f:
        return json.load(f)


def edit(path, value):
    """A copy of the sample record with `path` (dotted, list indices as numbers) set to value."""
    record = sample_record()
    keys = path.split(".")
    target = record
    for key in keys[:-1]:
        target = target[int(key)] if isinstance(target, list) else target[key]
    last = keys[-1]
    if isinstance(target, list):
        target[int(last)] = value
    else:
        target[last] = value
    return record


HOSTILE_RECORDS = [
    # (what, record or raw text, a word the message must hold)
    ("name with a line break", edit("name", "panel\nM104 S300"), "name"),
    ("name with markup", edit("name", "<img src=x onerror=alert(1)>"), "name"),
    ("name that climbs folders", edit("name", "../../etc"), "name"),
    ("body file that climbs folders", edit("body_file", "../../outside.stl"), "body_file"),
    ("body file at an absolute path", edit("body_file", "/etc/passwd.stl"), "body_file"),
    ("body file with a control character", edit("body_file", "pa\x1bnel.body.stl"), "body_file"),
    ("dump tray far off the bed", edit("dump", {"min": [5000, 5000, 1], "max": [5016, 5016, 4]}), "dump"),
    ("dump tray turned inside out", edit("dump", {"min": [10, 10, 4], "max": [1, 1, 1]}), "dump"),
    ("string where the dump tray belongs", edit("dump", "tray"), "dump"),
    ("body bounds of the wrong shape", edit("body_bounds", [[0, 0], [1, 1]]), "body_bounds"),
    ("body bounds turned inside out", edit("body_bounds", [[50, 50, 50], [0, 0, 0]]), "body_bounds"),
    ("a number given as text", edit("cells.0.volume", "12.5"), "cells.0.volume"),
    ("a negative cell volume", edit("cells.0.volume", -3.0), "cells.0.volume"),
    ("a huge cell volume", edit("cells.0.volume", 1e300), "cells.0.volume"),
    ("a cell far outside the body", edit("cells.3.centre", [900.0, 0.0, 1.0]), "cells.3.centre"),
    ("two cells with one id", edit("cells.1.id", 0), "same id"),
    ("a cell id that is not a number", edit("cells.0.id", "0; G28"), "cells.0.id"),
    ("cells that are not a list", edit("cells", {"0": 1}), "cells"),
    ("a newer format", edit("version", 99), "update the software"),
    ("another file format", edit("format", "something-else"), "not a magnetophoretic design"),
    ("a list instead of a record", [], "not a magnetophoretic design"),
    ("not JSON at all", "<html><script>alert(1)</script>", "not valid JSON"),
    ("JSON nested 100 000 deep", '{"parameters": ' + "[" * 100000 + "]" * 100000 + "}", "JSON"),
    ("a warning that is a megabyte long", edit("warnings", ["x" * (1 << 20)]), "warnings"),
]
# NaN and infinity: json.dumps writes them as the tokens NaN and Infinity (not JSON, but Python
# and other writers make them)
HOSTILE_RECORDS += [
    ("NaN in the dump tray", json.dumps(edit("dump", {"min": [float("nan"), 1, 1], "max": [2, 2, 2]})), "dump"),
    ("infinite body bounds", json.dumps(edit("body_bounds", [[0, 0, 0], [float("inf"), 1, 1]])), "body_bounds"),
]


@pytest.mark.parametrize("what,record,word", HOSTILE_RECORDS, ids=[h[0] for h in HOSTILE_RECORDS])
def test_a_hostile_design_record_is_refused_naming_the_field(tmp_path, what, record, word):
    text = record if isinstance(record, str) else json.dumps(record)
    path = tmp_path / "evil.design.json"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(DesignError) as info:
        load_design(str(path))
    message = str(info.value)
    assert word in message, message
    assert "\n" not in message and str(tmp_path) not in message and len(message) < 400, message


def test_a_design_file_over_the_size_limit_is_refused_unread(tmp_path):
    from geometry import bundle

    path = tmp_path / "big.design.json"
    with open(path, "wb") as f:
        f.truncate(bundle.MAX_JSON + 1)
    with pytest.raises(DesignError, match="larger than"):
        load_design(str(path))


def test_the_sample_record_passes_and_keeps_its_values():
    record = parse_design(json.dumps(sample_record()))
    assert record.name == "panel" and len(record.cells) == 49
    design = load_design(os.path.join(SAMPLE, "panel.design.json"))
    assert design.body_file == "panel.body.stl" and design.dump["min"] == sample_record()["dump"]["min"]


def test_a_design_name_that_is_not_plain_is_not_written(tmp_path):
    import trimesh

    from geometry.bundle import write_design

    box = trimesh.creation.box((10, 10, 10))
    for name in ("a\nG28", "../x", "", "x" * 65):
        with pytest.raises(DesignError):
            write_design(str(tmp_path), name, box, [])
    assert os.listdir(tmp_path) == []


# -- the writer: only finite numbers inside the printer's volume
def _cli(*args):
    return subprocess.run([sys.executable, "-m", "octoprint_magnetophoretic.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


def _sample_copy(tmp_path, record=None):
    folder = tmp_path / "design"
    shutil.copytree(SAMPLE, folder)
    if record is not None:
        (folder / "panel.design.json").write_text(json.dumps(record), encoding="utf-8")
    return folder


def _digest(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


@pytest.mark.parametrize("settings,word", [
    ("machine:\n  width: 150\n", "outside the printer's volume"),           # the brush at X228
    ("machine:\n  origin: center\n", "outside the printer's volume"),       # X0 Y0 in the middle
    ("brush:\n  x: .nan\n", "brush.x must be a finite number"),
    ("brush:\n  y: .inf\n", "brush.y must be a finite number"),
    ("dump:\n  source: fixed\n  x: 900\n", "outside the printer's volume"),  # a fixed dump off the bed
    ("machine:\n  height: 1e9\n", "out of range"),
])
def test_inject_refuses_moves_outside_the_printer_or_not_numbers(tmp_path, settings, word):
    folder = _sample_copy(tmp_path)
    before = _digest(folder / "panel.gcode")
    (tmp_path / "s.yaml").write_text(settings)
    out = tmp_path / "out.gcode"
    p = _cli("inject", str(folder / "panel.gcode"), "--design", str(folder / "panel.design.json"), "-o", str(out),
             "--settings", str(tmp_path / "s.yaml"), "-q")
    assert p.returncode == 2 and word in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert not out.exists() and _digest(folder / "panel.gcode") == before
    assert os.listdir(tmp_path) == ["design", "s.yaml"]  # no temporary file left


def test_a_tray_moved_off_the_bed_by_hand_is_refused_before_any_move(tmp_path):
    """The tray lies within the body's bounds, so the record passes; the body's bounds moved with
    it far beyond a 235 mm bed: the writer refuses the first move that would leave it."""
    record = sample_record()
    shift = 3000.0
    record["body_bounds"] = [[v + shift if i < 2 else v for i, v in enumerate(b)] for b in record["body_bounds"]]
    record["model_bounds"] = record["body_bounds"]
    record["dump"] = {k: [v + shift if i < 2 else v for i, v in enumerate(b)] for k, b in record["dump"].items()}
    for cell in record["cells"]:
        cell["centre"] = [v + shift if i < 2 else v for i, v in enumerate(cell["centre"])]
    folder = _sample_copy(tmp_path, record)
    out = tmp_path / "out.gcode"
    p = _cli("inject", str(folder / "panel.gcode"), "--design", str(folder / "panel.design.json"), "-o", str(out), "-q")
    # the sliced walls no longer match the moved design (or the tray leaves the bed): refused either way
    assert p.returncode == 2 and not out.exists(), p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("kind", ["folder", "fifo"])
def test_an_output_that_is_not_a_regular_file_is_never_replaced(tmp_path, kind):
    """The output is written beside and renamed over its target: a folder or a pipe (as /dev/null
    is a device) named as the output is refused before any work, and is still there after."""
    out = tmp_path / "out.gcode"
    if kind == "folder":
        out.mkdir()
    else:
        os.mkfifo(out)
    p = _cli("inject", os.path.join(SAMPLE, "panel.gcode"), "--design", os.path.join(SAMPLE, "panel.design.json"),
             "-o", str(out), "-q")
    assert p.returncode != 0 and "not a regular file" in p.stderr, p.stderr
    assert out.is_dir() if kind == "folder" else out.is_fifo()
    assert [f.name for f in tmp_path.iterdir()] == ["out.gcode"]


def test_the_writer_refuses_numbers_that_are_not_numbers():
    from octoprint_magnetophoretic.engine.render import RenderError, num

    assert num(1.5) == "1.5" and num(-0.0) == "0"
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(RenderError):
            num(bad)


def test_hostile_gcode_text_is_quoted_on_one_line_in_messages(tmp_path):
    """A G-code header line with markup, an escape sequence and 10 kB of text: the refusal
    names it as a short literal on one line."""
    src = tmp_path / "evil.gcode"
    flavor = "<img src=x onerror=alert(1)>\x1b[2J" + "A" * 10000
    src.write_text(";FLAVOR:%s\n;Generated with Cura_SteamEngine 4.13.1\n;LAYER:0\nG1 X1 Y1 E1\n" % flavor)
    out = tmp_path / "out.gcode"
    p = _cli("inject", str(src), "--design", os.path.join(SAMPLE, "panel.design.json"), "-o", str(out), "-q")
    assert p.returncode == 2 and not out.exists()
    line = p.stderr.strip()
    assert len(line.splitlines()) == 1 and "\x1b" not in line and len(line) < 300, line[:300]
    assert "flavor" in line


def test_a_cells_file_that_unpacks_to_gigabytes_is_refused(tmp_path, monkeypatch):
    from geometry import threemf

    folder = _sample_copy(tmp_path)
    monkeypatch.setattr(threemf, "MAX_3MF_MODEL", 1 << 20)  # the same check, at a size a test can afford
    with zipfile.ZipFile(folder / "panel.cells.3mf", "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("3D/3dmodel.model", b"<model>" + b" " * (8 << 20) + b"</model>")
    with pytest.raises(DesignError, match="unpacks to more than"):
        load_design(str(folder / "panel.design.json")).cell_solids()


@pytest.mark.parametrize("model", [
    '<model xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02"><resources><object id="1" name="cell-0">'
    '<mesh><vertices><vertex x="nan" y="0" z="0"/></vertices><triangles/></mesh></object></resources>'
    '<build><item objectid="1"/></build></model>',
    '<model xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02"><resources><object id="1" name="cell-0">'
    '<mesh><vertices><vertex y="0" z="0"/></vertices><triangles/></mesh></object></resources>'
    '<build><item objectid="1"/></build></model>',
    '<model xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02"><resources><object id="1" name="cell-0">'
    '<mesh><vertices><vertex x="0" y="0" z="0"/></vertices><triangles><triangle v1="0" v2="5" v3="9"/>'
    '</triangles></mesh></object></resources><build><item objectid="1"/></build></model>',
    '<!DOCTYPE x [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]><model>&b;</model>',
], ids=["NaN vertex", "missing coordinate", "triangle without vertices", "entity expansion"])
def test_a_broken_cells_file_is_a_design_error(tmp_path, model):
    folder = _sample_copy(tmp_path)
    with zipfile.ZipFile(folder / "panel.cells.3mf", "w") as z:
        z.writestr("3D/3dmodel.model", model)
    with pytest.raises(DesignError):
        load_design(str(folder / "panel.design.json")).cell_solids()


def test_a_cells_file_reads_the_same_however_it_is_written(tmp_path):
    """The bundle's own 3MF is read by a fast route for exactly its writer's text; the same model
    reformatted (indented, attributes reordered, a comment holding a vertex, an entity in a
    name) is read by the XML parser into the same cells, and the comment's vertex is not one."""
    from xml.dom import minidom

    from geometry.threemf import _parse_canonical, read_3mf

    folder = _sample_copy(tmp_path)
    path = folder / "panel.cells.3mf"
    with zipfile.ZipFile(path) as z:
        canonical = z.read("3D/3dmodel.model")
    assert _parse_canonical(canonical) is not None
    want = read_3mf(str(path), arrays=True)
    # the writer writes the shipped file's model again, byte for byte (it was written by
    # ElementTree); a name with markup and control characters comes back as it was
    import trimesh

    from geometry.threemf import write_3mf

    meshes = [(name, trimesh.Trimesh(*want[name], process=False)) for name in want]
    write_3mf(str(tmp_path / "again.3mf"), meshes)
    with zipfile.ZipFile(tmp_path / "again.3mf") as z:
        assert z.read("3D/3dmodel.model") == canonical
    write_3mf(str(tmp_path / "odd.3mf"), [('<b a="1">&\t\n', meshes[0][1])])
    assert list(read_3mf(str(tmp_path / "odd.3mf"), arrays=True)) == ['<b a="1">&\t\n']
    text = minidom.parseString(canonical).toprettyxml(indent="  ")
    text = text.replace('<vertex x="', '<!-- <vertex x="1" y="2" z="3" /> --><vertex a="" x="', 1)
    text = text.replace('name="cell-0"', 'name="cell&#45;0"')
    assert _parse_canonical(text.encode()) is None
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("3D/3dmodel.model", text)
    got = read_3mf(str(path), arrays=True)
    assert sorted(got) == sorted(want) and len(want) == 49
    for name in want:
        assert np.array_equal(got[name][0], want[name][0]) and np.array_equal(got[name][1], want[name][1]), name


def test_cli_design_names_are_made_plain(tmp_path):
    """A model named with spaces and markup gives a bundle with a plain name."""
    import trimesh

    model = tmp_path / "my <b>cup (1) &.stl"
    trimesh.creation.cylinder(radius=12, height=20).export(str(model))
    out = tmp_path / "out"
    p = _cli("design", str(model), "-o", str(out), "--size", "30", "--layout", "spread")
    assert p.returncode == 0, p.stderr
    names = sorted(os.listdir(out))
    assert all(set(n) <= set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-") for n in names), names
    assert load_design(str(out)).name == names[0].split(".")[0]
    # and a name given by hand that is not plain is refused
    p = _cli("design", str(model), "-o", str(tmp_path / "out2"), "--size", "30", "--name", "x\nG28")
    assert p.returncode == 2 and "not a usable design name" in p.stderr
