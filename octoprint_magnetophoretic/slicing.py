"""OctoPrint's SlicerPlugin for CuraEngine with the paper's adjustments: a mixin of the plugin
class over the OctoPrint-free `slicer` module (command line, definitions, progress)."""

import json
import os

import octoprint.plugin

from . import slicer

SLICER = "magnetophoretic_cura"


class CuraSlicer(octoprint.plugin.SlicerPlugin):
    """Reads `slicer.curaengine` / `slicer.definitions` through `self._config`."""

    def _engine_paths(self):
        return (slicer.find_engine(self._config.get("slicer.curaengine")),
                slicer.find_definitions(self._config.get("slicer.definitions")))

    def is_slicer_configured(self):
        engine, definitions = self._engine_paths()
        return bool(engine and definitions)

    def get_slicer_properties(self):
        return {"type": SLICER, "name": "CuraEngine (magnetophoretic)", "same_device": True,
                "progress_report": True, "source_file_types": ["stl"], "destination_extensions": ["gcode"]}

    def get_slicer_default_profile(self):
        from octoprint.slicing import SlicingProfile

        return SlicingProfile(SLICER, "_default", dict(slicer.DEFAULT_PROFILE), display_name="Magnetophoretic",
                              description="Ender 3 Pro, 0.2 mm, 55 % speed, bridges on", default=True)

    def get_slicer_profile(self, path):
        from octoprint.slicing import SlicingProfile

        with open(path, "r", encoding="utf-8") as f:
            data = json.load(f)
        profile = dict(slicer.DEFAULT_PROFILE)
        profile.update(data.get("data", {}))
        return SlicingProfile(SLICER, os.path.splitext(os.path.basename(path))[0], profile,
                              display_name=data.get("display_name"), description=data.get("description"))

    def save_slicer_profile(self, path, profile, allow_overwrite=True, overrides=None):
        if os.path.exists(path) and not allow_overwrite:
            from octoprint.slicing.exceptions import ProfileAlreadyExists

            raise ProfileAlreadyExists(SLICER, profile.name)
        data = dict(profile.data)
        data.update(overrides or {})
        with open(path, "w", encoding="utf-8") as f:
            json.dump({"data": data, "display_name": profile.display_name, "description": profile.description}, f)

    def do_slice(self, model_path, printer_profile, machinecode_path=None, profile_path=None, position=None,
                 on_progress=None, on_progress_args=None, on_progress_kwargs=None):
        from octoprint.slicing.exceptions import SlicingCancelled

        engine, definitions = self._engine_paths()
        if not engine or not definitions:
            return False, "CuraEngine or Cura's printer definitions are not installed"
        profile = self.get_slicer_profile(profile_path).data if profile_path else dict(slicer.DEFAULT_PROFILE)
        out = machinecode_path or os.path.splitext(model_path)[0] + ".gcode"
        try:
            cmd = slicer.command(engine, definitions, profile, model_path, out)
        except ValueError as exc:
            return False, str(exc)

        def progress(fraction):
            if on_progress:
                kwargs = dict(on_progress_kwargs or {}, _progress=fraction)
                on_progress(*(on_progress_args or ()), **kwargs)

        running = self.__dict__.setdefault("_slicing", {})
        code, log = slicer.run(cmd, definitions, progress, lambda proc: running.__setitem__(out, proc))
        proc = running.pop(out, None)
        if getattr(proc, "cancelled", False):
            raise SlicingCancelled()
        if code != 0 or not os.path.isfile(out):
            return False, "CuraEngine failed (%s): %s" % (code, log.splitlines()[-1:] or "")
        return True, {"analysis": {}}

    def cancel_slicing(self, machinecode_path):
        proc = self.__dict__.get("_slicing", {}).get(machinecode_path)
        if proc is not None:
            proc.cancelled = True
            proc.terminate()
