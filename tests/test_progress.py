"""The live print view's core (engine.progress): the injection state of a processed file at any
position, walked line by line through the committed sample processed for real, with a refill."""

import math
import os

import pytest

from geometry.bundle import load_design
from octoprint_magnetophoretic.engine import inject_file, progress
from octoprint_magnetophoretic.engine.settings import Settings
from progress_walk import walk

SAMPLE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "samples", "panel40")
#: A syringe too empty for the first block: the plan stops for a refill before it.
REFILL = {"syringe": {"initial_ml": 0.5, "capacity_ml": 3.0, "reserve_ml": 0.1}}


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("progress") / "panel.mag.gcode")
    report = inject_file(os.path.join(SAMPLE, "panel.gcode"), load_design(os.path.join(SAMPLE, "panel.design.json")),
                         Settings.from_mapping(REFILL), out)
    assert report["totals"]["refills"] == 1
    return out, report


def test_every_phase_in_order_and_every_cell_filled_at_the_end(processed):
    path, report = processed
    index, states = walk(path, report)
    phases = []
    for s in states:
        if not phases or phases[-1] != s["phase"]:
            phases.append(s["phase"])
    assert phases == ["plastic", "refill", "to_dump", "purging", "injecting", "wiping", "plastic", "done"]
    # parked first, then waiting once the stop line (@pause) has gone out
    refill = [s["waiting"] for s in states if s["phase"] == "refill"]
    assert refill[0] is False and refill[-1] is True and refill == sorted(refill)
    injecting = [s["cell"]["k"] for s in states if s["phase"] == "injecting"]
    assert sorted(set(injecting)) == list(range(1, 50))
    # the syringe: 0.5 ml until the refill, the capacity after it, less what went out
    before = next(s for s in states if s["phase"] == "refill")
    after = next(s for s in states if s["phase"] == "purging")
    assert before["syringe_ml"] == 0.5 and before["next_refill"]["block"] == 1
    assert before["next_refill"]["need_ml"] == pytest.approx(report["totals"]["liquid_ml"], abs=0.002)
    assert after["syringe_ml"] == pytest.approx(3.0 - 0.1, abs=1e-6)  # the purge's 100 µl
    assert states[-1]["syringe_ml"] == pytest.approx(3.0 - report["totals"]["liquid_ml"], abs=0.002)


def test_the_time_to_the_block_and_what_the_blocks_add(processed):
    path, report = processed
    index = progress.index_file(path)
    start = progress.state_at(index, 0)
    block = index.blocks[0]
    # Cura's own estimate up to the layer the block follows, the block's time once
    assert start["next_block"]["in_s"] == pytest.approx(1977, abs=2)
    assert start["blocks_left_s"] == report["blocks"][0]["seconds"] // 1 or \
        abs(start["blocks_left_s"] - report["blocks"][0]["seconds"]) <= 1
    assert start["remaining_s"] == pytest.approx(6666 + report["blocks"][0]["seconds"], abs=2)
    # twice as slow a printer: twice the time
    assert progress.state_at(index, 0, pace=2.0)["next_block"]["in_s"] == pytest.approx(2 * 1977, abs=3)
    middle = progress.state_at(index, (block.begin + block.end) // 2)
    assert 0 < middle["blocks_left_s"] < start["blocks_left_s"]


def test_a_refill_of_less_than_the_capacity_is_counted(processed):
    path, report = processed
    index = progress.index_file(path)
    end = progress.state_at(index, index.size, loaded={1: 2.5})
    assert end["syringe_ml"] == pytest.approx(2.5 - report["totals"]["liquid_ml"], abs=0.002)


def test_a_stop_mid_block_names_the_cells_left_unfilled(processed):
    path, report = processed
    index = progress.index_file(path)
    block = index.blocks[0]
    ninth = block.cells[9]
    pos = ninth.at + 1  # cell 10 of the block started, not finished
    s = progress.state_at(index, pos)
    assert s["phase"] == "injecting" and s["cell"] == {"id": ninth.id, "k": 10, "of": 49} and s["cells_done"] == 9
    assert progress.unfilled(index, pos) == [c.id for c in block.cells[9:]]
    assert progress.unfilled(index, 0) == [c.id for c in block.cells]


def test_the_layer_reached_and_its_height(processed):
    path, _ = processed
    index = progress.index_file(path)
    s = progress.state_at(index, index.blocks[0].begin)
    assert s["layer"] == 16 and s["z"] == pytest.approx(3.5, abs=1e-6)  # Cura's layer 16 at 0.3 + 16 x 0.2


def test_files_that_cannot_be_followed(tmp_path, processed):
    path, _ = processed
    plain = tmp_path / "plain.gcode"
    plain.write_bytes(open(os.path.join(SAMPLE, "panel.gcode"), "rb").read())
    with pytest.raises(progress.ProgressError, match="no injection blocks"):
        progress.index_file(str(plain))
    data = open(path, "rb").read()
    cut = tmp_path / "cut.gcode"
    cut.write_bytes(data[:data.index(b";MAGNETOPHORETIC END layer")])
    with pytest.raises(progress.ProgressError, match="cut short"):
        progress.index_file(str(cut))
    # marks with numbers that are not numbers are read as nothing, never as NaN in the state
    odd = tmp_path / "odd.gcode"
    odd.write_bytes(data.replace(b"volume_ul=46.4", b"volume_ul=nan", 3).replace(b"initial_ml=0.5", b"initial_ml=inf"))
    index = progress.index_file(str(odd))
    for pos in (0, index.blocks[0].cells[5].at + 1, index.size):
        s = progress.state_at(index, pos, capacity_ml=3.0, initial_ml=0.5)
        assert all(math.isfinite(v) for v in (s["syringe_ml"], s["liquid_used_ml"])), s
