"""The tests' slice cache (tests/slicecache.py) gives what the slicer gives: a cached slice is the
fresh slice byte for byte, and any change of model, name or setting is a slice of its own."""

import shutil

import slicecache
from verify import body_path


def test_a_cached_cura_slice_is_the_fresh_slice(curaengine, panel_factory, tmp_path):
    body = body_path(panel_factory(shape="square", size=4.0, gap=1.0, depth=3.0, screen=0.6))
    cached = curaengine.slice_models([body], str(tmp_path / "cached.gcode"))
    fresh = curaengine.slice_models([body], str(tmp_path / "fresh.gcode"), cache=False)
    assert _first_difference(cached, fresh) is None
    # another setting: another slice, not the cached one
    other = curaengine.slice_models([body], str(tmp_path / "other.gcode"), layer_height=0.3)
    assert _first_difference(other, fresh) is not None


def _first_difference(a, b):
    """None if the files' bytes are equal, else the first line where they differ."""
    with open(a, "rb") as fa, open(b, "rb") as fb:
        for number, (x, y) in enumerate(zip(fa, fb), 1):
            if x != y:
                return number, x, y
        return None if fa.read() == fb.read() else "lengths"


def test_a_cached_prusaslicer_slice_is_a_fresh_slice(prusaslicer, panel_factory, tmp_path):
    """PrusaSlicer 2.5 orders perimeter loops differently from run to run (slicecache's header):
    a cached slice agrees with a fresh one as two fresh slices agree with each other."""
    body = body_path(panel_factory(shape="square", size=4.0, gap=1.0, depth=3.0, screen=0.6))
    cached = prusaslicer.slice_models([body], str(tmp_path / "cached.gcode"))
    fresh = prusaslicer.slice_models([body], str(tmp_path / "fresh.gcode"), cache=False)
    (facts, varies), (fresh_facts, fresh_varies) = map(slicecache.prusaslicer_facts, (cached, fresh))
    assert facts == fresh_facts and facts["labels"] == [b"panel.body.stl id:0 copy 0"]
    # (seen here: 2442.52 and 2442.53 mm of filament for the same slice)
    assert abs(varies["seconds"] - fresh_varies["seconds"]) <= 0.02 * fresh_varies["seconds"]
    assert abs(varies["filament_mm"] - fresh_varies["filament_mm"]) <= 0.001 * fresh_varies["filament_mm"]
    # the object is named after its file: a renamed copy of the same bytes is a slice of its own
    renamed = str(tmp_path / "renamed.body.stl")
    shutil.copyfile(body, renamed)
    again = prusaslicer.slice_models([renamed], str(tmp_path / "renamed.gcode"))
    assert slicecache.prusaslicer_facts(again)[0]["labels"] == [b"renamed.body.stl id:0 copy 0"]


def test_the_key_covers_model_bytes_names_and_options(tmp_path):
    a = tmp_path / "a.stl"
    a.write_bytes(b"solid a\nendsolid a\n")
    identity = ("Slicer 1.0", "0" * 64)
    key = slicecache.key_of(identity, {"layer_height": "0.2"}, [[str(a)]])
    assert key == slicecache.key_of(identity, {"layer_height": "0.2"}, [[str(a)]])
    assert key != slicecache.key_of(identity, {"layer_height": "0.1"}, [[str(a)]])
    assert key != slicecache.key_of(("Slicer 1.1", "0" * 64), {"layer_height": "0.2"}, [[str(a)]])
    b = tmp_path / "b.stl"
    b.write_bytes(a.read_bytes())
    assert key != slicecache.key_of(identity, {"layer_height": "0.2"}, [[str(b)]])  # the name
    a.write_bytes(b"solid a\nendsolid  a\n")
    assert key != slicecache.key_of(identity, {"layer_height": "0.2"}, [[str(a)]])  # the bytes
