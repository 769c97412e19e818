"""The one settings model: defaults, validation, files."""

import json

import pytest

from octoprint_magnetophoretic.engine.settings import TABLE, Settings, SettingsError, load_file


def test_every_default_is_valid_and_documented():
    s = Settings()
    for spec in TABLE:
        assert spec.help, spec.key
        assert s[spec.key] == spec.default
    assert len({spec.key for spec in TABLE}) == len(TABLE)


@pytest.mark.parametrize("values,message", [
    ({"syringe.steps_per_ml": -5}, "out of range"),
    ({"injector.needle_gauge": 9}, "out of range"),
    ({"injector.needle_gauge": 14.5}, "whole number"),
    ({"syringe.refill_command": "M25"}, "one of"),
    ({"syringe.capacity_ml": "lots"}, "a number"),
    ({"syringe.purge": 5}, "unknown setting"),
    ({"syringe": {"initial_ml": 40.0}}, "exceeds syringe.capacity_ml"),
    ({"planning.min_fill": float("nan")}, "a finite number"),
    ({"injector.no_move_tool_change": "maybe"}, "true or false"),
])
def test_bad_values_are_refused_with_the_limit(values, message):
    with pytest.raises(SettingsError, match=message):
        Settings.from_mapping(values)


def test_unknown_key_suggests_the_right_one():
    with pytest.raises(SettingsError, match="did you mean syringe.purge_ul"):
        Settings.from_mapping({"purge_ul": 3})


def test_yaml_and_json_files(tmp_path):
    y = tmp_path / "s.yaml"
    y.write_text("syringe:\n  steps_per_ml: 2000\ninjector:\n  needle_gauge: 13\n")
    j = tmp_path / "s.json"
    j.write_text(json.dumps({"syringe": {"steps_per_ml": 2000}, "injector.needle_gauge": 13}))
    a, b = load_file(str(y)), load_file(str(j))
    assert a.as_flat() == b.as_flat()
    assert a["syringe.steps_per_ml"] == 2000.0 and a["injector.needle_gauge"] == 13
    assert a.digest() == b.digest() != Settings().digest()
    bad = tmp_path / "bad.yaml"
    bad.write_text("syringe: [1, 2\n")
    with pytest.raises(SettingsError, match="cannot be parsed"):
        load_file(str(bad))


def test_e_units():
    assert Settings().ul_per_e_unit == 1000.0
    s = Settings.from_mapping({"syringe": {"e_steps_mode": "firmware", "firmware_steps_per_unit": 400,
                                           "steps_per_ml": 1000}})
    assert s.ul_per_e_unit == pytest.approx(400.0)


def test_one_coercion_for_settings_and_design_parameters():
    """Settings, plugin settings and design parameters are rows of one field type checked by one
    function: the same text means the same thing everywhere, and a typo is refused, not guessed."""
    from geometry import job
    from geometry.cells import CellBoundsError
    from geometry.schema import Field
    from octoprint_magnetophoretic.config import PLUGIN_TABLE
    from octoprint_magnetophoretic.engine.settings import TABLE

    assert all(isinstance(row, Field) for row in TABLE + PLUGIN_TABLE + job.PARAMETERS)
    with pytest.raises(CellBoundsError, match="dump_tray must be true or false"):
        job.check_parameters({"dump_tray": "flase"})
    with pytest.raises(SettingsError, match="injector.no_move_tool_change must be true or false"):
        Settings({"injector.no_move_tool_change": "flase"})
    assert job.check_parameters({"dump_tray": "no"})["dump_tray"] is False
    assert Settings({"injector.no_move_tool_change": "no"})["injector.no_move_tool_change"] is False
    for bad in ("nan", float("inf"), True):
        with pytest.raises(CellBoundsError):
            job.check_parameters({"gap": bad})
        with pytest.raises(SettingsError):
            Settings({"brush.x": bad})
