"""The calibration wizard's steps on the connected printer: the firmware check, the syringe's
steps by weighing, the needle's drop by a paper test, its XY offset over a printed target, the
wells that measure what error is left, the magnet's offset. The G-code and the arithmetic are
`engine.calibration`'s; this module keeps the step's state (where the head is), sends the lines,
and stores a new value only when the user saves it (old → new shown first). No Flask here.

One step at a time; every step is refused while printing or disconnected. The routes check the
permissions (injector to move, hardware settings to save, print to print a target).
"""

import threading

from flask_babel import gettext

from geometry.schema import Field, coerce, nest

from .engine import calibration as cal
from .engine.parts.fork import lift as fork_lift
from .engine.settings import BY_KEY, SettingsError, check_value
from .engine.text import printable, shown
from .errors import BadRequest, Conflict

#: The settings a calibration step may save (each through its row).
SAVES = ("syringe.steps_per_ml", "injector.tip_drop", "injector.tip_offset_x", "injector.tip_offset_y",
         "injector.xy_tolerance", "magnet.offset_x", "magnet.offset_y", "magnet.offset_z",
         "brush.x", "brush.y", "brush.z", "dump.x", "dump.y", "dump.z", "syringe.park_x", "syringe.park_y") + cal.LIMIT_KEYS
#: The places a block goes to that the "places" step checks: the nozzle over the brush and at the
#: refill park, the needle tip over a fixed dump container.
PLACES = ("brush", "park", "dump")
#: Seconds the firmware check listens for the printer's answers.
LISTEN_S = 2.5
#: Where the needle tip waits above the bed or the target while the user jogs, mm.
HOVER = 1.0
TARGET_TOP = cal.LAYER * cal.TARGET_LAYERS
#: The numbers the user types into the steps (the weighing), as rows of the one schema.
ML = Field("ml", 2.0, "float", 0.05, 10.0, "ml")
GRAMS = Field("grams", None, "float", 0.001, 1000.0, "g")


class Calibration:
    """`config`: the plugin's Config; `printer`: OctoPrint's; `control`: the InjectorControl (the
    needle's state); `store_settings(flat)`: saves dotted settings (and makes the plugin read
    them anew); `tag`:
    the tag of the lines sent; `add_print(name, lines)`: stores lines as a G-code file and prints it."""

    def __init__(self, config, printer, control, store_settings, tag, add_print, first_print=None):
        self._config = config
        self._printer = printer
        self._control = control
        self._store_settings = store_settings
        self._tag = tag
        self._add_print = add_print
        self._first_print = first_print  # FirstPrint: the test panel designed, sliced, processed, printed
        self._lock = threading.RLock()
        self._state = {"step": None, "position": None, "firmware": None, "proposal": None, "wells": None}
        self._heard = None  # lines received while the firmware check listens

    def state(self):
        with self._lock:
            out = dict(self._state)
            out["target"] = self._target()
            out["jog_steps"] = list(cal.JOG_STEPS)
            out["well_margins"] = list(cal.WELL_MARGINS)
            out["densities"] = dict(cal.DENSITIES)
            return out

    # -- what the printer says
    def received(self, line):
        heard = self._heard
        if heard is not None and len(heard) < 500:
            heard.append(printable(line.strip(), 300))

    def _ready(self):
        if self._printer.is_printing() or self._printer.is_paused():
            raise Conflict(gettext("Calibration waits until the print has finished."))
        if not self._printer.is_operational():
            raise Conflict(gettext("The printer is not connected."))

    def _send(self, lines):
        self._printer.commands(list(lines), tags={self._tag})

    def _target(self):
        s = self._config.engine()
        return [s["calibration.target_x"], s["calibration.target_y"]]

    # -- the steps
    def run(self, action, data):
        """Run `action` of the wizard with the request's `data`; the new state. BadRequest for bad
        values, Conflict when the printer or the step does not allow it."""
        handler = getattr(self, "_do_" + action, None) if isinstance(action, str) and action.isidentifier() else None
        if handler is None:
            raise BadRequest("unknown calibration action %s" % shown(action))
        try:
            with self._lock:
                handler(data if isinstance(data, dict) else {})
        except cal.CalibrationError as exc:
            raise BadRequest(str(exc)) from None
        return self.state()

    def _do_firmware(self, data):
        self._ready()
        self._heard = []
        self._state.update(step="firmware", firmware={"state": "asking"})
        self._send(list(cal.ASK[self._config.engine()["firmware.flavor"]]))
        timer = threading.Timer(LISTEN_S, self._firmware_heard)
        timer.daemon = True
        timer.start()

    def _firmware_heard(self):
        with self._lock:
            lines, self._heard = self._heard or [], None
            fw = cal.read_firmware(lines)
            findings = cal.firmware_findings(fw, self._config.engine(), self._config.extruders())
            self._state["firmware"] = {"state": "done", "name": fw.name, "lines": lines[-40:],
                                       "findings": [f.__dict__ for f in findings]}
            # the motion limits Marlin reported, where the settings differ: saved by Save, as any step's
            differ = cal.limits_to_save(fw, self._config.engine())
            if differ:
                try:
                    self._propose(differ)
                except BadRequest:
                    pass  # a limit beyond the settings' bounds: the finding still names it

    def _do_dispense(self, data):
        self._ready()
        ml = coerce(ML, data.get("ml"), BadRequest)
        self._send(cal.dispense_lines(self._config.engine(), ml))
        self._state.update(step="steps", dispensed=ml)

    def _do_weigh(self, data):
        s = self._config.engine()
        nominal = coerce(ML, data.get("ml"), BadRequest)
        grams = coerce(GRAMS, data.get("grams"), BadRequest)
        liquid = data.get("liquid", "water")
        new = cal.steps_from_weighing(s, nominal, grams, liquid if isinstance(liquid, str) else "")
        self._propose({"syringe.steps_per_ml": round(new, 2)})

    def _needle(self, down, z=None):
        """The needle lowered or raised: at the known safe height `z` with absolute moves only (the
        fork's), else through the injector's own command (a relative lift first); the injector's
        state follows either way."""
        if self._control.state()["needle_down"] == down:
            return
        if z is None:
            self._control.command("needle", {"down": down})
            return
        s = self._config.engine()
        self._send(["G90", "G0 Z%s F%s" % (cal.num(z), cal.num(s["injector.z_speed"] * 60.0, 1))]
                   + cal.needle_lines(s, down, z))
        self._control.needle_moved(down)

    def _safe(self):
        """A height from which the fork's moves clear the bed and the calibration prints, mm."""
        s = self._config.engine()
        return min(s.volume[1][2], cal.LAYER * cal.WELL_LAYERS + s["injector.tip_drop"] + fork_lift(s) + 5.0)

    def _start(self, step, point, floor, needle_down=True, safe=None):
        """A step's start: home, up to a safe height (by default the needle's reach and the travel
        clearance above the point), the needle lowered or raised there, the nozzle to `point`
        (x, y, z); jogs then stop at `floor` (nozzle Z, mm)."""
        self._ready()
        s = self._config.engine()
        if safe is None:
            safe = max(point[2], floor) + s["injector.tip_drop"] + s["injector.travel_clearance"] + 5.0
        safe = min(s.volume[1][2], safe)
        lines = cal.go_to(s, point, safe)  # checked before anything moves
        self._send(["G28"] + lines[:2])
        self._needle(needle_down, safe)
        self._send(lines)
        self._state.update(step=step, position=list(point), floor=floor, proposal=None)

    def _do_start_drop(self, data):
        s = self._config.engine()
        (x0, y0, _), (x1, y1, _) = s.volume
        tip = ((x0 + x1) / 2.0, (y0 + y1) / 2.0)
        nozzle = (tip[0] - s["injector.tip_offset_x"], tip[1] - s["injector.tip_offset_y"])
        self._start("drop", (nozzle[0], nozzle[1], s["injector.tip_drop"] + HOVER + cal.PAPER), 0.0)

    def _do_start_xy(self, data):
        s = self._config.engine()
        tx, ty = self._target()
        nozzle = (tx - s["injector.tip_offset_x"], ty - s["injector.tip_offset_y"])
        self._start("xy", (nozzle[0], nozzle[1], TARGET_TOP + HOVER + s["injector.tip_drop"]),
                    TARGET_TOP + s["injector.tip_drop"])

    def _do_start_magnet(self, data):
        s = self._config.engine()
        tx, ty = self._target()
        nozzle = (tx - s["magnet.offset_x"], ty - s["magnet.offset_y"])
        z = TARGET_TOP + HOVER - s["magnet.offset_z"]
        self._start("magnet", (nozzle[0], nozzle[1], z), TARGET_TOP - s["magnet.offset_z"], needle_down=False,
                    safe=z + 10.0)

    def _do_place(self, data):
        """The head to one of PLACES as the settings have it, for the user to check and jog."""
        place = data.get("place")
        if place not in PLACES:
            raise BadRequest("place must be one of %s" % ", ".join(PLACES))
        s = self._config.engine()
        if place == "brush":
            # a brush on the gantry rises with the nozzle: any height reaches it, so the park's
            z = s["brush.z"] if s["brush.mount"] == "bed" else s["injector.travel_clearance"] + 5.0
            point, needle_down = (s["brush.x"], s["brush.y"], z), False
        elif place == "park":
            point, needle_down = (s["syringe.park_x"], s["syringe.park_y"], s["injector.travel_clearance"] + 5.0), False
        else:
            point = (s["dump.x"] - s["injector.tip_offset_x"], s["dump.y"] - s["injector.tip_offset_y"],
                     s["dump.z"] + s["injector.tip_drop"])
            needle_down = True
        self._start("place:" + place, point, 0.0, needle_down=needle_down)

    def _do_fork_cycle(self, data):
        """The fork's moves once each way, the user watching whether the mount switches."""
        self._ready()
        down = self._control.state()["needle_down"]
        self._send(["G28"])
        safe = self._safe()
        self._needle(not down, safe)
        self._needle(down, safe)
        self._state.update(step="fork", forked=True, position=None, homed=True)

    def _do_jog(self, data):
        self._ready()
        if self._state.get("position") is None:
            raise Conflict(gettext("Start a step that moves the head first."))
        steps = [data.get(k, 0.0) for k in ("dx", "dy", "dz")]  # cal.jog refuses what is not a finite number
        lines, new = cal.jog(self._config.engine(), tuple(self._state["position"]), *steps,
                             floor=self._state.get("floor", 0.0))
        self._send(lines)
        self._state["position"] = list(new)

    def _do_found(self, data):
        """The user says the tip (or the magnet) is where the step wanted it: the proposal."""
        step, position = self._state.get("step"), self._state.get("position")
        if position is None or step not in ("drop", "xy", "magnet", "place:brush", "place:park", "place:dump"):
            raise Conflict(gettext("Start a step that moves the head first."))
        s = self._config.engine()
        if step == "place:brush":
            at = {"brush.x": position[0], "brush.y": position[1]}
            if s["brush.mount"] == "bed":
                at["brush.z"] = position[2]
            self._propose(at)
        elif step == "place:park":
            self._propose({"syringe.park_x": position[0], "syringe.park_y": position[1]})
        elif step == "place:dump":
            self._propose({"dump.x": round(position[0] + s["injector.tip_offset_x"], 3),
                           "dump.y": round(position[1] + s["injector.tip_offset_y"], 3),
                           "dump.z": round(position[2] - s["injector.tip_drop"], 3)})
        elif step == "drop":
            self._propose({"injector.tip_drop": cal.drop_from_paper(position[2])})
        elif step == "xy":
            ox, oy = cal.offset_from_target(self._target(), position[:2])
            self._propose({"injector.tip_offset_x": ox, "injector.tip_offset_y": oy})
        else:
            mx, my = cal.offset_from_target(self._target(), position[:2])
            # the face rests on the target (a sheet of paper on it): face z = top + paper
            self._propose({"magnet.offset_x": mx, "magnet.offset_y": my,
                           "magnet.offset_z": round(TARGET_TOP + cal.PAPER - position[2], 3)})

    def _do_print_target(self, data):
        self._ready()
        s = self._config.engine()
        self._raise()
        self._add_print("magnetophoretic-target.gcode", cal.target_lines(s, self._target()))
        self._state.update(step="target", position=None)

    def _wells_centre(self):
        tx, ty = self._target()
        return (tx, ty + 22.0)

    def _do_print_wells(self, data):
        self._ready()
        s = self._config.engine()
        self._raise()
        found = cal.wells(s, self._wells_centre())
        self._add_print("magnetophoretic-wells.gcode", cal.wells_lines(s, self._wells_centre()))
        self._state.update(step="wells", position=None, homed=False, wells=[{"x": x, "y": y, "diameter": d, "margin": m}
                                                              for x, y, d, m in found])

    def _do_dip(self, data):
        self._ready()
        s = self._config.engine()
        found = cal.wells(s, self._wells_centre())
        index = data.get("well")
        if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(found):
            raise BadRequest("well must be 0 to %d" % (len(found) - 1))
        dip = cal.dip_lines(s, found[index])  # checked before anything moves
        safe = self._safe()
        if not self._state.get("homed"):
            self._send(["G28"])
            self._state["homed"] = True
        self._needle(True, safe)
        self._send(dip)
        self._state["step"] = "wells"

    def _do_wells_entered(self, data):
        entered = data.get("margins")
        if not isinstance(entered, list) or not all(isinstance(m, (int, float)) and not isinstance(m, bool)
                                                    for m in entered):
            raise BadRequest("margins must be a list of the wells' margins (mm)")
        self._propose({"injector.xy_tolerance": cal.tolerance_from_wells([float(m) for m in entered])})

    def _do_save(self, data):
        proposal = self._state.get("proposal")
        if not proposal:
            raise Conflict(gettext("There is nothing to save: finish a step first."))
        values = {row["key"]: row["new"] for row in proposal}
        errors = self._config.validate(nest(values))
        if errors:
            raise BadRequest(errors[0])
        self._store_settings(values)
        self._state.update(proposal=None, saved=proposal)

    def _do_first_print(self, data):
        """The last step: a 20 x 20 mm panel of four cells designed, sliced with this printer's
        profile, processed and printed, pausing before its first block (planning.confirm_first_block)."""
        self._ready()
        if self._first_print is None:
            raise Conflict(gettext("The first print needs the plugin's slicer."))
        self._raise()
        self._first_print.start(data.get("_user"), lambda **state: self._set_first(state))
        self._state.update(step="first_print", position=None, first_print={"state": "designing"})

    def _set_first(self, state):
        with self._lock:
            self._state["first_print"] = dict(self._state.get("first_print") or {}, **state)

    def _do_finish(self, data):
        """End the step: the needle raised (at a safe height) if it is down, nothing saved."""
        if self._printer.is_operational() and not (self._printer.is_printing() or self._printer.is_paused()):
            self._raise()
        self._state.update(step=None, position=None, proposal=None, floor=0.0, homed=False)

    def _raise(self):
        """The needle up before anything else moves: from a known height with absolute moves."""
        known = self._state.get("position") is not None or self._state.get("homed")
        self._needle(False, self._safe() if known else None)

    def _propose(self, values):
        s = self._config.engine()
        rows = []
        for key, new in values.items():
            if key not in SAVES:
                raise BadRequest("a calibration does not set %s" % shown(key))
            try:
                new = check_value(BY_KEY[key], new)
            except SettingsError as exc:
                raise BadRequest(str(exc)) from None
            rows.append({"key": key, "label": gettext(BY_KEY[key].label), "unit": BY_KEY[key].unit,
                         "old": s[key], "new": new})
        self._state["proposal"] = rows
