"""The plugin's configuration, read in one place: its own settings (`PLUGIN_TABLE`, rows of the
same `Setting` type as the engine's `TABLE`), the engine settings as OctoPrint stores them, and
the printer profile's build volume. No Flask here.
"""

import os
import re
import threading

from flask_babel import gettext

from geometry.schema import N_

from .engine import settings as engine_settings
from .engine.settings import TABLE, Setting, Settings, SettingsError, check_value, flatten, nest

PLUGIN_TABLE = (
    # (the settings tab words these rows itself, in its Output section)
    Setting("output.mode", "beside", "choice", choices=("beside", "folder")),
    Setting("output.suffix", ".mag", "text"),
    Setting("output.folder", "originals", "text"),
    Setting("processing.enabled", True, "bool"),
    Setting("processing.timeout", 600, "float", 10, 7200, "s"),
    # memory_mb: the address space a worker child may take (0: no limit)
    Setting("processing.memory_mb", 1024, "int", 0, 65536, "MB"),
    Setting("slicer.curaengine", "", "text"),
    Setting("slicer.definitions", "", "text"),
    Setting("slicer.prusaslicer", "", "text"),
    # a slice that runs away (a huge model, a profile's absurd values) is stopped, not waited for
    Setting("slicer.timeout", 3600, "float", 60, 86400, "s"),
    Setting("slicer.memory_mb", 4096, "int", 0, 65536, "MB"),
    Setting("editor.max_faces", 3000000, "int", 1000, 20000000, "triangles"),
    Setting("editor.timeout", 1800, "float", 30, 14400, "s"),
    Setting("editor.memory_mb", 2048, "int", 0, 65536, "MB"),
    # the calibration wizard was finished (OctoPrint shows it on first run until then)
    Setting("calibration.done", False, "bool"),
)
PLUGIN_BY_KEY = {s.key: s for s in PLUGIN_TABLE}
#: Settings of the injector hardware: only users with the HARDWARE permission change them.
BY_HARDWARE = {s.key for s in TABLE if s.group in ("injector", "syringe", "dump", "brush", "marlin", "firmware", "magnet")}
_FOLDER = re.compile(r"^[A-Za-z0-9][A-Za-z0-9 ._-]{0,63}$")


#: The settings page's words for the plugin's own rows (the engine's are engine.settings.LABELS).
PLUGIN_LABELS = {
    "output.mode": N_("Where processed files go"), "output.suffix": N_("Suffix"),
    "output.folder": N_("Originals folder"), "processing.timeout": N_("Processing time limit"),
    "processing.memory_mb": N_("Processing memory limit"), "slicer.curaengine": N_("CuraEngine program"),
    "slicer.definitions": N_("Cura printer definitions"), "slicer.prusaslicer": N_("PrusaSlicer program"),
    "slicer.timeout": N_("Slicing time limit"), "slicer.memory_mb": N_("Slicer memory limit"),
    "editor.max_faces": N_("Largest model"), "editor.timeout": N_("Design time limit"),
    "editor.memory_mb": N_("Editor memory limit"),
}
#: The plugin rows the settings page shows under "Limits of this server".
LIMIT_KEYS = ("editor.max_faces", "editor.memory_mb", "editor.timeout", "processing.memory_mb", "processing.timeout",
              "slicer.memory_mb", "slicer.timeout")
_KEY = re.compile(r"\b[a-z_]+\.[a-z_0-9]+\b")


def worded(message):
    """A settings problem as the settings page shows it: {"message": the message with each setting
    key in it replaced by the setting's label (translated, quoted), "keys": the keys it names}."""
    keys = []

    def label(match):
        key = match.group(0)
        text = engine_settings.LABELS.get(key) or PLUGIN_LABELS.get(key)
        if not text:
            return key  # a file name, a unit: not a setting
        if key not in keys:
            keys.append(key)
        return "\u201c%s\u201d" % gettext(text)

    return {"message": _KEY.sub(label, str(message)), "keys": keys}


def defaults():
    """The nested defaults OctoPrint keeps for the plugin (engine and plugin rows)."""
    return nest({s.key: s.default for s in TABLE + PLUGIN_TABLE})


def _plugin_problem(flat):
    """The first problem of the plugin's own values beyond their rows' types and bounds, or None."""
    suffix = str(flat["output.suffix"])
    if not suffix.strip() or any(c in suffix for c in "/\\"):
        return "output.suffix must be a non-empty name part without slashes"
    for key in ("processing.memory_mb", "editor.memory_mb", "slicer.memory_mb"):
        if flat[key] != 0 and flat[key] < 256:
            return "%s must be 0 (no limit) or between 256 and 65536 MB" % key
    folder = str(flat["output.folder"] or "")
    if not _FOLDER.match(folder) or folder.strip(". ") != folder:
        return "output.folder must be one plain folder name (letters, digits, space, '.', '_', '-')"
    for key in ("slicer.curaengine", "slicer.prusaslicer"):
        engine = str(flat[key] or "")
        if engine and not (os.path.isabs(engine) and os.path.isfile(engine) and os.access(engine, os.X_OK)):
            return "%s must be empty (found on PATH) or the absolute path of an executable" % key
    return None


def profile_volume(profile):
    """The machine.* engine settings from an OctoPrint printer profile's build volume."""
    volume = (profile or {}).get("volume") or {}
    out = {}
    for key in ("width", "depth", "height"):
        try:
            out["machine." + key] = float(volume.get(key))
        except (TypeError, ValueError):
            pass
    out["machine.origin"] = "center" if volume.get("origin") == "center" else "lower_left"
    return out


class Config:
    """What the plugin's modules read of OctoPrint's settings and printer profile."""

    def __init__(self, settings, profiles):
        self._settings = settings
        self._profiles = profiles
        self._lock = threading.Lock()
        self._engine = None

    # -- the engine's settings
    def engine_flat(self, volume=None):
        flat = {}
        for spec in TABLE:
            value = self._settings.get(spec.key.split("."))
            flat[spec.key] = spec.default if value is None else value
        flat.update(self.profile_volume() if volume is None else volume)
        return flat

    def engine(self):
        """Validated engine `Settings`, the printer profile's volume included: the same (immutable)
        object until the settings are saved (`changed`) or the current printer profile's volume
        is another (a status request used to build and check them three times)."""
        volume = self.profile_volume()
        with self._lock:
            if self._engine is None or self._engine[0] != volume:
                self._engine = (volume, Settings(self.engine_flat(volume)))
            return self._engine[1]

    def changed(self):
        """The stored settings changed: the next `engine` builds them anew."""
        with self._lock:
            self._engine = None

    def profile(self):
        return self._profiles.get_current_or_default()

    def extruders(self):
        """How many extruders the current printer profile has."""
        profile = self.profile() or {}
        return int((profile.get("extruder") or {}).get("count", 1))

    def profile_volume(self):
        try:
            return profile_volume(self.profile())
        except Exception:
            return {}

    # -- the plugin's own
    def plugin_flat(self):
        return {s.key: self._settings.get(s.key.split(".")) for s in PLUGIN_TABLE}

    def get(self, key):
        """A plugin setting, typed; its default when the stored value is missing or bad."""
        spec = PLUGIN_BY_KEY[key]
        try:
            value = check_value(spec, self._settings.get(key.split(".")))
        except SettingsError:
            return spec.default
        if spec.kind == "text" and not value.strip() and spec.default:
            return spec.default
        return value

    def memory(self, group="processing"):
        """Address space a child may take in bytes (`processing.memory_mb` for the engine and
        bundle checks, `editor.memory_mb` for the editor's children, `slicer.memory_mb` for a
        slicer); 0: no limit."""
        return max(0, self.get(group + ".memory_mb")) << 20

    def upload_suffixes(self):
        """(name suffix, path suffix) of the form fields OctoPrint's upload handler adds."""
        return ("." + self._settings.global_get(["server", "uploads", "nameSuffix"]),
                "." + self._settings.global_get(["server", "uploads", "pathSuffix"]))

    # -- saving
    def validate(self, data):
        """Error messages for merging `data` into the current settings (empty: valid)."""
        if data is not None and not isinstance(data, dict):
            return ["the settings must be an object of setting names and values"]
        merged = self.engine_flat()
        plugin = self.plugin_flat()
        for key, value in flatten(data or {}).items():
            if key in engine_settings.BY_KEY:
                merged[key] = value
            elif key in plugin:
                plugin[key] = value
            else:
                return ["unknown setting %r" % key]
        try:
            Settings(merged)
            typed = {key: check_value(PLUGIN_BY_KEY[key], value) for key, value in plugin.items()}
        except SettingsError as exc:
            return [str(exc)]
        problem = _plugin_problem(typed)
        return [problem] if problem else []

    @staticmethod
    def typed(data):
        """`data` (as the browser sends it: numbers as text) with every known value typed."""
        typed = {}
        for key, value in flatten(data).items():
            spec = engine_settings.BY_KEY.get(key) or PLUGIN_BY_KEY.get(key)
            typed[key] = check_value(spec, value) if spec else value
        return nest(typed)

    @staticmethod
    def save_refused(data, can_edit_hardware):
        """Why saving `data` is refused for this user, or None."""
        if not can_edit_hardware and any(k in flatten(data) for k in BY_HARDWARE):
            return gettext("You may not change the injector hardware settings.")
        return None
