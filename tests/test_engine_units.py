"""The engine's parts on synthetic states, without a slicer: the state tracker (Marlin semantics),
the clearance field, the planner's order and syringe accounting, and the block writer (every
block hands back the exact state the slicer's next line assumes)."""

import math
import os
import re

import pytest

from marlin_sim import Hardware, Marlin
from octoprint_magnetophoretic.engine import prusa
from octoprint_magnetophoretic.engine.clearance import ClearanceError, Obstacles
from octoprint_magnetophoretic.engine.plan import Block, Plan, PlanError, Target, _blocks, _check_tray, order_cells
from octoprint_magnetophoretic.engine.render import RenderError, num, render_block, split_e
from octoprint_magnetophoretic.engine.scan import Layer
from octoprint_magnetophoretic.engine.settings import Settings, SettingsError
from octoprint_magnetophoretic.engine.state import State, Tracker


def _track(lines, state=None):
    t = Tracker(state)
    for line in lines:
        t.feed(line)
    return t.state


# -- the tracker ------------------------------------------------------------------------------

def test_tracker_follows_relative_and_absolute_moves():
    s = _track(["G28", "G90", "G1 X10 Y20 Z0.3 F3000", "G91", "G1 X5 Y-2 Z0.2", "G90", "G1 X1"])
    assert (s.x, s.y, s.z, s.f) == (1.0, 18.0, 0.5, 3000.0)


def test_bare_g92_changes_nothing_as_in_marlin_2():
    # Marlin 2.0's G92.cpp sets only the axes given with a value
    s = _track(["G1 X10 Y20 Z5 E7", "G92"])
    assert (s.x, s.y, s.z, s.e) == (10.0, 20.0, 5.0, 7.0)
    s = _track(["G1 X10 Y20 Z5 E7", "G92 E0"])
    assert (s.x, s.y, s.z, s.e) == (10.0, 20.0, 5.0, 0.0)


def test_homing_makes_the_position_unknown():
    s = _track(["G1 X10 Y20 Z5", "G28 Z"])
    assert (s.x, s.y, s.z) == (10.0, 20.0, None)


def test_tracker_counts_manual_retraction_in_both_e_modes():
    s = _track(["M82", "G1 X1 Y1 Z0.2 E5", "G1 E4.2"])        # absolute: 0.8 mm back
    assert math.isclose(s.retracted, 0.8)
    s = _track(["M83", "G1 X1 Y1 Z0.2 E1", "G1 E-0.5", "G1 E-0.3", "G1 E0.2"])
    assert math.isclose(s.retracted, 0.6) and not s.absolute_e
    s = _track(["M83", "G1 X1 Y1 Z0.2 E1", "G1 E-0.5", "G1 X2 Y2 E0.5"])  # an extruding move primes
    assert s.retracted == 0.0


def test_tracker_follows_firmware_retraction_tools_and_modes():
    s = _track(["G10", "T1", "M83"])
    assert s.fw_retracted and s.tool == 1 and not s.absolute_e and s.absolute_xyz
    s = _track(["G10", "G11", "G91"])
    assert not s.fw_retracted and not s.absolute_xyz and not s.absolute_e


# -- clearance --------------------------------------------------------------------------------

FIELD = Obstacles(footprint=(50.0, 50.0, 100.0, 100.0), top=10.0, tray=(120.0, 50.0, 140.0, 70.0), tray_top=4.0)


def test_clearance_refuses_a_move_through_the_print_and_allows_one_above():
    with pytest.raises(ClearanceError, match="below the print"):
        FIELD.check("t", (0.0, 75.0, 9.0), (200.0, 75.0, 9.0), "nozzle")
    FIELD.check("t", (0.0, 75.0, 10.5), (200.0, 75.0, 10.5), "nozzle")
    # descending diagonally: still above where it enters the footprint's margin, below later
    with pytest.raises(ClearanceError):
        FIELD.check("t", (40.0, 75.0, 11.0), (60.0, 75.0, 5.0), "needle tip")
    FIELD.check("t", (40.0, 75.0, 11.0), (45.0, 75.0, 10.5), "needle tip")


def test_the_tray_cavity_is_only_as_high_as_the_tray():
    assert FIELD.height(130.0, 60.0) == 4.0 and FIELD.height(75.0, 75.0) == 10.0 and FIELD.height(0.0, 0.0) == 0.0
    FIELD.check("t", (130.0, 60.0, 20.0), (130.0, 60.0, 4.5), "needle tip")
    with pytest.raises(ClearanceError):
        FIELD.check("t", (130.0, 60.0, 20.0), (130.0, 60.0, 3.0), "needle tip")


# -- planning ---------------------------------------------------------------------------------

def _target(i, x, y, volume=50.0, layer=0, z=5.0):
    return Target(i, x, y, z, volume, layer, 4.0, 1.0, 0.2)


def test_order_cells_is_a_short_permutation():
    import random

    rng = random.Random(3)
    cells = [_target(i, rng.uniform(0, 100), rng.uniform(0, 100)) for i in range(40)]
    route = order_cells(cells, (0.0, 0.0))
    assert sorted(c.id for c in route) == list(range(40))

    def length(order):
        pts = [(0.0, 0.0)] + [(c.x, c.y) for c in order]
        return sum(math.dist(a, b) for a, b in zip(pts, pts[1:]))

    assert length(route) <= length(sorted(cells, key=lambda c: c.id))
    in_line = [_target(i, x, 0.0) for i, x in enumerate([30.0, 10.0, 20.0, 40.0])]
    assert [c.x for c in order_cells(in_line, (0.0, 0.0))] == [10.0, 20.0, 30.0, 40.0]
    # where the head goes next is part of the tour: two cells on a line, the next place beyond the
    # first cell from the start, are visited far one first
    pair = [_target(0, 10.0, 0.0), _target(1, -10.0, 0.0)]
    assert [c.id for c in order_cells(pair, (0.0, 0.0))] in ([0, 1], [1, 0])
    assert [c.id for c in order_cells(pair, (0.0, 0.0), end=(100.0, 0.0))] == [1, 0]
    assert [c.id for c in order_cells(pair, (0.0, 0.0), end=(-100.0, 0.0))] == [0, 1]
    closed = order_cells(cells, (0.0, 0.0), end=(0.0, 0.0))
    assert sorted(c.id for c in closed) == list(range(40))
    loop = lambda order: length(order) + math.dist((order[-1].x, order[-1].y), (0.0, 0.0))  # noqa: E731
    assert loop(closed) <= loop(route) + 1e-9


@pytest.mark.parametrize("mount", ["gantry", "bed"])
def test_the_brush_is_reached_as_it_is_mounted(mount):
    """On the X gantry (the paper's) the brush rises with the nozzle: the nozzle wipes across it
    along X at its travel height, never going down; on the bed the nozzle goes down to brush.z and
    wipes along Y. The Marlin replay checks the liquid either way."""
    s = Settings({"brush.mount": mount})
    state = STATES["absolute E"]
    lines, _ = render_block(_block([_target(7, 100.0, 100.0, 60.0, z=5.8)]), state, _plan(), s)
    tracker = Tracker(state)
    at_brush, strokes, lowest = [], 2 * s["brush.wipes"], state.z
    for line in lines:
        tracker.feed(line)
        lowest = min(lowest, tracker.state.z)
        if "filament purge" in line:
            at_brush.append((tracker.state.x, tracker.state.y, tracker.state.z))
        elif at_brush and strokes and line.startswith("G0"):
            at_brush.append((tracker.state.x, tracker.state.y, tracker.state.z))
            strokes -= 1
    xs, ys, zs = ({round(p[k], 3) for p in at_brush} for k in range(3))
    half = s["brush.wipe_length"] / 2.0
    if mount == "gantry":
        assert len(zs) == 1 and min(zs) > state.z, zs  # above the print, where the block travels
        assert xs == {s["brush.x"], s["brush.x"] - half, s["brush.x"] + half} and ys == {s["brush.y"]}
    else:
        assert zs == {s["brush.z"]}
        assert ys == {s["brush.y"], s["brush.y"] - half, s["brush.y"] + half} and xs == {s["brush.x"]}
    # the nozzle never goes below the print's layer on the gantry; on the bed it goes down to the brush
    assert lowest == (s["brush.z"] if mount == "bed" else state.z)


class _Scan:
    def __init__(self, n):
        self.layers = [Layer(index=i, number=i, group=0, end=0, top=0.2 * (i + 1)) for i in range(n)]


def test_blocks_refill_before_the_syringe_would_pass_its_reserve():
    s = Settings({"syringe.capacity_ml": 1.0, "syringe.initial_ml": 1.0, "syringe.reserve_ml": 0.1,
                  "syringe.purge_ul": 100.0})
    targets = [_target(i, 10.0 * i, 0.0, volume=300.0, layer=i) for i in range(4)]  # 400 µl per block
    blocks = _blocks(_Scan(5), targets, (0.0, 0.0), s)
    assert [b.refill for b in blocks] == [False, False, True, False]
    assert [b.syringe_before for b in blocks] == [1000.0, 600.0, 1000.0, 600.0]
    assert all(b.liquid == 400.0 for b in blocks)
    with pytest.raises(PlanError, match="more than the syringe holds"):
        _blocks(_Scan(2), [_target(0, 0, 0, volume=950.0)], (0.0, 0.0), s)


def test_a_tray_that_would_overflow_is_refused():
    dump = {"min": [0.0, 0.0, 0.0], "max": [10.0, 10.0, 5.0]}   # 100 mm² cavity
    layer = Layer(index=0, number=3, group=0, end=0)
    early = [Block(layer=layer, top=0.5, cells=[], liquid=0.0, refill=False, syringe_before=0.0, purge=40.0)] * 2
    s = Settings()
    _check_tray(early[:1], dump, (0.0, 0.0, 0.0), s)          # 40 µl under a 50 µl rim
    with pytest.raises(PlanError, match="overflow"):
        _check_tray(early, dump, (0.0, 0.0, 0.0), s)          # 80 µl


@pytest.fixture(params=["compiled", "regex"])
def moves_reader(request, monkeypatch):
    """Each test with the C reader of the moves (engine._moves) and with its fallback."""
    if request.param == "compiled":
        if prusa._moves is None:
            if os.environ.get("CI"):
                pytest.fail("octoprint_magnetophoretic.engine._moves was not built (setup.py compiles it)")
            pytest.skip("octoprint_magnetophoretic.engine._moves is not built")
    else:
        monkeypatch.setattr(prusa, "_moves", None)
    return request.param


def test_a_layers_moves_are_timed_at_their_feed_rates(moves_reader):
    """PrusaSlicer without M73: a layer's moves timed at their feed rates (the bare feed lines and
    a travel's own), what PrusaSlicer's estimate of the print is shared out by; numbers that do
    not read give no time, and then the layers no clock, rather than an error or a wrong wait."""
    layer = (b"\n;LAYER_CHANGE\n;Z:0.4\nG1 Z.4 F720\nG1 X0 Y0 F6000\nG1 F1200\nG1 X3 Y4 E.2\n"
             b"G1 X3 Y10 E.4 ; wall F9\nG1 E-.8 F2100\nG1 X3 Y70 F3600\n")
    # 5 + 6 mm at 1200 mm/min, 60 mm at 3600 mm/min (a feed in a comment is none, an E-only one
    # no XY move's)
    took = 11.0 / 20.0 + 1.0
    assert prusa.moves_seconds(layer) == pytest.approx(took)
    assert prusa.moves_seconds(layer, piece=8) == pytest.approx(took)  # a huge layer, in pieces
    assert prusa.moves_seconds(layer.replace(b"G1 X3 Y70", b"G0 X3 Y70")) == pytest.approx(took)
    assert prusa.moves_seconds(layer.replace(b"\n", b"\r\n")) == pytest.approx(took)
    back = (5.0 + 72 ** 0.5) / 20.0 + 3636 ** 0.5 / 60.0  # via X-3 Y10
    assert prusa.moves_seconds(layer.replace(b"X3 Y10", b"X-3 Y10")) == pytest.approx(back)
    assert prusa.moves_seconds(layer.replace(b"X3 Y70 F3600", b"X3 Y70 F0")) == pytest.approx(11.0 / 20.0)
    assert prusa.moves_seconds(b"\n;LAYER_CHANGE\n;Z:0.4\n") == 0.0
    for broken in (b"X3.1.2 Y4", b"X. Y4", b"X3 Y4 F1.2.3", b"X3 Y4 F."):
        assert prusa.moves_seconds(layer.replace(b"X3 Y4", broken)) is None, broken
    assert prusa.moves_seconds(layer.replace(b"G1 F1200", b"G1 F.")) is None


def test_the_slicers_estimate_is_shared_out_by_the_moves():
    # the estimate it shares out: PrusaSlicer's words; absurd digit runs are no duration, not an error
    assert prusa.duration_seconds(b"1d 2h 3m 4s") == 93784.0 and prusa.duration_seconds(b"0s") is None
    assert prusa.duration_seconds(b"9" * 500 + b"d") is None and prusa.duration_seconds(b"9" * 5000 + b"d") is None
    layers = [Layer(index=i, number=i, group=0, end=0) for i in range(3)]
    for layer_, took in zip(layers, (10.0, None, 30.0)):
        layer_.moves_s = took
    prusa.fill_clock(layers, 80.0)
    assert [layer_.clock for layer_ in layers] == [20.0, 20.0, 80.0]
    for layer_ in layers:
        layer_.clock, layer_.moves_s = None, None
    prusa.fill_clock(layers, 80.0)
    assert [layer_.clock for layer_ in layers] == [None, None, None]
    # with M73 lines, a short layer without one keeps the clock before it
    for layer_, clock in zip(layers, (None, -600.0, None)):
        layer_.clock = clock
    prusa.fill_clock(layers, None)
    assert [layer_.clock for layer_ in layers] == [-600.0, -600.0, -600.0]


def test_the_purge_grows_with_the_time_the_needle_waited():
    """syringe.purge_mode idle: the first block and one after a refill purge in full; the others
    purge the full amount scaled by the wait since the block before (the slicer's clock), at least
    the smallest purge; without the slicer's clock, and in fixed mode, every purge is full."""
    base = {"syringe.capacity_ml": 1.0, "syringe.initial_ml": 1.0, "syringe.reserve_ml": 0.1,
            "syringe.purge_ul": 100.0, "syringe.purge_min_ul": 30.0, "syringe.purge_full_after_s": 900.0}
    s = Settings(base)
    scan = _Scan(6)
    for layer, clock in zip(scan.layers, (60.0, 120.0, 570.0, 2000.0, 2060.0, 2960.0)):
        layer.clock = clock
    targets = [_target(i, 10.0 * i, 0.0, volume=150.0, layer=i) for i in range(6)]
    blocks = _blocks(scan, targets, (0.0, 0.0), s)
    # waits: -, 60 s, 450 s, 1430 s, 60 s, 900 s; the syringe refills before the fifth block
    assert [b.refill for b in blocks] == [False, False, False, False, True, False]
    assert [round(b.purge, 3) for b in blocks] == [100.0, 30.0, 50.0, 100.0, 100.0, 100.0]
    assert [b.liquid for b in blocks] == [b.purge + 150.0 for b in blocks]
    # the syringe is counted with what each block really takes
    assert blocks[1].syringe_before == 1000.0 - 250.0 and blocks[2].syringe_before == 750.0 - 180.0
    fixed = _blocks(scan, targets, (0.0, 0.0), Settings(dict(base, **{"syringe.purge_mode": "fixed"})))
    assert all(b.purge == 100.0 for b in fixed)
    for layer in scan.layers:
        layer.clock = None
    assert all(b.purge == 100.0 for b in _blocks(scan, targets, (0.0, 0.0), s))
    with pytest.raises(SettingsError, match="purge_min_ul"):
        Settings({"syringe.purge_min_ul": 120.0})


# -- the block writer -------------------------------------------------------------------------

def _plan():
    return Plan(blocks=[], targets=[], skipped=[], registration=None, footprint=(80.0, 80.0, 140.0, 140.0),
                dump_tip=(150.0, 100.0), tray=(145.0, 95.0, 155.0, 105.0), tray_top=3.0)


def _block(cells, refill=False, top=6.0):
    layer = Layer(index=4, number=29, group=0, end=0, top=top)
    liquid = 100.0 + sum(c.volume for c in cells)
    return Block(layer=layer, top=top, cells=cells, liquid=liquid, refill=refill, syringe_before=30000.0)


STATES = {
    "absolute E": State(x=100.0, y=110.0, z=6.0, e=1234.56789, f=1800.0),
    "relative E": State(x=100.0, y=110.0, z=6.0, e=0.0, f=2400.0, absolute_e=False),
    "manual retraction": State(x=120.0, y=90.0, z=6.2, e=88.1, f=2700.0, retracted=0.8),
    "firmware retraction": State(x=100.0, y=110.0, z=6.0, e=50.0, f=1500.0, fw_retracted=True),
    "relative XYZ": State(x=100.0, y=110.0, z=6.0, e=0.0, f=1200.0, absolute_xyz=False, absolute_e=False),
}


@pytest.mark.parametrize("skip", [0.0, 1000.0], ids=["wiped", "brush skipped"])
@pytest.mark.parametrize("name", sorted(STATES))
def test_a_block_restores_the_state_the_next_line_assumes(name, skip):
    """Whatever the slicer left (E modes, its retraction, relative moves), a block hands it back;
    with the brush (the paper's) or without (brush.skip_below_s over the block's time: the
    filament goes back where it was, no trip to the brush)."""
    state = STATES[name]
    s = Settings({"brush.skip_below_s": skip})
    cells = [_target(7, 100.0, 100.0, 60.0, z=5.8), _target(8, 110.0, 120.0, 45.5, z=5.8)]
    lines, seconds = render_block(_block(cells), state, _plan(), s)
    at_brush = [line for line in lines if line.startswith("G0") and " X%s" % num(s["brush.x"]) in line]
    assert bool(at_brush) == (not skip)
    after = _track(lines, state)
    for field in ("x", "y", "z", "f", "absolute_xyz", "absolute_e", "tool", "fw_retracted"):
        assert getattr(after, field) == getattr(state, field), field
    assert math.isclose(after.e, state.e, abs_tol=1e-5) if state.absolute_e else True
    assert seconds > 0
    # the independent Marlin replay: the filament ends where the slicer left it, each cell got
    # its volume, the needle is up again
    sim = Marlin(Hardware(tip_offset=(s["injector.tip_offset_x"], s["injector.tip_offset_y"])))
    sim.pos = [state.x, state.y, state.z]
    sim.e, sim.f, sim.abs_xyz, sim.abs_e = state.e, state.f, state.absolute_xyz, state.absolute_e
    sim.prime_max = state.retracted  # the slicer retracted this much from its furthest point
    if state.fw_retracted:
        sim.feed("G10")
    sim.dump_zone = (145.0, 95.0, 155.0, 105.0)
    before = sim.snapshot()
    result = sim.run(lines)
    if not state.absolute_e:
        before.pop("e")  # relative E: the next line does not depend on the logical E
    assert {k: v for k, v in sim.snapshot().items() if k in before} == before
    assert not sim.needle_down and not sim.in_block
    assert {k: round(v.volume, 2) for k, v in result.injected.items()} == {7: 60.0, 8: 45.5}


def test_a_refill_block_parks_and_pauses_with_the_command():
    s = Settings({"syringe.refill_command": "M600"})
    lines, _ = render_block(_block([_target(1, 100.0, 100.0, z=5.8)], refill=True), STATES["absolute E"], _plan(), s)
    park = "G0 X%s Y%s" % (num(s["syringe.park_x"]), num(s["syringe.park_y"]))
    at = [i for i, line in enumerate(lines) if line.startswith(park)]
    assert at and lines[at[0] + 2] == "M600" and any(line.startswith(";MAGNETOPHORETIC REFILL") for line in lines)
    assert at[0] < next(i for i, line in enumerate(lines) if line.startswith("T1"))


def test_long_e_moves_are_split_under_the_firmware_limit():
    assert split_e(0.0, 10.0) == []
    pieces = split_e(25.0, 10.0)
    assert len(pieces) == 3 and math.isclose(sum(pieces), 25.0) and max(pieces) <= 10.0
    s = Settings({"marlin.extrude_maxlength": 1.0})  # E units: one ml of liquid with M92 per tool
    lines, _ = render_block(_block([_target(1, 100.0, 100.0, 2500.0, z=5.8)]), STATES["absolute E"], _plan(), s)
    e_moves = [float(m) for m in re.findall(r"^G1 E(-?[\d.]+)", "\n".join(lines), re.M)]
    assert max(abs(v) for v in e_moves) <= 1.0 + 1e-9
    start = next(i for i, line in enumerate(lines) if line.startswith(";MAGNETOPHORETIC INJECT cell=1"))
    push = []
    for line in lines[start + 3:]:  # after the marker and the moves over and down to the cell
        if not line.startswith("G1 E") or float(line.split()[1][1:]) < 0:
            break
        push.append(float(line.split()[1][1:]))
    assert len(push) == 3 and math.isclose(sum(push), 2.5 + s["syringe.retract_ul"] / 1000.0)


def test_the_writer_refuses_what_it_cannot_write_safely():
    cell = [_target(1, 100.0, 100.0, z=5.8)]
    with pytest.raises(RenderError, match="unknown"):
        render_block(_block(cell), State(x=None, y=110.0, z=6.0), _plan(), Settings())
    with pytest.raises(RenderError, match="outside the printer's volume"):
        render_block(_block(cell), STATES["absolute E"], _plan(), Settings({"brush.x": 300.0}))
    with pytest.raises(RenderError, match="homes an axis"):
        render_block(_block(cell), STATES["absolute E"], _plan(), Settings({"injector.fork_down": "G28 X"}))
    with pytest.raises(RenderError, match="below the print"):
        # a fork move that dips into the print with the head over it
        render_block(_block(cell), STATES["absolute E"], _plan(), Settings({"injector.fork_down": "G0 Z1"}))
    for bad in (float("nan"), float("inf")):
        with pytest.raises(RenderError):
            num(bad)
    assert num(-0.0) == "0" and num(1.5) == "1.5"


# -- one set of parts for blocks, the panel and the estimate --------------------------------------

def test_the_panel_injects_with_the_lines_a_block_uses():
    from octoprint_magnetophoretic.engine import panel as injector

    s = Settings()
    lines, _ = render_block(_block([_target(3, 100.0, 100.0, 45.5, z=5.8)]), STATES["absolute E"], _plan(), s)
    start = next(i for i, line in enumerate(lines) if line.startswith(";MAGNETOPHORETIC INJECT cell=3"))
    panel = injector.test_inject(s, 45.5)
    assert lines[start + 3:start + 3 + len(panel)] == panel


def test_the_estimate_runs_the_block_phases_and_is_close_to_the_written_time(tmp_path):
    import os

    from geometry.bundle import load_design
    from octoprint_magnetophoretic.engine import estimate, inject_file

    sample = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "samples", "panel40")
    design = load_design(os.path.join(sample, "panel.design.json"))
    report = inject_file(os.path.join(sample, "panel.gcode"), design, Settings(), str(tmp_path / "out.gcode"))
    cells = report["cells"]
    guess = estimate.added_seconds([c["z"] for c in cells], [c["volume_ul"] for c in cells], 0.2, Settings(),
                                   xy=[(c["x"], c["y"]) for c in cells])
    real = report["totals"]["added_time_s"]
    assert abs(guess - real) <= 0.05 * real, (guess, real)
    # every block costs its fixed phases: twice the wipes cost more
    more = estimate.added_seconds([5.0], [50.0], 0.2, Settings({"brush.wipes": 6}))
    assert more > estimate.added_seconds([5.0], [50.0], 0.2, Settings({"brush.wipes": 3}))


def test_fewest_stops_is_optimal_and_keeps_stops_high():
    """The greedy choice over windows (intervals of layers) against every set of stops, on random
    windows: never more stops than the best, every cell inside its window, and a stop at the top of
    the window that opened it."""
    import itertools
    import random

    from geometry.injection import Injection
    from octoprint_magnetophoretic.engine.plan import fewest_stops

    rng = random.Random(5)
    for _ in range(200):
        windows = {}
        for cid in range(rng.randint(1, 7)):
            top = rng.randint(0, 11)
            bottom = rng.randint(max(0, top - 4), top)
            windows[cid] = [Injection(k, 0.0, 0.0, 0.2 * k, 1.0, 3.0, 1.0) for k in range(top, bottom - 1, -1)]
        chosen = fewest_stops(windows)
        assert set(chosen) == set(windows)
        for cid, inj in chosen.items():
            assert windows[cid][-1].layer <= inj.layer <= windows[cid][0].layer
        stops = {inj.layer for inj in chosen.values()}
        best = next(n for n in range(1, 8) for combo in itertools.combinations(range(12), n)
                    if all(any(w[-1].layer <= k <= w[0].layer for k in combo) for w in windows.values()))
        assert len(stops) == best
        assert all(any(w[0].layer == k for w in windows.values()) for k in stops)



FORK_CHECK = r"""
import os, sys
sys.path.insert(0, %(root)r)
from octoprint_magnetophoretic.engine import forked

def part(p):
    if p == "die" and os.getpid() != parent:
        os._exit(3)  # a child that dies: its part is done again here
    if p == "boom":
        raise ValueError("boom")
    return p, os.getpid()

parent = os.getpid()
assert forked.workers() >= 2, forked.workers()
got = forked.fork_map(part, [1, 2, 3])
assert [g[0] for g in got] == [1, 2, 3]
assert got[0][1] == parent and parent not in (got[1][1], got[2][1])  # the others ran in children
assert forked.fork_map(part, [1, "die"]) == [(1, parent), ("die", parent)]
for parts in (["boom", 2], [1, "boom"]):  # failing here, or in a child and again here
    try:
        forked.fork_map(part, parts)
    except ValueError as exc:
        assert str(exc) == "boom"
    else:
        raise AssertionError("no error")
try:
    os.waitpid(-1, os.WNOHANG)
except ChildProcessError:
    pass  # no child left behind
else:
    raise AssertionError("a child is left")

# the cell search dealt out to processes plans as one process does
from geometry.bundle import load_design
from octoprint_magnetophoretic.engine import plan as planning
from octoprint_magnetophoretic.engine.scan import scan_file
from octoprint_magnetophoretic.engine.settings import Settings
sample = os.path.join(%(root)r, "samples", "panel40")
scan = scan_file(os.path.join(sample, "panel.gcode"))
settings = Settings.from_mapping({"planning": {"strategy": "fewest_stops"}})
plans = []
for least in (1, 10 ** 9):
    planning.SEARCH_PARALLEL_MIN = least
    plans.append(planning.make_plan(scan, load_design(os.path.join(sample, "panel.design.json")), settings))
assert plans[0].targets == plans[1].targets and len(plans[0].targets) == 49
assert [len(b.cells) for b in plans[0].blocks] == [len(b.cells) for b in plans[1].blocks]
print("ok")
"""


def test_fork_map_splits_work_survives_failing_children_and_plans_alike():
    """In a fresh interpreter (forking needs a process without other threads, which a test run
    is not always): parts in children, a dead child's part redone here, errors raised here, no
    child left; the forked cell search gives the same plan as one process."""
    import os
    import subprocess
    import sys

    if (os.cpu_count() or 1) < 2:
        pytest.skip("one core: fork_map runs everything in one process (its own rule)")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    proc = subprocess.run([sys.executable, "-c", FORK_CHECK % {"root": root}], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, timeout=300)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-3000:]


def test_the_shake_to_erase_mixture_is_weighed_out_at_its_own_ratio():
    """`syringe.mixture: shake` weighs out the paper's 20:20:40:1 (thinner: the powder spreads
    again when shaken) instead of 25:35:40:1, in the editor's figures as in a processed file's."""
    from octoprint_magnetophoretic.engine import mixture
    from octoprint_magnetophoretic.engine.estimate import figures

    hold, shake = mixture.grams(10.0), mixture.grams(10.0, "shake")
    assert hold["talc"] / hold["mineral_oil"] == pytest.approx(35 / 25)
    assert shake["talc"] / shake["mineral_oil"] == pytest.approx(1.0)
    assert shake["iron_powder"] / shake["dye"] == pytest.approx(40.0)
    # a larger share of iron by weight: a ml of the thinner liquid weighs more
    assert shake["total"] > hold["total"]
    tops, volumes = [1.0, 1.0, 3.0], [50.0, 60.0, 70.0]
    default = figures(tops, volumes, 0.2, Settings())
    thin = figures(tops, volumes, 0.2, Settings.from_mapping({"syringe.mixture": "shake"}))
    assert (default["mixture"], default["mixture_ratio"]) == ("hold", "25:35:40:1")
    assert (thin["mixture"], thin["mixture_ratio"]) == ("shake", "20:20:40:1")
    assert thin["mixture_g"]["talc"] == pytest.approx(thin["mixture_g"]["mineral_oil"], abs=0.15)
    with pytest.raises(SettingsError):
        Settings.from_mapping({"syringe.mixture": "water"})
