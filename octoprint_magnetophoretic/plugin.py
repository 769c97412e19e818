"""The OctoPrint plugin: a façade over its parts, each in its own module.

- `config`: the plugin's settings and the engine's, read in one place; the printer profile's volume.
- `processing`: uploads and slicing results (the preprocessor hook: the engine runs in a worker
  child while the upload waits, so "print after upload" starts the processed file), stored files,
  the editor's generated designs; `drawing`: drawings onto stored prints; both in the engine's
  slots (`jobs.runner`).
- `control`: the injector's locked state, the manual commands, the serial hooks and print events.
- `monitor`: the live print view (the processed print's injection state, its events, the refill).
- `routes`: the HTTP routes (permissions, the one refusal-to-status table).
- `slicers`: CuraEngine and PrusaSlicer as OctoPrint's slicers (PrusaSlicer's through the second
  plugin `slicers.prusa_plugin`); `designs`: the design store; `editor`: the editor's children;
  `jobs`: the child processes themselves; `calibration`: the calibration wizard's steps.
"""

import flask
import octoprint.plugin
from flask_babel import gettext
from octoprint.access import ADMIN_GROUP
from octoprint.events import Events

from geometry.needle import GAUGES
from geometry.outline import MAX_BYTES as OUTLINE_BYTES

from . import __version__
from .routes.api import IDENTIFIER, MAX_PICTURE, MAX_UPLOAD, Api, PERM_HARDWARE, upload_asked
from .calibration import Calibration
from .config import LIMIT_KEYS, PLUGIN_LABELS, PLUGIN_TABLE, Config, defaults
from .first_print import FirstPrint
from .control import InjectorControl
from .designs import BundleReader, DesignStore
from .drawing import Drawing
from .editor import Editor
from .monitor import EVENTS, PrintMonitor
from .routes.calibration import CalibrationApi
from .routes.print import PrintApi
from .routes.editor import MODEL_TYPES, EditorApi, public
from .engine import settings as engine_settings
from .engine.settings import CHOICE_TEXT, TABLE, flatten
from .jobs.runner import Runner
from .processing import Processor
from .sessions import MAX_PAINT_BYTES, EditorSessions
from .slicers.plugins import CuraSlicer


class MagnetophoreticPlugin(
    octoprint.plugin.StartupPlugin,
    octoprint.plugin.SettingsPlugin,
    octoprint.plugin.TemplatePlugin,
    octoprint.plugin.AssetPlugin,
    Api,
    EditorApi,
    CalibrationApi,
    PrintApi,
    octoprint.plugin.WizardPlugin,
    octoprint.plugin.EventHandlerPlugin,
    CuraSlicer,
    octoprint.plugin.ShutdownPlugin,
):
    def __init__(self):
        self._config = self._store = self._processor = self._drawing = self._control = self._editor = None
        self._calibration = self._first_print = self._monitor = self._runner = self._sessions = None

    ##~~ StartupPlugin

    def initialize(self):
        # made before OctoPrint serves its first request or runs the upload hook: an upload sent
        # the moment the server answers is processed, not met by a missing store
        folder = self.get_plugin_data_folder()
        self._config = Config(self._settings, self._printer_profile_manager)
        # the engine's slots: processing, reading bundles and drawing, each in a worker child
        runner = self._runner = Runner(self._config, folder, in_request=flask.has_request_context)
        self._store = DesignStore(folder, read=BundleReader(runner))
        self._sessions = EditorSessions(folder)
        self._processor = Processor(self._config, self._file_manager, self._printer, self._store, runner, folder,
                                    IDENTIFIER, self._notify, self._message, upload_asked, self._logger)
        self._drawing = Drawing(self._config, self._file_manager, self._store, runner, self._processor, folder)
        self._monitor = PrintMonitor(folder, lambda state: self._message({"type": "print", "state": state}),
                                     self._fire, self._config.engine, self._printer.resume_print, self._logger)
        self._control = InjectorControl(self._config, self._printer, folder, "plugin:" + IDENTIFIER,
                                        lambda state: self._message({"type": "state", "state": state}),
                                        self._notify, self._processor.is_processed, self._processor.design_for,
                                        pausing=self._monitor.pause_reason)
        self._first_print = FirstPrint(self._config, self._printer, self._file_manager, self._slicing_manager, runner,
                                       self._processor, folder, self._logger)
        self._calibration = Calibration(self._config, self._printer, self._control, self._save_calibrated,
                                        "plugin:" + IDENTIFIER, self._processor.print_lines, self._first_print)
        self._editor = Editor(folder, on_update=lambda job: self._message({"type": "editor_job", "job": public(job)}),
                              on_finished=self._processor.store_generated, logger=self._logger,
                              memory=lambda: self._config.memory("editor"))

    def on_after_startup(self):
        self._logger.info("Magnetophoretic %s ready; designs: %s", __version__, ", ".join(self._store.ids()) or "none")

    def on_shutdown(self):
        if self._editor is not None:
            self._editor.close()
        if self._processor is not None:
            self._processor.close()
        if self._monitor is not None:
            self._monitor.close()

    ##~~ SettingsPlugin

    def get_settings_version(self):
        return engine_settings.SETTINGS_VERSION

    def get_settings_defaults(self):
        return defaults()

    def on_settings_migrate(self, target, current):
        # version 1 is the first release: nothing to carry forward yet, but stale keys are dropped
        if current is None or current < target:
            stored = self._settings.get([], merged=False, asdict=True) or {}
            known = {s.key for s in TABLE + PLUGIN_TABLE}
            for key in flatten(stored):
                if key not in known and not key.startswith("_"):
                    self._settings.remove(key.split("."))

    def on_settings_save(self, data):
        # validate the merged result before anything is stored; a bad value keeps the old one
        errors = self._config.validate(data)
        if errors:
            self._notify("error", gettext("Settings not saved: %(reason)s", reason=errors[0]))
            return {}
        refused = Config.save_refused(data, PERM_HARDWARE.can())
        if refused:
            self._notify("error", refused)
            return {}
        try:
            return octoprint.plugin.SettingsPlugin.on_settings_save(self, Config.typed(data))
        finally:
            self._config.changed()

    ##~~ TemplatePlugin, AssetPlugin

    def get_template_configs(self):
        return [
            {"type": "tab", "name": gettext("Magnetophoretic"), "custom_bindings": True},
            {"type": "settings", "custom_bindings": True},
            {"type": "sidebar", "name": gettext("Injector"), "icon": "tint", "custom_bindings": True},
            {"type": "wizard", "name": gettext("Injector calibration"), "custom_bindings": True},
            {"type": "generic", "template": "magnetophoretic_calibration.jinja2", "custom_bindings": True},
            {"type": "generic", "template": "magnetophoretic_refill.jinja2", "custom_bindings": True},
            {"type": "navbar", "custom_bindings": True},
        ]

    def is_template_autoescaped(self):
        return True

    def get_template_vars(self):
        groups = []
        for spec in TABLE:
            if spec.group == "machine":
                continue  # from the printer profile
            if not groups or groups[-1]["name"] != spec.group:
                groups.append({"name": spec.group, "settings": []})
            groups[-1]["settings"].append(spec)
        # the server's own limits, a section of their own (rows of config.PLUGIN_TABLE)
        limits = [dict(key=spec.key, unit=spec.unit, lo=spec.lo, hi=spec.hi, kind=spec.kind, label=PLUGIN_LABELS[spec.key])
                  for spec in PLUGIN_TABLE if spec.key in LIMIT_KEYS]
        return {"groups": groups, "gauges": sorted(GAUGES.items()), "version": __version__, "choices": CHOICE_TEXT,
                "limits": limits}

    def get_assets(self):
        # three.js (vendor/three) is loaded by the editor when its tab opens, not on every page
        js = ["magnetophoretic", "calibration", "print_view", "editor_view", "editor_api", "editor_plan", "editor_draw", "editor_fields", "editor_paint", "editor"]
        return {"js": ["js/%s.js" % name for name in js], "css": ["css/magnetophoretic.css"]}

    ##~~ EventHandlerPlugin

    def on_event(self, event, payload):
        payload = payload or {}
        if event == Events.PRINT_STARTED:
            self._control.on_print_started(payload)
            if self._control.printing_processed:
                self._follow(payload)
            else:
                self._monitor.forget()
        elif event == Events.PRINT_PAUSED:
            self._monitor.paused()
        elif event == Events.PRINT_RESUMED:
            self._monitor.resumed()
        elif event in (Events.PRINT_DONE, Events.PRINT_FAILED, Events.PRINT_CANCELLED):
            if event == Events.PRINT_DONE and self._control.printing_processed:
                self._first_block_confirmed()
            self._control.on_print_ended()
            self._monitor.ended({Events.PRINT_DONE: "done", Events.PRINT_FAILED: "failed",
                                 Events.PRINT_CANCELLED: "cancelled"}[event])
        elif event in (Events.SLICING_FAILED, Events.SLICING_CANCELLED) and self._first_print is not None:
            self._first_print.slicing_failed(payload)
        elif event == Events.FILE_ADDED:
            self._processor.on_file_added(payload)
        elif event == Events.FILE_SELECTED:
            self._processor.on_file_selected(payload)

    def _follow(self, payload):
        """Follow the processed file that started printing in the live print view."""
        path = payload.get("path")
        try:
            disk = self._file_manager.path_on_disk("local", path)
        except Exception:
            return
        meta = self._processor.metadata(path) or {}
        design = meta.get("design") or self._processor.design_for(path)
        self._monitor.started(path, disk, design=design, offset=meta.get("registration"))

    ##~~ hooks

    def hook_preprocessor(self, path, file_object, links=None, printer_profile=None, allow_overwrite=False,
                          *args, **kwargs):
        if self._processor is None:
            return file_object
        return self._processor.preprocess(path, file_object, links)

    def hook_scripts(self, comm, script_type, script_name, *args, **kwargs):
        if script_type != "gcode" or self._control is None:
            return None
        lines = self._control.script(script_name)
        return (lines, None) if lines else None

    def hook_atcommand(self, comm, phase, command, parameters, tags=None, *args, **kwargs):
        if self._monitor is not None and tags:
            self._monitor.position(tags)  # @pause at a refill: the file's position moves past it
        if command == IDENTIFIER and self._control is not None:
            self._control.at_command(parameters, tags)

    def hook_sent(self, comm, phase, cmd, cmd_type, gcode, subcode=None, tags=None, *args, **kwargs):
        if self._control is not None:
            self._control.sent(gcode, cmd)
        if self._monitor is not None and tags:
            self._monitor.position(tags)

    def hook_firmware_info(self, comm, firmware_name, firmware_data, *args, **kwargs):
        if self._control is not None:
            self._control.firmware_info(firmware_name)

    def hook_received(self, comm, line, *args, **kwargs):
        if self._control is not None:
            self._control.received(line)
        if self._calibration is not None:
            self._calibration.received(line)
        return line

    def hook_events(self, *args, **kwargs):
        return list(EVENTS)

    def hook_extension_tree(self, *args, **kwargs):
        return {"model": {t: [t] for t in MODEL_TYPES if t != "stl"}}

    def hook_bodysize(self, current_max_body_sizes, *args, **kwargs):
        # every route that takes a file; room above the route's own limit, so that a file a little
        # too large gets the route's sentence (413) instead of OctoPrint's bare refusal
        # the editor's requests carry the painting (per triangle): as large as a session may keep it
        painted = MAX_PAINT_BYTES + (1 << 20)
        return [("POST", r"/designs", MAX_UPLOAD + (1 << 20)), ("POST", r"/draw", 2 * MAX_PICTURE),
                ("POST", r"/editor/preview", painted), ("POST", r"/editor/generate", painted),
                ("PUT", r"/editor/session", painted), ("POST", r"/editor/outline", 2 * OUTLINE_BYTES)]

    def hook_permissions(self, *args, **kwargs):
        return [
            {"key": "INJECTOR", "name": "Control the injector", "description": gettext(
                "Switch injector mode, move the syringe and the needle"), "roles": ["control"],
             "dangerous": True, "default_groups": [ADMIN_GROUP]},
            {"key": "HARDWARE", "name": "Edit injector hardware settings", "description": gettext(
                "Change syringe, needle, offsets and fork settings"), "roles": ["settings"],
             "dangerous": True, "default_groups": [ADMIN_GROUP]},
        ]

    ##~~ WizardPlugin: the calibration, on first run and from the settings tab and the injector panel

    def is_wizard_required(self):
        return not self._settings.get_boolean(["calibration", "done"])

    def get_wizard_version(self):
        return 1

    def on_wizard_finish(self, handled):
        if handled:
            self._settings.set_boolean(["calibration", "done"], True)
            self._settings.save()

    def _first_block_confirmed(self):
        """A processed print has finished: the pause before the first block has done its work."""
        if self._config.engine()["planning.confirm_first_block"]:
            self._save_calibrated({"planning.confirm_first_block": False})
            self._notify("info", gettext("A processed print has finished: prints no longer pause before their first "
                                         "injection (Settings → Planning)."))

    def _save_calibrated(self, flat):
        """Store values the plugin itself decided (a calibration step's, validated there), so that
        the engine settings are built anew."""
        for key, value in flat.items():
            self._settings.set(key.split("."), value)
        self._settings.save(trigger_event=True)
        self._config.changed()

    ##~~ messages to the browsers

    def _message(self, message):
        self._plugin_manager.send_plugin_message(IDENTIFIER, message)

    def _fire(self, name, payload):
        """One of this plugin's OctoPrint events (`monitor.EVENTS`): plugin_magnetophoretic_<name>."""
        self._event_bus.fire("plugin_%s_%s" % (IDENTIFIER, name), payload)

    def _notify(self, level, text, **extra):
        message = {"type": "notify", "level": level, "text": text}
        message.update(extra)
        self._message(message)
        (self._logger.warning if level in ("error", "warning") else self._logger.info)(text)


def load(namespace):
    plugin = MagnetophoreticPlugin()
    namespace["__plugin_implementation__"] = plugin
    namespace["__plugin_hooks__"] = {
        "octoprint.filemanager.preprocessor": (plugin.hook_preprocessor, 10),
        "octoprint.comm.protocol.scripts": plugin.hook_scripts,
        "octoprint.comm.protocol.atcommand.sending": plugin.hook_atcommand,
        "octoprint.comm.protocol.gcode.sent": plugin.hook_sent,
        "octoprint.comm.protocol.gcode.received": plugin.hook_received,
        "octoprint.comm.protocol.firmware.info": plugin.hook_firmware_info,
        "octoprint.access.permissions": plugin.hook_permissions,
        "octoprint.server.http.bodysize": plugin.hook_bodysize,
        "octoprint.filemanager.extension_tree": plugin.hook_extension_tree,
        "octoprint.events.register_custom_events": plugin.hook_events,
    }
