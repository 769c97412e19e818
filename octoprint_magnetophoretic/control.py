"""The injector as the plugin drives it: one locked state (injector mode, needle, active tool) that
the serial hooks, the manual commands and print events change, and the printer profile's fit.

The G-code itself comes from `injector` (pure functions of the settings); this module decides
when to send it. No Flask here: refusals are `errors.Refused`.
"""

import json
import re
import os
import threading

from flask_babel import gettext

from geometry.atomic import write_json
from geometry.schema import Field, coerce

from .engine import panel, plan
from .engine.settings import SettingsError
from .engine.text import shown
from .errors import BadRequest, Conflict

FIRMWARE_TROUBLE = ("cold extrusion prevented", "too long extrusion prevented")
#: Klipper's refusals of an E move (an error line "!! ..."; the print stops on its own)
KLIPPER_TROUBLE = ("extrude only move too long", "move exceeds maximum extrusion", "extrude below minimum temp")
_ACTIVATE = re.compile(r"^\s*ACTIVATE_EXTRUDER\s+EXTRUDER=extruder(\d*)\s*$", re.I)
MAX_MANUAL_UL = 5000
#: The panel commands' switches: "false" (text) or {} must never lower the needle (bool() did).
SWITCHES = {key: Field(key, False, "bool") for key in ("enabled", "down")}


class InjectorControl:
    """`printer`: OctoPrint's printer; `tag`: the tag of lines this plugin sends; `publish(state)`
    tells the browsers; `notify(level, text, **extra)` shows a message; `is_processed(payload)`
    says whether a file was processed by this plugin; `design_for(path)` names the design a
    stored file belongs to, or None; `pausing(reason)` is told why the plugin pauses a print
    (confirm, needle, refused) before it does."""

    def __init__(self, config, printer, folder, tag, publish, notify, is_processed, design_for,
                 pausing=lambda reason: None):
        self._config = config
        self._printer = printer
        self._path = os.path.join(folder, "state.json")
        self._tag = tag
        self._publish = publish
        self._notify = notify
        self._is_processed = is_processed
        self._design_for = design_for
        self._pausing = pausing
        self._lock = threading.RLock()
        self._state = {"injector_mode": False, "needle_down": False, "tool": 0, "firmware": None}
        self.printing_processed = False
        self._load()

    # -- state
    def state(self):
        with self._lock:
            return dict(self._state)

    def _set(self, save=True, **changes):
        with self._lock:
            self._state.update(changes)
            state = dict(self._state)
            if save:
                self._save()
        self._publish(state)

    def _load(self):
        try:
            with open(self._path, encoding="utf-8") as handle:
                saved = json.load(handle)
            # the bistable mount keeps its position through a reboot: the needle state is kept
            self._state["needle_down"] = bool(saved.get("needle_down"))
        except (OSError, ValueError, AttributeError):
            pass

    def _save(self):
        write_json(self._path, {"needle_down": self._state["needle_down"]}, indent=None)

    def _send(self, lines):
        self._printer.commands(lines, tags={self._tag})

    # -- manual commands
    def command(self, command, data):
        """Run a manual injector command from the panel; the new state, or Refused. The request's
        values are checked first (BadRequest), then whether the printer and the injector allow it."""
        if command in ("injector_mode", "needle"):
            key = "enabled" if command == "injector_mode" else "down"
            switch = coerce(SWITCHES[key], data.get(key), BadRequest)
        elif command in ("prime", "retract", "test_inject"):
            volume = _volume(data.get("volume_ul"))
        else:
            raise BadRequest("unknown injector command %s" % shown(command))
        printer = self._printer
        if printer.is_printing() or printer.is_paused():
            raise Conflict(gettext("The injector cannot be moved by hand while printing."))
        if not printer.is_operational():
            raise Conflict(gettext("The printer is not connected."))
        s = self._config.engine()
        with self._lock:
            state = self._state
            if command == "injector_mode":
                on = switch
                problem = self.profile_problem() if on else None
                if problem:
                    raise Conflict(problem)
                self._send(panel.mode_on(s) if on else panel.mode_off(s))
                self._set(injector_mode=on, tool=s["injector.tool"] if on else 0)
            elif command == "needle":
                down = switch
                if down == state["needle_down"]:
                    raise Conflict(gettext("The needle is already %(where)s.",
                                           where=gettext("down") if down else gettext("up")))
                self._send(panel.needle(s, down))
                self._set(needle_down=down)
            elif command in ("prime", "retract", "test_inject"):
                if not state["injector_mode"]:
                    raise Conflict(gettext("Switch injector mode on first."))
                if command == "prime":
                    self._send(panel.dispense(s, volume))
                elif command == "retract":
                    self._send(panel.dispense(s, -volume))
                else:
                    if not state["needle_down"]:
                        raise Conflict(gettext("Lower the needle first."))
                    self._send(panel.test_inject(s, volume))
            return dict(self._state)

    def needle_moved(self, down):
        """The needle was lowered or raised by lines another part of the plugin sent (the
        calibration's fork moves, at heights it knows)."""
        self._set(needle_down=bool(down))

    # -- print events and serial hooks
    def on_print_started(self, payload):
        self.printing_processed = self._is_processed(payload)
        if not self.printing_processed:
            return
        problem = self.profile_problem()
        if problem:
            self._notify("error", problem)
        if self.state()["needle_down"]:
            self._once_printing(self._hold_needle_down)

    def on_print_ended(self):
        self.printing_processed = False

    def script(self, script_name):
        """Lines for an OctoPrint G-code script (print start, cancel, pause, resume), or None."""
        s = self._config.engine()
        if script_name == "beforePrintStarted":
            job = (self._printer.get_current_job() or {}).get("file") or {}
            payload = {"path": job.get("path"), "origin": job.get("origin")}
            if self._is_processed(payload):
                return panel.print_start(s)
            if job.get("origin") == "local" and job.get("path") and self._design_for(job["path"]):
                # ask before hours are spent on a display without liquid: paused, the UI asks
                path = job["path"]
                self._once_printing(lambda: self._hold_unprocessed(path))
            return None
        with self._lock:
            down, tool = self._state["needle_down"], self._state["tool"]
            if script_name == "afterPrintCancelled" and (self.printing_processed or down or tool):
                lines = panel.safe_stop(s, down, tool)
                self._set(needle_down=False, tool=0, injector_mode=False)
                return lines
            if script_name == "afterPrintPaused" and down:
                return panel.pause(s, down)
            if script_name == "beforePrintResumed" and down:
                return panel.resume(s, down)
        return None

    def _hold_unprocessed(self, path):
        self._printer.pause_print()
        self._notify("ask_unprocessed", gettext("%(file)s belongs to a design but has not been processed: "
                                                "it would print without injections. The print is paused.",
                                                file=path), path=path)

    def _hold_needle_down(self):
        self._pause("needle")
        self._notify("error", gettext("The needle is down: the print was paused. Raise it in the "
                                      "injector panel, then resume."))

    def _once_printing(self, hold, tries=20, delay=1.0):
        """Run `hold` (it pauses the print) once OctoPrint has left "Starting", whose end would undo
        an earlier pause: looked at after `delay` s, then every 0.5 s, `tries` times; not at all
        when the print is paused or over by then."""
        def look(left):
            if self._printer.is_printing():
                hold()
            elif left and not self._printer.is_paused():
                self._later(0.5, look, left - 1)

        self._later(delay, look, tries)

    def _pause(self, reason):
        self._pausing(reason)
        self._printer.pause_print()

    @staticmethod
    def _later(delay, function, *args):
        timer = threading.Timer(delay, function, args)
        timer.daemon = True
        timer.start()

    def at_command(self, parameters, tags):
        # only the blocks of the processed file being printed say where the needle is: the same
        # line in any other file, or typed in the terminal, would put the state out of step
        if not (self.printing_processed and tags and "source:file" in tags):
            return
        word = (parameters or "").strip()
        if word == "confirm_block":
            if self._printer.is_printing():
                self._pause("confirm")
                self._notify("info", gettext("Paused before the first injection: resume and watch the needle "
                                             "enter the first cell (Settings → Planning turns this pause off)."))
        elif word == "needle_down":
            self._set(needle_down=True)
        elif word == "needle_up":
            self._set(needle_down=False)

    def sent(self, gcode, cmd=None):
        """A line went to the printer: follow the active tool (Marlin's T<n>, Klipper's
        ACTIVATE_EXTRUDER EXTRUDER=extruder<n>)."""
        if gcode and gcode.startswith("T") and gcode[1:].isdigit():
            self._set(tool=int(gcode[1:]), save=False)
            return
        m = _ACTIVATE.match(cmd or "")
        if m:
            self._set(tool=int(m.group(1) or 0), save=False)

    def firmware_info(self, name):
        """The printer's M115 reply named its firmware: warn when it is not the flavor the blocks
        are written for (Klipper reads Marlin's M92 / M302 as unknown and goes on)."""
        text = str(name or "").lower()
        self._set(firmware="klipper" if "klipper" in text else "marlin" if "marlin" in text else None, save=False)
        problem = self.firmware_problem()
        if problem:
            self._notify("warning", problem)

    def firmware_problem(self):
        """Why the blocks do not fit the connected printer's firmware, or None."""
        found = self.state().get("firmware")
        flavor = self._config.engine()["firmware.flavor"]
        if found == "klipper" and flavor != "klipper":
            return gettext("This printer runs Klipper, but the plugin writes Marlin's blocks: set Firmware to "
                           "Klipper in the plugin's settings.")
        if found == "marlin" and flavor == "klipper":
            return gettext("This printer runs Marlin, but the plugin writes Klipper's blocks: set Firmware to "
                           "Marlin in the plugin's settings.")
        return None

    def received(self, line):
        lower = line.lower()
        if ("prevented" in lower and any(t in lower for t in FIRMWARE_TROUBLE)) or \
                (lower.startswith("!!") and any(t in lower for t in KLIPPER_TROUBLE)):
            if self._printer.is_printing():
                self._pause("refused")
            self._notify("error", gettext("The printer refused a move (%(line)s): the print was paused. Check "
                                          "M302 / EXTRUDE_MAXLENGTH (Klipper: min_extrude_temp / "
                                          "max_extrude_only_distance) and the settings.", line=shown(line.strip(), 120)))

    # -- the printer profile
    def profile_problem(self):
        profile = self._config.profile()
        count = self._config.extruders()
        tool = self._config.engine()["injector.tool"]
        if count <= tool:
            return gettext("The printer profile '%(name)s' has %(count)d extruder(s): OctoPrint drops T%(tool)d, so "
                           "the injector would never move. Set it to %(need)d extruders (shared nozzle).",
                           name=profile.get("name", "?"), count=count, tool=tool, need=tool + 1)
        return None

    def volume_problem(self):
        """What the printer profile's volume leaves out of the places every block goes, or None."""
        try:
            settings = self._config.engine()
        except SettingsError as exc:
            return str(exc)
        outside = plan.outside_volume(settings)
        if not outside:
            return None
        (x0, y0, _), (x1, y1, _) = settings.volume
        what, x, y = outside[0]
        return gettext("The printer profile's volume (X %(x0)g..%(x1)g, Y %(y0)g..%(y1)g mm) leaves out X%(x)g "
                       "Y%(y)g (%(what)s): designs' G-code would be refused. Set the profile to the printer's "
                       "real size, or move the %(what)s.", x0=x0, x1=x1, y0=y0, y1=y1, x=x, y=y, what=what)

    def fix_profile(self, profiles):
        """Give the current printer profile the extruders the injector tool needs (shared nozzle)."""
        profile = self._config.profile()
        tool = self._config.engine()["injector.tool"]
        extruder = dict(profile.get("extruder", {}))
        extruder["count"] = max(int(extruder.get("count", 1)), tool + 1)
        extruder["sharedNozzle"] = True
        offsets = list(extruder.get("offsets") or [[0.0, 0.0]])
        while len(offsets) < extruder["count"]:
            offsets.append([0.0, 0.0])
        extruder["offsets"] = offsets
        profile = dict(profile, extruder=extruder)
        profiles.save(profile, allow_overwrite=True, make_default=False)
        return {"ok": True, "profile": profile.get("id"), "extruders": extruder["count"]}


def _volume(raw):
    try:
        volume = float(raw)
    except (TypeError, ValueError):
        raise BadRequest(gettext("The volume must be a number of µl.")) from None
    if not 0 < volume <= MAX_MANUAL_UL:  # also refuses NaN
        raise BadRequest(gettext("The volume must be more than 0 and at most %(most)d µl.", most=MAX_MANUAL_UL))
    return volume
