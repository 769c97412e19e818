"""The injector's G-code outside blocks: injector mode, manual moves, safe stop."""

from octoprint_magnetophoretic.engine import panel as injector
from octoprint_magnetophoretic.engine.settings import Settings


def test_mode_on_and_off_undo_each_other():
    s = Settings()
    assert injector.mode_on(s) == ["T1 S1", "M92 T1 E1081.6", "M302 P1", "M83"]
    assert injector.mode_off(s) == ["M302 P0", "T0 S1", "M82", "G92 E0"]
    s = Settings.from_mapping({"injector": {"cold_extrusion": "none"}, "syringe": {"e_steps_mode": "firmware"}})
    assert injector.mode_on(s) == ["T1 S1", "M83"]


def test_dispense_splits_long_moves():
    # one step per E unit at 1000 steps/ml: an E unit is a µl; 120 µl in moves of at most 50
    s = Settings.from_mapping({"syringe": {"e_steps_mode": "firmware", "firmware_steps_per_unit": 1,
                                           "steps_per_ml": 1000}, "marlin": {"extrude_maxlength": 50}})
    assert injector.dispense(s, 120.0) == ["G1 E40 F1200"] * 3
    assert injector.dispense(s, -10.0) == ["G1 E-10 F3000"]


def test_safe_stop_raises_the_needle_only_when_it_is_down():
    s = Settings()
    down = injector.safe_stop(s, needle_down=True, tool=1)
    assert down[:2] == ["M83", "G1 E-0.005 F3"]
    assert down.index("G90") < down.index("G0 Y218 F1200") < down.index("M302 P0") < down.index("T0 S1")
    up = injector.safe_stop(s, needle_down=False, tool=0)
    assert "G0 Y218 F1200" not in up and "M83" not in up
    assert up[-1] == "G0 X5 Y200 F6000"


def test_pause_lifts_and_resume_lowers_by_the_same_amount():
    s = Settings()
    lift = [l for l in injector.pause(s, True) if l.startswith("G0 Z")][0]
    drop = [l for l in injector.resume(s, True) if l.startswith("G0 Z")][0]
    assert lift == "G0 Z5 F480" and drop == "G0 Z-5 F480"
    assert injector.pause(s, False) == [] and injector.resume(s, False) == []
