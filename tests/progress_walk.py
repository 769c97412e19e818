"""An independent walk through a processed file for the live print view's tests: the file read line
by line (its own reading of the marks, not engine.progress's), `state_at` asked at the end of every
line inside the blocks and at each layer outside them, and what the user relies on checked."""

import re

from octoprint_magnetophoretic.engine import progress

#: The order a block's phases come in (refill only in a block that stops for one).
ORDER = {"plastic": 0, "refill": 1, "to_dump": 2, "purging": 3, "injecting": 4, "wiping": 5}


def lines_with_ends(path):
    """(end offset, line) of every line."""
    pos = 0
    with open(path, "rb") as f:
        for raw in f:
            pos += len(raw)
            yield pos, raw.rstrip(b"\r\n").decode("utf-8", "replace")


def walk(path, report, loaded=None):
    """Walk `path` (processed, with `report` its inject_file report); the states seen (dicts)."""
    index = progress.index_file(path)
    blocks = report["blocks"]
    assert len(index.blocks) == len(blocks)
    assert [[c.id for c in b.cells] for b in index.blocks] == [b["cells"] for b in blocks]
    states, last, in_block = [], None, False
    expected_cell, block_no = None, 0
    cells_passed = 0
    for end, line in lines_with_ends(path):
        if line.startswith(";MAGNETOPHORETIC BEGIN layer="):
            in_block, block_no, expected_cell = True, block_no + 1, None
        elif line.startswith(";MAGNETOPHORETIC INJECT"):
            if expected_cell is not None:
                cells_passed += 1
            expected_cell = int(re.search(r"cell=(\d+)", line).group(1))
        elif line.startswith(";MAGNETOPHORETIC NEEDLE_UP"):
            cells_passed += 1 if expected_cell is not None else 0
            expected_cell = None
        if not (in_block or line.startswith((";LAYER", ";TIME_ELAPSED"))):
            continue
        s = progress.state_at(index, end, loaded=loaded)
        if line.startswith(";MAGNETOPHORETIC END layer="):
            in_block = False
        if in_block and not line.startswith(";MAGNETOPHORETIC"):
            # a line that is sent: the state says what the lines up to it do
            assert s["block"] == block_no, (line, s)
            if s["phase"] == "injecting":
                assert s["cell"]["id"] == expected_cell, (line, s)
            assert s["cells_done"] == cells_passed, (line, s)
        if last is not None:
            assert s["cells_done"] >= last["cells_done"] and s["blocks_done"] >= last["blocks_done"]
            assert s["liquid_used_ml"] >= last["liquid_used_ml"] - 1e-9
            if s["block"] is not None and s["block"] == last["block"]:
                assert ORDER[s["phase"]] >= ORDER[last["phase"]], (last["phase"], s["phase"])
            nxt, was = s["next_block"], last["next_block"]
            if nxt and was and nxt["number"] == was["number"] and nxt["in_s"] is not None:
                assert nxt["in_s"] <= was["in_s"], (was, nxt)
            assert s["blocks_left_s"] <= last["blocks_left_s"]
        states.append(s)
        last = s
    final = progress.state_at(index, index.size, loaded=loaded)
    totals = report["totals"]
    assert final["phase"] == "done" and final["blocks_done"] == totals["blocks"]
    assert final["cells_done"] == final["cells"] == totals["cells_injected"]
    assert abs(final["liquid_used_ml"] - totals["liquid_ml"]) < 0.005
    assert final["blocks_left_s"] == 0 and final["next_block"] is None and final["next_refill"] is None
    assert progress.unfilled(index, index.size) == []
    return index, states + [final]
