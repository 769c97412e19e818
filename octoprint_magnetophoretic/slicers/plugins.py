"""OctoPrint's SlicerPlugins for CuraEngine and PrusaSlicer with the paper's adjustments, over
the OctoPrint-free `slicer` (CuraEngine) and `prusaslicer` modules (command lines, progress).

OctoPrint takes one slicer per plugin: CuraEngine's is a mixin of the plugin class; PrusaSlicer's
is the second, small plugin `magnetophoretic_prusaslicer` (module `prusa_plugin`), which reads the
main plugin's configuration.
"""

import json
import math
import os
import tempfile

import octoprint.plugin

from . import cura as slicer
from . import prusaslicer

SLICER = "magnetophoretic_cura"
PRUSA_SLICER = "magnetophoretic_prusaslicer"


class _Slicer(octoprint.plugin.SlicerPlugin):
    """What both slicers share: profiles as JSON files of their `DEFAULTS`' keys, progress, cancel.
    A subclass names itself (TYPE, NAME, PROFILE_NAME, PROFILE_TEXT) and says how to slice (`_slice`)."""

    TYPE = NAME = PROFILE_NAME = PROFILE_TEXT = ""
    DEFAULTS = {}

    def _configured(self):
        raise NotImplementedError

    def _slice(self, profile, model, out, printer_profile, position, progress, register):
        """Slice; (ok, message)."""
        raise NotImplementedError

    def is_slicer_configured(self):
        return self._configured()

    @staticmethod
    def _limits(config):
        """The slicer child's deadline and memory (settings slicer.timeout, slicer.memory_mb)."""
        return {"timeout": config.get("slicer.timeout"), "memory": config.memory("slicer") or None}

    def get_slicer_properties(self):
        return {"type": self.TYPE, "name": self.NAME, "same_device": True, "progress_report": True,
                "source_file_types": ["stl"], "destination_extensions": ["gcode"]}

    def get_slicer_default_profile(self):
        from octoprint.slicing import SlicingProfile

        return SlicingProfile(self.TYPE, "_default", dict(self.DEFAULTS), display_name=self.PROFILE_NAME,
                              description=self.PROFILE_TEXT, default=True)

    def get_slicer_profile(self, path):
        from octoprint.slicing import SlicingProfile

        with open(path, "r", encoding="utf-8") as f:
            data = json.load(f)
        profile = dict(self.DEFAULTS)
        stored = data.get("data") if isinstance(data, dict) else None
        if isinstance(stored, dict):
            profile.update({k: v for k, v in stored.items() if k in self.DEFAULTS})
        return SlicingProfile(self.TYPE, os.path.splitext(os.path.basename(path))[0], profile,
                              display_name=data.get("display_name"), description=data.get("description"))

    def save_slicer_profile(self, path, profile, allow_overwrite=True, overrides=None):
        if os.path.exists(path) and not allow_overwrite:
            from octoprint.slicing.exceptions import ProfileAlreadyExists

            raise ProfileAlreadyExists(self.TYPE, profile.name)
        data = dict(profile.data)
        data.update({k: v for k, v in (overrides or {}).items() if k in self.DEFAULTS})
        with open(path, "w", encoding="utf-8") as f:
            json.dump({"data": data, "display_name": profile.display_name, "description": profile.description}, f)

    def do_slice(self, model_path, printer_profile, machinecode_path=None, profile_path=None, position=None,
                 on_progress=None, on_progress_args=None, on_progress_kwargs=None):
        from octoprint.slicing.exceptions import SlicingCancelled

        if not self._configured():
            return False, "%s is not installed" % self.NAME
        profile = self.get_slicer_profile(profile_path).data if profile_path else dict(self.DEFAULTS)
        out = machinecode_path or os.path.splitext(model_path)[0] + ".gcode"

        def progress(fraction):
            if on_progress:
                kwargs = dict(on_progress_kwargs or {}, _progress=fraction)
                on_progress(*(on_progress_args or ()), **kwargs)

        running = self.__dict__.setdefault("_slicing", {})
        models = self.__dict__.setdefault("_slicing_models", {})
        models[out] = os.path.realpath(model_path)
        try:
            ok, message = self._slice(profile, model_path, out, printer_profile, position, progress,
                                      lambda proc: running.__setitem__(out, proc))
        except ValueError as exc:  # the profile's values
            ok, message = False, str(exc)
        finally:
            proc = running.pop(out, None)
            models.pop(out, None)
        if getattr(proc, "cancelled", False):
            raise SlicingCancelled()
        if not ok or not os.path.isfile(out):
            # OctoPrint shows the reason in its notification; the log keeps it too
            self._logger.warning("Slicing %s with %s failed: %s", os.path.basename(model_path), self.NAME, message)
            return False, message
        return True, {"analysis": {}}

    def cancel_slicing(self, machinecode_path):
        proc = self.__dict__.get("_slicing", {}).get(machinecode_path)
        if proc is not None:
            proc.cancelled = True
            proc.terminate()

    def cancel_slicing_of(self, model_disk_path):
        """Cancel this slicer's running slices of the model at `model_disk_path` (the editor's
        Cancel: OctoPrint's own API has none); how many were cancelled."""
        wanted = os.path.realpath(model_disk_path)
        outs = [out for out, model in list(self.__dict__.get("_slicing_models", {}).items()) if model == wanted]
        for out in outs:
            self.cancel_slicing(out)
        return len(outs)


class CuraSlicer(_Slicer):
    """Reads `slicer.curaengine` / `slicer.definitions` through `self._config`."""

    TYPE, NAME = SLICER, "CuraEngine (magnetophoretic)"
    PROFILE_NAME, PROFILE_TEXT = "Magnetophoretic", "Ender 3 Pro, 0.2 mm, 55 % speed, bridges on"
    DEFAULTS = slicer.DEFAULT_PROFILE

    def _engine_paths(self):
        return (slicer.find_engine(self._config.get("slicer.curaengine")),
                slicer.find_definitions(self._config.get("slicer.definitions")))

    def _configured(self):
        engine, definitions = self._engine_paths()
        return bool(engine and definitions)

    def _slice(self, profile, model, out, printer_profile, position, progress, register):
        engine, definitions = self._engine_paths()
        cmd = slicer.command(engine, definitions, profile, model, out)
        code, log = slicer.run(cmd, definitions, progress, register, **self._limits(self._config))
        return code == 0, "CuraEngine failed (%s): %s" % (code, (log.splitlines() or [""])[-1])


class PrusaSlicer(_Slicer):
    """The second plugin's implementation: `prusa-slicer` found through the main plugin's
    `slicer.prusaslicer` setting (the main plugin disabled: not configured)."""

    TYPE, NAME = PRUSA_SLICER, "PrusaSlicer (magnetophoretic)"
    PROFILE_NAME, PROFILE_TEXT = "Magnetophoretic", "0.2 mm, 55 % speed, objects labelled, printer profile's bed"
    DEFAULTS = prusaslicer.DEFAULT_PROFILE
    MAIN = "magnetophoretic"

    def _main_config(self):
        info = self._plugin_manager.get_plugin_info(self.MAIN, require_enabled=True)
        return getattr(getattr(info, "implementation", None), "_config", None)

    def _executable(self):
        config = self._main_config()
        return None if config is None else prusaslicer.find_executable(config.get("slicer.prusaslicer"))

    def _configured(self):
        return self._executable() is not None

    def _slice(self, profile, model, out, printer_profile, position, progress, register):
        executable = self._executable()
        if executable is None:
            return False, "PrusaSlicer is not installed"
        values = prusaslicer.config(profile, printer_profile, prusaslicer.version(executable))
        _, center, _, _ = prusaslicer.bed(printer_profile)
        if isinstance(position, dict):
            try:
                asked = (float(position["x"]), float(position["y"]))
            except (KeyError, TypeError, ValueError):
                asked = None
            if asked and all(math.isfinite(c) and abs(c) < 1e4 for c in asked):
                center = asked
        with tempfile.TemporaryDirectory(prefix="prusaslicer-") as folder:
            ini = os.path.join(folder, "profile.ini")
            prusaslicer.write_ini(values, ini)
            code, log = prusaslicer.run(prusaslicer.command(executable, ini, model, out, center), progress, register,
                                        **self._limits(self._main_config()))
        return code == 0, "PrusaSlicer failed (%s): %s" % (code, (log.splitlines() or [""])[-1])
