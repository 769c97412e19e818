"""The bundled Stanford bunny end to end: designed with the defaults, sliced by the real PrusaSlicer
(a curved body: cells open at many layers), processed with both planning strategies and replayed by
the simulator with every invariant of verify.verify_processed."""

import pytest

from verify import body_path, process
from octoprint_magnetophoretic.engine.settings import Settings


@pytest.fixture(scope="module")
def bunny_prusa(prusaslicer, bunny, tmp_path_factory):
    return prusaslicer.slice_models([body_path(bunny)], str(tmp_path_factory.mktemp("ps") / "bunny.gcode"),
                                    retract_lift=0.4)


@pytest.mark.parametrize("strategy", ["highest", "fewest_stops"])
def test_the_bunny_from_prusaslicer_fills_every_injectable_cell(bunny, bunny_prusa, tmp_path, strategy):
    src = bunny_prusa
    settings = Settings.from_mapping({"planning": {"strategy": strategy}})
    report, _ = process(src, bunny, tmp_path, settings)
    totals = report["totals"]
    assert totals["cells_injected"] >= 0.95 * totals["cells"] and totals["blocks"] > 10
    fills = [c["fill"] for c in report["cells"]]
    assert min(fills) >= 0.8 - 1e-6


def test_the_bunny_s_ears_leave_no_room_for_the_eraser(bunny):
    """The paper's named limit of erasing from inside: where the space behind a cell is smaller than
    the 3 mm magnet. On the 60 mm bunny that is mostly its ears (the top of the body; a few more
    lie in the thin rim of its base); the design records
    each cell's answer, and the straight stick reaches fewer cells than there is room behind."""
    from geometry import erase
    from geometry.bundle import load_design

    design = load_design(bunny)
    answers = design.parameters["erase"]["cells"]
    assert len(answers) == len(design.cells)
    top = design.body_bounds[1][2]
    no_room = [c["centre"][2] for c, a in zip(design.cells, answers) if a == erase.NO_ROOM]
    assert len(no_room) >= 5 and sum(z > top - 25.0 for z in no_room) >= 0.6 * len(no_room)
    low = [a for c, a in zip(design.cells, answers) if c["centre"][2] < top / 2.0]
    assert sum(a == erase.NO_ROOM for a in low) <= 0.1 * len(low)
    reached = design.parameters["erase"]["erasable"]
    assert 0 < reached == sum(a is None for a in answers) < len(answers) - len(no_room)


def test_the_bunny_s_shell_is_not_warned_of_where_its_screens_hold(bunny):
    """The default bunny's screens come out within 10 % of the 0.6 mm asked; its offsets stray
    more (0.3-0.4 mm) only the harmless way, a screen thicker in creases, within a lattice step:
    the design says nothing of the shell (it sent every user of the default bunny to a finer grid
    for nothing), and says something of it when a screen is thin (below, on the same figures)."""
    from types import SimpleNamespace

    from geometry.bundle import load_design
    from geometry.design import _warnings

    design = load_design(bunny)
    dev = design.parameters["shell_deviation"]
    assert min(dev["screens"].values()) >= 0.9 * 0.6 and dev["wall"]["max"] > 0.3  # the harmless way
    assert not [w for w in design.warnings if "screen" in w or "offset" in w], design.warnings
    why = {"buried": 0}

    def told(deviation):
        return _warnings(SimpleNamespace(deviation=deviation, overlap=0, grid=1.0), 0.6, why)

    assert any("thinnest screen is 0.43 mm" in w
               for w in told(dict(dev, screens={"outer": dev["screens"]["outer"], "inner": 0.43})))
    # beyond a lattice step (0.8 mm at grid 1.0)
    assert any("strays up to 1.20 mm" in w for w in told(dict(dev, wall=dict(dev["wall"], max=1.2))))
