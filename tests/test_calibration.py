"""The calibration's G-code and arithmetic (engine.calibration), without a printer: what it reads
of firmware answers, what a weighing gives, where a jog may go, and the calibration prints and
dips replayed by the Marlin simulator and, in the Klipper flavor, by the real Klipper host."""

import math
import re

import pytest

import klipper
from marlin_sim import Hardware, Marlin
from octoprint_magnetophoretic.engine import calibration as cal
from octoprint_magnetophoretic.engine.settings import Settings

MARLIN_ANSWERS = [
    "FIRMWARE_NAME:Marlin 2.0.7 (Oct 12 2020) SOURCE_CODE_URL:github.com/MarlinFirmware/Marlin PROTOCOL_VERSION:1.0 "
    "MACHINE_TYPE:Ender-3 Pro EXTRUDER_COUNT:2 UUID:cede2a2f",
    "Cap:EEPROM:1",
    "echo:; Steps per unit:",
    "echo: M92 X80.00 Y80.00 Z400.00 I80.00 J80.00 E93.00 ; extra axes",
    "echo: M92 T1 E1081.60",
    "echo:; Maximum feedrates (units/s):",
    "echo:  M203 X500.00 Y500.00 Z5.00 E25.00",
    "echo:; Maximum Acceleration (units/s2):",
    "echo:  M201 X500.00 Y500.00 Z100.00 E5000.00",
    "echo:; Acceleration (units/s2): P<print_accel> R<retract_accel> T<travel_accel>",
    "echo:  M204 P500.00 R500.00 T500.00",
    "echo:Cold extrudes are disabled (min temp 170C)",
    "ok",
]


def test_marlin_answers_are_read_with_extra_axes_and_per_tool_steps():
    fw = cal.read_firmware(MARLIN_ANSWERS)
    assert fw.flavor == "marlin" and fw.name.startswith("Marlin 2.0.7") and fw.extruders == 2
    assert fw.steps == {None: 93.0, 1: 1081.6} and fw.cold_extrusion == "disabled"
    findings = {f.what: f for f in cal.firmware_findings(fw, Settings(), profile_extruders=2)}
    assert all(f.ok for f in findings.values()), [f.text for f in findings.values() if not f.ok]
    # the stock Ender 3 Pro's limits are the defaults; the blocks' 8 mm/s Z is named as capped
    assert cal.firmware_limits(fw) == {"firmware.max_speed_xy": 500.0, "firmware.max_speed_z": 5.0,
                                       "firmware.max_speed_e": 25.0, "firmware.acceleration": 500.0,
                                       "firmware.z_acceleration": 100.0, "firmware.e_acceleration": 500.0}
    assert "5 mm/s at most" in findings["z_speed"].text


def test_other_motion_limits_are_named_and_time_the_blocks():
    """A faster printer's M503 limits differ from the settings: the finding says so, and with them
    a block's time is shorter (the same G-code: the limits only count the time)."""
    from octoprint_magnetophoretic.engine.writer import Writer

    fw = cal.read_firmware(["FIRMWARE_NAME:Marlin 2.1.2 EXTRUDER_COUNT:2", "echo:  M203 X300 Y300 Z12 E120",
                            "echo:  M203 T1 E2", "echo:  M201 X3000 Y2000 Z200 E10000", "echo:  M204 P1500 R1500 T2500"])
    limits = cal.firmware_limits(fw)
    assert limits == {"firmware.max_speed_xy": 300.0, "firmware.max_speed_z": 12.0, "firmware.max_speed_e": 120.0,
                      "firmware.acceleration": 2000.0, "firmware.z_acceleration": 200.0,
                      "firmware.e_acceleration": 1500.0}
    bad = {f.what: f for f in cal.firmware_findings(fw, Settings(), profile_extruders=2) if not f.ok}
    assert "limits" in bad and "Z 12 mm/s" in bad["limits"].text and bad["limits"].change.startswith("settings:")

    def lift(settings):
        w = Writer(settings, x=10.0, y=10.0, z=1.0)
        w.move(z=31.0, speed=8.0)       # asked 8 mm/s: the stock firmware makes 5
        w.move(x=210.0, speed=100.0)
        return w.lines, w.seconds
    stock_lines, stock = lift(Settings())
    fast_lines, fast = lift(Settings(limits))
    assert stock_lines == fast_lines
    # 30 mm at 5 mm/s (+ its ramps at 100 mm/s²) and 200 mm at 100 mm/s (+ ramps at 500 mm/s²)
    assert stock == pytest.approx(30 / 5 + 5 / 100 + 200 / 100 + 100 / 500)
    assert fast == pytest.approx(30 / 8 + 8 / 200 + 200 / 100 + 100 / 2000)
    assert "E alone 1500 mm/s²" in bad["limits"].text

    def retract(settings):  # a move of the extruder alone: at the retract acceleration (M204 R)
        w = Writer(settings, x=10.0, y=10.0, z=1.0)
        w.extrude(-6.0, 25.0)
        return w.seconds
    # 6 mm at 25 mm/s: too short to reach it at 100 mm/s² (a triangle), reached at 1500
    assert retract(Settings({"firmware.e_acceleration": 100.0})) == pytest.approx(2 * math.sqrt(6 / 100))
    assert retract(Settings(limits)) == pytest.approx(6 / 25 + 25 / 1500)


def test_each_mismatch_says_what_to_change_and_where():
    fw = cal.read_firmware(["FIRMWARE_NAME:Marlin 2.1.2 EXTRUDER_COUNT:1", "echo: M92 X80 Y80 Z400 E93", "ok"])
    bad = {f.what: f for f in cal.firmware_findings(fw, Settings(), profile_extruders=1) if not f.ok}
    assert set(bad) == {"extruders", "profile", "steps", "cold"}
    assert bad["extruders"].change.startswith("printer:") and bad["profile"].change.startswith("settings:")
    assert "DISTINCT_E_FACTORS" in bad["steps"].change
    klip = cal.read_firmware(["FIRMWARE_NAME:Klipper FIRMWARE_VERSION:v0.12.0-166"])
    assert klip.flavor == "klipper" and "v0.12.0" in klip.name
    wrong = {f.what: f for f in cal.firmware_findings(klip, Settings(), profile_extruders=2)}
    assert not wrong["firmware"].ok and "Klipper" in wrong["firmware"].change
    assert cal.read_firmware(["<b>junk</b>", "ok"]).flavor == ""


def test_klippers_own_limits_are_read_from_the_real_klippy_and_offered(klippy, tmp_path):
    """On Klipper the firmware check asks SET_VELOCITY_LIMIT (it has no M503): the real klippy's
    answer over its terminal gives printer.cfg's toolhead limits, offered to Save where they differ;
    Z's and the extruders', which Klipper tells no G-code, are named for the user to type."""
    text = open(klippy.CONFIG, encoding="utf-8").read()
    config = tmp_path / "printer.cfg"
    config.write_text(re.sub(r"(?m)^max_velocity: .*$", "max_velocity: 250",
                             re.sub(r"(?m)^max_accel: .*$", "max_accel: 1800", text)), encoding="utf-8")
    with klippy.Host(tmp_path, str(config)) as host:
        lines = [line for command in cal.ASK["klipper"] for line in host.ask(command)]
    fw = cal.read_firmware(lines)
    assert fw.flavor == "klipper", lines
    assert cal.firmware_limits(fw) == {"firmware.max_speed_xy": 250.0, "firmware.acceleration": 1800.0}
    s = Settings({"firmware.flavor": "klipper"})
    assert cal.limits_to_save(fw, s) == {"firmware.max_speed_xy": 250.0, "firmware.acceleration": 1800.0}
    found = {f.what: f for f in cal.firmware_findings(fw, s, profile_extruders=2)}
    assert found["firmware"].ok and not found["limits"].ok and found["limits"].change.startswith("settings:")
    assert "250 mm/s, 1800 mm/s²" in found["limits"].text and "max_z_velocity" in found["limits"].text
    saved = Settings({"firmware.flavor": "klipper", "firmware.max_speed_xy": 250.0, "firmware.acceleration": 1800.0})
    assert cal.limits_to_save(fw, saved) == {}
    assert {f.what: f for f in cal.firmware_findings(fw, saved, profile_extruders=2)}["limits"].ok
    # a Marlin printer checked with the Klipper flavor set: the flavor is what to change; what was
    # not asked (M503's steps, M302) is not reported missing
    marlin = cal.read_firmware(["FIRMWARE_NAME:Marlin 2.1.2 EXTRUDER_COUNT:2",
                                'echo:Unknown command: "SET_VELOCITY_LIMIT"'])
    told = {f.what: f for f in cal.firmware_findings(marlin, s, profile_extruders=2)}
    assert not told["firmware"].ok and "Marlin" in told["firmware"].change and not {"steps", "cold"} & set(told)
    # a Klipper that did not answer: said, nothing offered
    mute = cal.read_firmware(["FIRMWARE_NAME:Klipper FIRMWARE_VERSION:v0.12.0", "ok"])
    assert cal.limits_to_save(mute, s) == {}
    assert not {f.what: f for f in cal.firmware_findings(mute, s, profile_extruders=2)}["limits"].ok


def test_weighing_gives_the_steps_and_refuses_impossible_readings():
    s = Settings()
    # 2 ml asked, 1.8 g of water came out: the syringe moved 10 % too little
    assert cal.steps_from_weighing(s, 2.0, 1.8) == pytest.approx(1081.6 * 2.0 / 1.8)
    assert cal.steps_from_weighing(s, 2.0, 2.0 * 1.23, "mixture") == pytest.approx(1081.6)
    for grams in (0.0, -1.0, float("nan"), float("inf"), 0.5, 9.0, True):
        with pytest.raises(cal.CalibrationError):
            cal.steps_from_weighing(s, 2.0, grams)
    with pytest.raises(cal.CalibrationError):
        cal.steps_from_weighing(s, 2.0, 2.0, "honey")


def test_jogs_are_bounded_by_the_volume_the_step_floor_and_their_size():
    s = Settings()
    lines, pos = cal.jog(s, (100.0, 100.0, 5.0), dx=0.02, dz=-0.1)
    assert lines == ["G90", "G0 X100.02 Z4.9 F480"] and pos == (100.02, 100.0, 4.9)
    for bad in ({"dx": 200.0}, {"dz": -6.0}, {"dx": float("nan")}, {"dy": "1"}, {"dx": 11.0}):
        with pytest.raises(cal.CalibrationError):
            cal.jog(s, (100.0, 100.0, 5.0), **bad)
    with pytest.raises(cal.CalibrationError, match="below Z3"):
        cal.jog(s, (100.0, 100.0, 3.05), dz=-0.1, floor=3.0)
    with pytest.raises(cal.CalibrationError):
        cal.jog(s, None, dx=1.0)
    with pytest.raises(cal.CalibrationError):
        cal.go_to(s, (300.0, 10.0, 5.0), 10.0)


def test_offsets_drops_and_tolerances_from_what_the_user_found():
    assert cal.offset_from_target((40.0, 40.0), (8.3, 40.25)) == (31.7, -0.25)
    assert cal.drop_from_paper(3.2) == 3.1
    assert cal.tolerance_from_wells([1.0, 0.6, 0.4]) == 0.2
    with pytest.raises(cal.CalibrationError):
        cal.tolerance_from_wells([])
    # the planner's width with a measured tolerance: 14 Ga (2.11 mm) and 0.2 mm each side
    assert Settings({"injector.xy_tolerance": 0.2}).needle_width == pytest.approx(2.108 + 0.4, abs=0.01)


def _replay(lines, hw=None):
    sim = Marlin(hw or Hardware())
    sim.run(lines)
    return sim


def test_the_target_and_the_wells_print_where_the_settings_say_and_the_needle_dips_clear():
    s = Settings()
    target = cal.target_lines(s, (80.0, 40.0))
    sim = _replay(target)
    top = max(sim.height.values())
    assert top == pytest.approx(cal.LAYER * cal.TARGET_LAYERS)
    xs = [k[0] * 0.5 for k in sim.height]
    ys = [k[1] * 0.5 for k in sim.height]
    assert 69.0 <= min(xs) and max(xs) <= 91.0 and 29.0 <= min(ys) and max(ys) <= 51.0
    wells = cal.wells(s, (80.0, 62.0))
    assert [round(d - 2.108, 2) for _, _, d, _ in wells] == list(cal.WELL_MARGINS)
    sim = _replay(cal.wells_lines(s, (80.0, 62.0)))
    assert max(sim.height.values()) == pytest.approx(cal.LAYER * cal.WELL_LAYERS)
    # the needle down (as the fork leaves it), into the widest well: never below the print outside it
    sim.needle_down = True
    sim.run(cal.dip_lines(s, wells[0]))
    assert sim.pos[2] == pytest.approx(cal.LAYER * cal.WELL_LAYERS + s["injector.tip_drop"]
                                       + s["injector.travel_clearance"])
    with pytest.raises(cal.CalibrationError):
        cal.target_lines(s, (2.0, 40.0))  # off the bed's edge
    with pytest.raises(cal.CalibrationError, match="cannot reach"):
        cal.target_lines(s, (20.0, 40.0))  # the needle, 32 mm to the right of the nozzle, cannot get there


def test_dispensing_pushes_the_volume_at_the_steps_set():
    s = Settings()
    lines = cal.dispense_lines(s, 2.0)
    assert lines[0] == "T1 S1" and "M92 T1 E1081.6" in lines and "M302 P1" in lines and lines[-1] == "M82"
    pushed = sum(float(l.split("E")[1].split()[0]) for l in lines if l.startswith("G1 E"))
    assert pushed == pytest.approx(2.0)  # one E unit is one ml with per-tool steps
    with pytest.raises(cal.CalibrationError):
        cal.dispense_lines(s, 40.0)  # more than the syringe holds


@pytest.mark.skipif(not klipper.available(), reason="klippy-check needs gcc and make")
def test_the_calibration_gcode_runs_on_klipper(tmp_path):
    s = Settings({"firmware.flavor": "klipper", "syringe.refill_command": "@pause"})
    lines = cal.target_lines(s, (80.0, 40.0)) + cal.dispense_lines(s, 1.0)
    lines += cal.go_to(s, (100.0, 100.0, 8.0), 20.0) + cal.jog(s, (100.0, 100.0, 8.0), dx=0.5, dz=-0.1)[0]
    lines += cal.needle_lines(s, True, 20.0) + cal.dip_lines(s, cal.wells(s, (80.0, 62.0))[0])
    lines += cal.needle_lines(s, False, 20.0)
    path = tmp_path / "calibration.gcode"
    path.write_text("\n".join(lines) + "\n")
    assert klipper.problems(str(path)) == {}
    assert "M302 P1" not in lines and any(l.startswith("SET_EXTRUDER_ROTATION_DISTANCE") for l in lines)


def test_the_planner_asks_for_the_needle_and_the_tolerance_on_each_side():
    """A cylindrical cell of 2.48 mm is wide enough for a 14 Ga needle (2.11 mm) alone, not with a
    measured 0.2 mm on each side; one of 2.56 mm is."""
    import manifold3d as m3

    from geometry.injection import injectable, printed_layers

    s = Settings({"injector.xy_tolerance": 0.2})
    layers = printed_layers(0.0, 4.0, 0.2)
    for diameter, with_tolerance in ((2.48, False), (2.56, True)):
        cell = m3.Manifold.cylinder(3.0, diameter / 2.0, diameter / 2.0, 96).translate([50.0, 50.0, 0.6])
        assert injectable(cell, layers, 2.108) is True
        assert (injectable(cell, layers, s.needle_width) is True) == with_tolerance, diameter
    assert Settings().needle_width == pytest.approx(2.108, abs=0.005)  # not measured yet: the needle alone
