"""Rebuild the catalogs: extract messages.pot, merge the German strings, compile, bundle.

    .venv/bin/python translations/update.py        (run from the repository root)

The German catalog must be complete: a message without a translation fails this script.
"""

import os
import shutil
import subprocess
import sys

from babel.messages.mofile import write_mo
from babel.messages.pofile import read_po, write_po

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
from de_strings import DE  # noqa: E402


def main():
    pot = os.path.join(HERE, "messages.pot")
    subprocess.run([os.path.join(os.path.dirname(sys.executable), "pybabel"), "extract", "-F", "babel.cfg", "-k", "N_",
                    "-k", "gettext", "-o", pot, "--project=OctoPrint-Magnetophoretic", "--version=0.1.0",
                    "--omit-header", "--no-location" if "--no-location" in sys.argv else "--sort-output", "."],
                   cwd=ROOT, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    with open(pot, "rb") as f:
        catalog = read_po(f, locale="de")
    missing = []
    for message in catalog:
        if not message.id:
            continue
        text = DE.get(message.id)
        if text is None:
            missing.append(message.id)
        message.string = text or ""
    if missing:
        raise SystemExit("German translations missing for:\n  " + "\n  ".join(missing))
    out = os.path.join(HERE, "de", "LC_MESSAGES")
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "messages.po"), "wb") as f:
        write_po(f, catalog, width=100)
    with open(os.path.join(out, "messages.mo"), "wb") as f:
        write_mo(f, catalog)
    bundled = os.path.join(ROOT, "octoprint_magnetophoretic", "translations", "de", "LC_MESSAGES")
    os.makedirs(bundled, exist_ok=True)
    for name in ("messages.po", "messages.mo"):
        shutil.copy(os.path.join(out, name), os.path.join(bundled, name))
    print("%d messages, German complete" % sum(1 for m in catalog if m.id))


if __name__ == "__main__":
    main()
