"""The processed mark (engine/mark.py): a processed file is sealed with a digest of itself; a mark
line copied into another file, or a processed file edited afterwards, is not a processed file."""

import os
import re

from geometry.bundle import load_design
from octoprint_magnetophoretic.engine import inject_file, mark
from octoprint_magnetophoretic.engine.settings import Settings

SAMPLE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "samples", "panel40")
SRC = os.path.join(SAMPLE, "panel.gcode")
DESIGN = os.path.join(SAMPLE, "panel.design.json")


def _inject(src, out):
    return inject_file(src, load_design(DESIGN), Settings(), out)


def test_a_processed_file_is_sealed_and_never_processed_twice(tmp_path):
    out = str(tmp_path / "panel.mag.gcode")
    report = _inject(SRC, out)
    assert report["totals"]["cells_injected"] == 49 and mark.sealed(out) and not mark.sealed(SRC)
    line = re.search(rb"^;MAGNETOPHORETIC PROCESSED [^\n]*$", open(out, "rb").read(), re.M).group(0)
    assert re.search(rb"sha256=[0-9a-f]{64}$", line) and mark.ZEROS not in line
    again = str(tmp_path / "again.gcode")
    assert _inject(out, again)["already_processed"] is True
    assert open(again, "rb").read() == open(out, "rb").read()


def test_a_copied_mark_line_counts_for_nothing(tmp_path):
    """The line of a processed file pasted into a slicer's start G-code: the file is processed
    like any other, and gets a seal of its own."""
    out = str(tmp_path / "panel.mag.gcode")
    _inject(SRC, out)
    line = re.search(rb"^;MAGNETOPHORETIC PROCESSED [^\n]*\n", open(out, "rb").read(), re.M).group(0)
    data = open(SRC, "rb").read()
    start = data.index(b"\nG28") + 1  # into the start G-code, as a profile would put it
    faked = tmp_path / "faked.gcode"
    faked.write_bytes(data[:start] + line + data[start:])
    assert not mark.sealed(str(faked))
    processed = str(tmp_path / "faked.mag.gcode")
    report = _inject(str(faked), processed)
    assert report["already_processed"] is False and report["totals"]["cells_injected"] == 49
    assert mark.sealed(processed)


def test_an_edited_processed_file_is_not_sealed_and_gets_no_second_blocks(tmp_path):
    out = str(tmp_path / "panel.mag.gcode")
    _inject(SRC, out)
    data = open(out, "rb").read()
    edited = tmp_path / "edited.gcode"
    edited.write_bytes(data.replace(b"\nM104 S215", b"\nM104 S210", 1))
    assert data != edited.read_bytes() and not mark.sealed(str(edited))
    report = _inject(str(edited), str(tmp_path / "twice.gcode"))
    assert report["already_processed"] is True  # its blocks are there: none are added
    assert open(str(tmp_path / "twice.gcode"), "rb").read().count(mark.BLOCK) == data.count(mark.BLOCK)


def test_seal_puts_the_digest_of_the_file_as_it_is(tmp_path):
    out = str(tmp_path / "panel.mag.gcode")
    _inject(SRC, out)
    with open(out, "ab") as f:
        f.write(b"; appended\n")
    assert not mark.sealed(out)
    assert mark.seal(out) and mark.sealed(out)
    assert not mark.seal(SRC)  # no mark line: nothing to seal


def test_a_drawing_appended_to_a_sealed_print_is_sealed_anew_and_no_other(tmp_path):
    from geometry import picture
    from octoprint_magnetophoretic.engine.draw import draw_file

    design = load_design(DESIGN)
    printed = str(tmp_path / "panel.mag.gcode")
    _inject(SRC, printed)
    both = str(tmp_path / "panel.mag.drawn.gcode")
    draw_file(design, picture.builtin_picture("checkerboard"), Settings(), printed, both, append=True)
    assert mark.sealed(both) and os.path.getsize(both) > os.path.getsize(printed)
    # a file the engine did not seal stays unsealed with a drawing after it
    other = str(tmp_path / "panel.drawn.gcode")
    draw_file(design, picture.builtin_picture("checkerboard"), Settings(), SRC, other, append=True)
    assert not mark.sealed(other)
