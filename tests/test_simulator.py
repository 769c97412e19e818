"""The Marlin simulator must catch what it is there to catch: break a good output, expect a failure."""

import os
import re

import pytest

from verify import verify_processed
from geometry.bundle import load_design
from marlin_sim import SimError
from octoprint_magnetophoretic.engine import inject_file
from octoprint_magnetophoretic.engine.settings import Settings


SAMPLE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "samples", "panel40")


@pytest.fixture(scope="module", params=["sample", "sliced"])
def processed(request, tmp_path_factory):
    """The committed sample (Cura output kept in the repository: runs without CuraEngine) and a
    panel sliced now by the real CuraEngine."""
    tmp = tmp_path_factory.mktemp("sim")
    if request.param == "sample":
        design = os.path.join(SAMPLE, "panel.design.json")
        src = os.path.join(SAMPLE, "panel.gcode")
    else:
        curaengine = request.getfixturevalue("curaengine")
        design = request.getfixturevalue("panel_factory")(shape="square", size=4.0)
        d = load_design(design)
        src = curaengine.slice_models([d.folder + "/" + d.body_file], str(tmp / "in.gcode"))
    out = str(tmp / "out.gcode")
    report = inject_file(src, load_design(design), Settings(), out)
    return design, src, out, report, open(out).read()


def _broken(tmp_path, text, pattern, repl, count=1):
    new, n = re.subn(pattern, repl, text, count=count, flags=re.M)
    assert n, pattern
    path = tmp_path / "broken.gcode"
    path.write_text(new)
    return str(path)


CASES = {
    "E coordinate not restored": (r"^(M82\nG92 E)[-\d.]+$", r"\g<1>12.5"),
    "feedrate not restored": (r"^G1 F7200$", "G1 F1200"),
    "relative extrusion left on": (r"^M82$", ""),
    "needle left down": (r"^;MAGNETOPHORETIC NEEDLE_UP$", ";"),
    "cold extrusion not allowed": (r"^M302 P1$", ""),
    "needle too low over a cell": (r"(INJECT cell=0 [^\n]*\nG0 X[^\n]*\nG0 Z)[\d.]+", r"\g<1>5.5"),
    "injection moved off the cell": (r"(INJECT cell=0 [^\n]*\nG0 X)(\d+)", lambda m: m.group(1) + str(int(m.group(2)) + 3)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_sabotage_is_caught(processed, tmp_path, case):
    design, src, out, report, text = processed
    pattern, repl = CASES[case]
    broken = _broken(tmp_path, text, pattern, repl)
    with pytest.raises((SimError, AssertionError)):
        verify_processed(src, broken, design, Settings(), report)


def test_good_output_passes(processed):
    design, src, out, report, _ = processed
    verify_processed(src, out, design, Settings(), report)
