"""Klipper printers: every end-to-end case processed in the Klipper flavor and replayed by the real
Klipper host (klippy-check) and by the simulator (tests/marlin_sim.py in its Klipper mode); the
panels and the sample in the Marlin flavor too.

The Klipper flavor's files must pass klippy-check with no problem; the Marlin flavor's only with
the Marlin-only commands it names (M302 and M92: Klipper answers "Unknown command" and goes on,
so the syringe would keep the wrong steps)."""

import os

import pytest

from verify import body_path, verify_processed
from geometry.bundle import load_design
from octoprint_magnetophoretic.engine import panel as injector
from octoprint_magnetophoretic.engine import inject_file
from octoprint_magnetophoretic.engine.settings import Settings, SettingsError
from test_engine_e2e import VARIANTS

KLIPPER = Settings({"firmware.flavor": "klipper"})
#: What Klipper reports for the Marlin flavor's blocks, exactly.
MARLIN_ONLY = {'Unknown command:"M302"', 'Unknown command:"M92"'}


def _both(src, design_path, folder, klippy, name, flavors=("klipper", "marlin")):
    """Process `src` in both `flavors`; the Klipper one replayed by the simulator; klippy's
    problems for each: (klipper report, {flavor: problems})."""
    outs, report = {}, None
    for flavor, settings in (("klipper", KLIPPER), ("marlin", Settings())):
        if flavor not in flavors:
            continue
        out = outs[flavor] = os.path.join(str(folder), "%s.%s.gcode" % (name, flavor))
        r = inject_file(src, load_design(design_path), settings, out)
        if flavor == "klipper":
            verify_processed(src, out, design_path, settings, r)
            report = r
    return report, dict(zip(outs, klippy.problems_of(list(outs.values()))))


def _assert_flavors(found, blocks):
    assert found["klipper"] == {}, found["klipper"]
    if "marlin" not in found:
        return
    if blocks:
        assert set(found["marlin"]) == MARLIN_ONLY, found["marlin"]
    else:
        assert found["marlin"] == {}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_cura_panels_run_on_klipper(curaengine, klippy, panel_factory, tmp_path, variant):
    design = panel_factory(shape="square", size=4.0, gap=1.0, depth=3.0, screen=0.6)
    src = curaengine.slice_models([body_path(design)], str(tmp_path / "panel.gcode"), **VARIANTS[variant])
    report, found = _both(src, design, tmp_path, klippy, "panel")
    assert report["totals"]["cells_injected"] == report["totals"]["cells"] == 49
    _assert_flavors(found, report["totals"]["blocks"])


def test_the_sample_runs_on_klipper(klippy, tmp_path):
    from conftest import ROOT

    sample = os.path.join(ROOT, "samples", "panel40")
    report, found = _both(os.path.join(sample, "panel.gcode"), os.path.join(sample, "panel.design.json"), tmp_path,
                          klippy, "sample")
    assert report["totals"]["cells_injected"] == 49
    _assert_flavors(found, 1)


def test_prusaslicer_panel_with_refills_runs_on_klipper(prusaslicer, klippy, panel_factory, tmp_path):
    design = panel_factory(shape="square", size=4.0, gap=1.0, depth=3.0, screen=0.6)
    src = prusaslicer.slice_models([body_path(design)], str(tmp_path / "panel.gcode"), retract_lift=0.6)
    # a syringe loaded with less than the panel needs: the block parks and pauses for a refill
    settings = Settings({"firmware.flavor": "klipper", "syringe.capacity_ml": 3.0, "syringe.initial_ml": 1.0})
    out = str(tmp_path / "refill.gcode")
    report = inject_file(src, load_design(design), settings, out)
    result = verify_processed(src, out, design, settings, report)
    assert report["totals"]["refills"] >= 1 and result.refills == report["totals"]["refills"]
    assert klippy.problems(out) == {}


def test_showcase_designs_run_on_klipper(curaengine, klippy, showcase, tmp_path):
    # (the Klipper flavor only: what the Marlin flavor's blocks do on Klipper, the panels and the
    # sample show; klippy takes 10 s per 10 MB file)
    for name in showcase.names:
        design_path = showcase(name)
        d = load_design(design_path)
        src = curaengine.slice_models([os.path.join(d.folder, d.body_file)], str(tmp_path / ("%s.gcode" % name)))
        report, found = _both(src, design_path, tmp_path, klippy, name, flavors=("klipper",))
        assert report["totals"]["cells_injected"] >= 0.95 * len(d.cells), (name, report["totals"])
        _assert_flavors(found, report["totals"]["blocks"])


def test_the_bunny_runs_on_klipper(prusaslicer, klippy, bunny, tmp_path):
    src = prusaslicer.slice_models([body_path(bunny)], str(tmp_path / "bunny.gcode"), retract_lift=0.4)
    report, found = _both(src, bunny, tmp_path, klippy, "bunny", flavors=("klipper",))
    assert report["totals"]["cells_injected"] >= 0.95 * report["totals"]["cells"]
    _assert_flavors(found, report["totals"]["blocks"])


def test_the_retry_after_a_klippy_crash_gives_the_same_verdict(klippy, tmp_path):
    """After klippy's own crash the file is replayed behind one more comment line: the same
    commands, the same problems (here Marlin's M302 and M92, which Klipper does not know)."""
    path = tmp_path / "few.gcode"
    path.write_text("G28\nM302 P1\nG1 X10 Y10 Z5 F3000\nM92 T1 E100\nG1 X20 F3000\n")
    plain = klippy.problems(str(path))
    assert plain == {'Unknown command:"M302"': 1, 'Unknown command:"M92"': 1}
    assert klippy.verdict(klippy._run_shifted(str(path), 2, 300)) == plain


def test_the_injector_panel_commands_run_on_klipper(klippy, tmp_path):
    """What the panel and the print start / stop send, in the Klipper flavor, after homing."""
    s = KLIPPER
    lines = ["G28", "G1 Z20 F600"]
    lines += injector.mode_on(s) + injector.dispense(s, 50) + injector.dispense(s, -20)
    lines += injector.needle(s, True) + injector.test_inject(s, 10) + injector.needle(s, False)
    lines += injector.mode_off(s) + injector.print_start(s)
    lines += injector.safe_stop(s, needle_down=True, tool=1) + injector.pause(s, True) + injector.resume(s, True)
    assert any(line.startswith("ACTIVATE_EXTRUDER EXTRUDER=extruder1") for line in lines)
    assert any(line.startswith("SET_EXTRUDER_ROTATION_DISTANCE EXTRUDER=extruder1 DISTANCE=") for line in lines)
    assert not any(line.split()[0] in ("M92", "M302", "T1") for line in lines)
    path = tmp_path / "panel.gcode"
    path.write_text("\n".join(lines) + "\n")
    assert klippy.problems(str(path)) == {}


def test_klipper_blocks_say_what_they_do():
    """One block's commands in each flavor (the README lists them)."""
    from octoprint_magnetophoretic.engine.parts import syringe
    from octoprint_magnetophoretic.engine.writer import Writer

    def select_release(settings):
        w = Writer(settings)
        syringe.select(w, settings)
        syringe.release(w, settings, 0)
        return w.lines

    assert select_release(Settings()) == ["T1 S1", "M92 T1 E1081.6", "M302 P1", "M302 P0", "T0 S1"]
    assert select_release(KLIPPER) == ["ACTIVATE_EXTRUDER EXTRUDER=extruder1",
                                       "SET_EXTRUDER_ROTATION_DISTANCE EXTRUDER=extruder1 DISTANCE=2.95858",
                                       "ACTIVATE_EXTRUDER EXTRUDER=extruder"]
    macros = Settings({"firmware.flavor": "klipper", "firmware.klipper_tool_change": "macros"})
    assert select_release(macros)[::2] == ["T1", "T0"]
    # E moves split under Klipper's max_extrude_only_distance
    w = Writer(Settings({"firmware.flavor": "klipper", "firmware.klipper_max_extrude_only": 2.0}))
    w.extrude(5.0, 1.0)
    assert len(w.lines) == 3
    with pytest.raises(SettingsError, match="M0 does not exist in Klipper"):
        Settings({"firmware.flavor": "klipper", "syringe.refill_command": "M0"})
