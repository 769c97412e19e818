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
