"""One field type for every value a user sets: design parameters (`job.PARAMETERS`), engine settings
(`engine.settings.TABLE`) and the plugin's own settings (`config.PLUGIN_TABLE`). The CLI's options,
the settings tab, the editor's controls and every check are read from these rows; `coerce` is the
one place a typed-in value becomes a typed, bounded one.
"""

import math
from dataclasses import dataclass


def N_(text):
    """Mark `text` for translation without translating it here (the UI translates)."""
    return text


#: Kinds of value: int, float, bool, choice (one of `choices`), text (a G-code snippet, a name),
#: vector (3 numbers), box (two corners, 6 numbers), direction (a choice or a vector), outline (an
#: own cell cross-section's points), paint (a painting per triangle), regions (painted regions' settings).
KINDS = ("int", "float", "bool", "choice", "text", "vector", "box", "direction", "outline", "paint", "regions")


@dataclass(frozen=True)
class Field:
    key: str                 # dotted for settings ("syringe.purge_ul"), plain for design parameters
    default: object
    kind: str = "float"
    lo: float = None         # bounds, in `unit`
    hi: float = None
    unit: str = ""
    help: str = ""           # one line: the CLI's help, the settings tab's hint
    choices: tuple = ()
    step: float = None       # the editor's spin step
    label: str = ""          # short name shown in the UI (translated there)
    hint: str = ""           # the editor's one-line hint beside its control (translated there)
    off: object = "never"    # a value that turns the feature off and is exempt from the bounds

    @property
    def group(self):
        return self.key.split(".", 1)[0]


def _shown(value, limit=60):
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "…"


def _name(kind):
    return {"int": "a whole number", "float": "a number", "bool": "true or false", "text": "text"}.get(kind, kind)


def coerce(field, value, error=ValueError):
    """`value` as `field`'s kind, within its bounds; otherwise `error(message naming the field)`.

    Text from a browser or a YAML file is accepted for numbers and booleans ("2.5", "yes"); NaN,
    infinity, a bool for a number, an unknown word for a bool are refused, not guessed.
    """
    kind = field.kind
    if kind == "choice" or (kind == "direction" and not isinstance(value, (list, tuple))):
        if value in field.choices:
            return value
        if value is not None and str(value) in field.choices:
            return str(value)
        names = ", ".join(str(c) for c in field.choices if c is not None)
        raise error("%s must be one of %s, not %s" % (field.key, names, _shown(value)))
    if kind in ("vector", "box", "direction"):
        return _vector(field, value, error)
    if kind == "outline":
        return _outline(field, value, error)
    if kind in ("paint", "regions"):
        from . import paint

        try:
            return paint.check(value) if kind == "paint" else paint.check_regions(value, field.choices)
        except paint.PaintError as exc:
            raise error("%s: %s" % (field.key, exc)) from None
    try:
        value = _primitive(kind, value)
    except (TypeError, ValueError):
        unit = " (%s)" % field.unit if field.unit and kind in ("int", "float") else ""
        what = "a finite number" if _nonfinite(value) else _name(kind)
        raise error("%s must be %s%s, not %s" % (field.key, what, unit, _shown(value))) from None
    if kind in ("bool", "text") or value == field.off:
        return value
    if (field.lo is not None and value < field.lo) or (field.hi is not None and value > field.hi):
        lo, hi = ("…" if b is None else "%g" % b for b in (field.lo, field.hi))
        raise error("%s = %.6g %s is out of range (%s..%s %s)" % (field.key, value, field.unit, lo, hi, field.unit))
    return value


def coerce_rows(fields, values, error=ValueError):
    """{key: value} of each of `fields` from the mapping `values` (a form, JSON), each by `coerce`;
    a key that is missing, None or empty text takes its row's default."""
    return {f.key: coerce(f, f.default if values.get(f.key) in (None, "") else values.get(f.key), error)
            for f in fields}


def plain_value(key, value, error=ValueError):
    """A free-form setting's value (a slicer's "extra" settings) as a number, a boolean or a
    one-piece text: finite and not absurd (|x| < 1e9), text without NUL and at most 64 kB;
    otherwise `error` naming `key`."""
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)):
        if not math.isfinite(value) or abs(value) >= 1e9:
            raise error("%s must be a finite number, not %s" % (key, _shown(value)))
        return value
    if isinstance(value, str):
        if "\0" in value or len(value) > 65536:
            raise error("%s must be a text of at most 64 kB without NUL characters" % key)
        if _nonfinite(value):
            raise error("%s must be a finite number, not %s" % (key, _shown(value)))
        return value
    raise error("%s must be a number, true/false or a text, not %s" % (key, _shown(value)))


def _nonfinite(value):
    try:
        return not isinstance(value, bool) and not math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def _primitive(kind, value):
    """`value` as an int, float, bool or text; ValueError / TypeError if it is not one."""
    if kind == "bool":
        if isinstance(value, str):
            word = value.strip().lower()
            if word not in ("true", "false", "1", "0", "yes", "no", "on", "off"):
                raise ValueError(value)
            return word in ("true", "1", "yes", "on")
        if not isinstance(value, (bool, int)):
            raise ValueError(value)
        return bool(value)
    if kind == "text":
        if not isinstance(value, str):
            raise ValueError(value)
        return value.replace("\r\n", "\n")
    if isinstance(value, bool):
        raise ValueError(value)
    if kind == "int":
        if isinstance(value, float) and not value.is_integer():
            raise ValueError(value)
        return int(value)
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(value)
    return value


def _outline(field, value, error):
    """An own cell outline's points (cells.Outline.from_points checks them), or None."""
    if value is None:
        return None
    from .cells import MAX_OUTLINE_POINTS, Outline

    if not isinstance(value, (list, tuple)) or len(value) > MAX_OUTLINE_POINTS + 1:
        raise error("%s must be a list of at most %d (x, y) points" % (field.key, MAX_OUTLINE_POINTS))
    try:
        pts = [(float(x), float(y)) for x, y in value]
    except (TypeError, ValueError):
        raise error("%s must be a list of (x, y) points, not %s" % (field.key, _shown(value))) from None
    try:
        return Outline.from_points(pts, field.key).points
    except ValueError as exc:
        raise error(str(exc)) from None


def _vector(field, value, error):
    if value is None:
        if field.default is None:
            return None
        raise error("%s must be numbers, not nothing" % field.key)
    count = 6 if field.kind == "box" else 3
    try:
        pairs = field.kind == "box" and len(value) == 2
        flat = [float(v) for v in (list(value[0]) + list(value[1]) if pairs else value)]
    except (TypeError, ValueError, IndexError):
        raise error("%s must be %d numbers, not %s" % (field.key, count, _shown(value))) from None
    if len(flat) != count or not all(math.isfinite(v) and abs(v) < 1e6 for v in flat):
        raise error("%s must be %d finite numbers, not %s" % (field.key, count, _shown(value)))
    if field.kind == "box":
        lo, hi = flat[:3], flat[3:]
        if not all(a < b for a, b in zip(lo, hi)):
            raise error("%s must go from its low corner to its high corner: %s" % (field.key, _shown(value)))
        return [lo, hi]
    if field.kind == "direction" and not any(flat):
        raise error("%s must not be the zero vector" % field.key)
    return flat


def flatten(mapping, prefix=""):
    """Nested dict -> flat dict with dotted keys. Keys already dotted pass through."""
    flat = {}
    for key, value in mapping.items():
        full = prefix + str(key)
        if isinstance(value, dict):
            flat.update(flatten(value, full + "."))
        else:
            flat[full] = value
    return flat


def nest(flat):
    """Flat dict with dotted keys -> nested dict (`flatten`'s inverse)."""
    nested = {}
    for key, value in flat.items():
        node = nested
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return nested
