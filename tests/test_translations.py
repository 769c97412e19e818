"""Every user-facing string is marked and has a German translation, compiled and bundled."""

import os
import subprocess
import sys

from babel.messages.mofile import read_mo
from babel.messages.pofile import read_po

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BUNDLED = os.path.join(ROOT, "octoprint_magnetophoretic", "translations", "de", "LC_MESSAGES")


def test_german_catalog_is_complete_and_current(tmp_path):
    pot = tmp_path / "messages.pot"
    subprocess.run([os.path.join(os.path.dirname(sys.executable), "pybabel"), "extract", "-F", "babel.cfg",
                    "-k", "N_", "-k", "gettext", "-o", str(pot), "."], cwd=ROOT, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wanted = {m.id for m in read_po(open(pot, "rb")) if m.id}
    assert len(wanted) > 100
    with open(os.path.join(BUNDLED, "messages.po"), "rb") as f:
        po = {m.id: m.string for m in read_po(f) if m.id}
    with open(os.path.join(BUNDLED, "messages.mo"), "rb") as f:
        mo = {m.id: m.string for m in read_mo(f) if m.id}
    assert wanted <= set(po), "run translations/update.py: new strings %s" % sorted(wanted - set(po))[:5]
    assert all(po[k] for k in wanted), "untranslated: %s" % [k for k in wanted if not po[k]][:5]
    assert {k: mo.get(k) for k in wanted} == {k: po[k] for k in wanted}, "messages.mo is stale"
    # placeholders survive translation
    import re

    for key in wanted:
        assert sorted(re.findall(r"%\(\w+\)[sdf.0-9]*", key)) == sorted(re.findall(r"%\(\w+\)[sdf.0-9]*", po[key])), key


def test_settings_help_is_marked():
    from octoprint_magnetophoretic.engine.settings import TABLE

    with open(os.path.join(BUNDLED, "messages.po"), "rb") as f:
        po = {m.id for m in read_po(f) if m.id}
    for spec in TABLE:
        assert spec.help in po and spec.label in po, spec.key
