"""Reading Cura's G-code: its header (`header`) and the scanner (`Scanner`) that takes the
file one section at a time (the start G-code, each `;LAYER:` layer, the end G-code).

A layer's top is the highest Z at which it extrudes, so Z-hops and the travel to the next layer's
height that Cura writes at the end of a layer do not count. Insertion point "after layer i" is the
byte offset where the next `;LAYER:` line starts (after `;TIME_ELAPSED`), or for the last layer
the end of its `;TIME_ELAPSED` line, before the end G-code.

Most layers take a fast path of compiled regular expressions over the layer's bytes; a layer
that changes modes (G90/G91, M82/M83, G92, G10/G11, T…) goes through the exact line tracker.
"""

import re

from .layers import GcodeError, Layer
from .sections import SectionScanner
from .text import shown

#: Where each section after the start G-code begins.
SECTION = b"\n;LAYER:"
_TIME = re.compile(rb"\n;TIME_ELAPSED:[^\n]*\n")


def header(text, head):
    """The reader's part of `scan.read_header`: Cura's header facts, or None if `text` (the head of
    the file) was not written by CuraEngine."""
    generator = re.search(r"^;Generated with (Cura_SteamEngine [^\r\n]*)", text, re.M)
    if not generator:
        return None
    flavor = re.search(r"^;FLAVOR:(.*)$", text, re.M)
    flavor = flavor.group(1).strip() if flavor else ""
    if flavor and flavor not in ("Marlin", "RepRap (Marlin/Sprinter)"):
        raise GcodeError("Cura G-code flavor %s is not supported; choose 'Marlin' in the printer settings"
                         % shown(flavor))
    return {"slicer": "Cura", "generator": generator.group(1).strip(), "flavor": flavor,
            "header_end": head.find(b"\n", generator.end()) + 1}


class Scanner(SectionScanner):
    """Cura's G-code, one section at a time: the start G-code, each `;LAYER:` layer (from its
    marker on), the last layer with the end G-code."""

    SECTION = SECTION

    NO_LAYERS = "the file has no ;LAYER: markers, so its layers cannot be found (truncated, or not sliced by Cura)"

    def _count(self, data):
        if b";LAYER_COUNT:" in data:
            self.groups += data.count(b";LAYER_COUNT:")

    def _new_layer(self, data):
        return Layer(index=len(self.layers), number=_layer_number(data), group=self.groups, end=0,
                     clock=_elapsed(data))

    def _last_end(self, data):
        # the last layer ends after its ;TIME_ELAPSED line; what follows is the end G-code
        times = list(_TIME.finditer(data))
        if not times or b";End of Gcode" not in data:
            raise GcodeError("the file is truncated: the last layer or the end G-code is missing")
        return times[-1].end()

    def _settings(self, tail):
        return _cura_settings(tail)


def _cura_settings(tail):
    """key = value pairs of the ;SETTING_3 block Cura's front end appends (escaped JSON text)."""
    parts = [line[len(b";SETTING_3 "):] for line in tail.split(b"\n") if line.startswith(b";SETTING_3 ")]
    if not parts:
        return {}
    text = b"".join(p.rstrip(b"\r") for p in parts).decode("utf-8", "replace").replace("\\n", "\n")
    return dict(re.findall(r"^\s*([a-z0-9_]+)\s*=\s*([^\n\\]*)", text, re.M))


def _elapsed(data):
    """The last ;TIME_ELAPSED of a layer section (Cura's print clock at the layer's end), s, or None."""
    at = data.rfind(b"\n;TIME_ELAPSED:")
    if at < 0:
        return None
    stop = data.find(b"\n", at + 1)
    try:
        value = float(data[at + len(b"\n;TIME_ELAPSED:"):stop if stop > 0 else None])
    except ValueError:
        return None
    return value if value == value and abs(value) < 1e9 else None  # no NaN, no absurd clock


def _layer_number(data):
    stop = data.find(b"\n", 1)
    try:
        return int(data[len(SECTION):stop if stop > 0 else None].strip())
    except ValueError:
        raise GcodeError("malformed layer marker %s" % shown(data[1:stop], 40)) from None


