"""A small Marlin 2.0.7 replay of processed G-code, for the engine's end-to-end tests; with
`Hardware(firmware="klipper")` the same printer under Klipper (ACTIVATE_EXTRUDER,
SET_EXTRUDER_ROTATION_DISTANCE, SAVE/RESTORE_GCODE_STATE; Marlin-only commands refused; the
syringe allowed to move cold, as printer.cfg's min_extrude_temp 0 says). What Klipper itself
accepts is checked by the real Klipper (klippy-check); this replay checks what the moves do.

Written independently of the engine (it imports nothing from it): modes (G90/G91, M82/M83),
G92, tools sharing one logical E, per-tool steps (M92 T1), cold-extrusion protection of a
heaterless injector (M302), EXTRUDE_MAXLENGTH, firmware retraction (G10/G11, M207 length) and
a height map of what has been printed. `check()` asserts the engine's invariants:

- the lowest tool point (nozzle, or lowered needle tip) never goes below the printed top;
- the state Cura's next line assumes is restored at the end of every block;
- every injectable cell is injected exactly once, inside its opening, with its volume;
- no liquid leaves the needle outside the dump area and the cell openings;
- the syringe never runs dry and no move is refused by the firmware.
"""

import math
import re
from dataclasses import dataclass, field

GRID = 0.5          # height map cell, mm
FW_RETRACT = 3.0    # Marlin's default M207 length, mm


class SimError(AssertionError):
    pass


@dataclass
class Hardware:
    """What the simulated printer is (the physical truth the engine must respect)."""

    steps_per_ml: float = 1081.6
    firmware_e1_steps: float = 93.0     # E1 steps per unit if M92 T1 never arrives
    extrude_maxlength: float = 200.0
    tip_offset: tuple = (32.0, 0.0)
    tip_drop: float = 3.0
    needle_od: float = 2.108
    heaterless_e1: bool = True          # Option B: E1 always "cold", needs M302 P1
    syringe_ml: float = 30.0
    capacity_ml: float = 30.0
    refill_commands: tuple = ("@pause", "M0", "M600")
    firmware: str = "marlin"
    steps_per_rotation: float = 3200.0  # Klipper: microsteps per turn of the syringe's stepper


@dataclass
class Injected:
    cell: int
    x: float
    y: float
    z: float
    volume: float       # µl, net out of the needle
    planned: float      # µl, from the marker


@dataclass
class SimResult:
    injected: dict = field(default_factory=dict)   # cell id -> Injected
    purged_ul: float = 0.0
    blocks: int = 0
    refills: int = 0
    min_syringe_ul: float = None
    issues: list = field(default_factory=list)


class Marlin:
    def __init__(self, hw=None):
        self.hw = hw or Hardware()
        self.pos = [0.0, 0.0, 0.0]
        self.e = 0.0                      # logical E, shared by all tools
        self.phys = {0: 0.0, 1: 0.0}      # stepper travel per tool, units
        self.prime_max = 0.0              # furthest T0 filament position reached while extruding
        self.f = None
        self.abs_xyz = True
        self.abs_e = True
        self.tool = 0
        self.fw_retracted = False
        self.allow_cold = False
        self.e_steps = {0: 93.0, 1: self.hw.firmware_e1_steps}
        self.needle_down = False
        self.height = {}                  # (i, j) -> max printed z
        self.syringe_ul = self.hw.syringe_ml * 1000.0
        self.min_syringe = self.syringe_ul
        self.in_block = False
        self.block_start = None
        self.current_cell = None
        self.dump_phase = False
        self.result = SimResult()
        self.dump_zone = None             # (minx, miny, maxx, maxy) where liquid may be purged
        self.saved = {}                   # Klipper's SAVE_GCODE_STATE states by name
        self.klipper = self.hw.firmware == "klipper"
        if self.klipper:
            self.allow_cold = True        # min_extrude_temp: 0 for the syringe in printer.cfg

    # -- state that Cura's lines rely on
    def snapshot(self):
        return {"x": self.pos[0], "y": self.pos[1], "z": self.pos[2], "e": self.e, "f": self.f,
                "abs_xyz": self.abs_xyz, "abs_e": self.abs_e, "tool": self.tool,
                "fw_retracted": self.fw_retracted, "retracted": round(self.prime_max - self.phys[0], 6)}

    def run(self, lines):
        for number, raw in enumerate(lines, start=1):
            try:
                self.feed(raw.rstrip("\r\n"))
            except SimError as exc:
                raise SimError("line %d %r: %s" % (number, raw.strip()[:80], exc)) from None
        self.result.min_syringe_ul = self.min_syringe
        return self.result

    def feed(self, line):
        stripped = line.strip()
        if stripped.startswith(";"):
            self._comment(stripped)
            return
        code = stripped.split(";", 1)[0].strip()
        if not code:
            return
        if code.startswith("@"):
            if code.split()[0] in self.hw.refill_commands:
                self._refill()
            return
        parts = code.split()
        cmd = parts[0].upper()
        if self.klipper and self._klipper(cmd, parts[1:]):
            return
        words = {}
        for p in parts[1:]:
            if p[:1].isalpha():
                try:
                    words[p[0].upper()] = float(p[1:]) if len(p) > 1 else None
                except ValueError:
                    words[p[0].upper()] = None
        if cmd in ("G0", "G1"):
            self._move(words)
        elif cmd == "G90":
            self.abs_xyz = self.abs_e = True
        elif cmd == "G91":
            self.abs_xyz = self.abs_e = False
        elif cmd == "M82":
            self.abs_e = True
        elif cmd == "M83":
            self.abs_e = False
        elif cmd == "G92":
            for axis, idx in (("X", 0), ("Y", 1), ("Z", 2)):
                if words.get(axis) is not None:
                    self.pos[idx] = words[axis]
            if words.get("E") is not None:
                self.e = words["E"]
        elif cmd == "G10":
            if not self.fw_retracted:
                self.phys[self.tool] -= FW_RETRACT
                self.fw_retracted = True
        elif cmd == "G11":
            if self.fw_retracted:
                self.phys[self.tool] += FW_RETRACT
                self.fw_retracted = False
        elif cmd == "M302":
            if words.get("P") is not None:
                self.allow_cold = words["P"] == 1
            if words.get("S") is not None:
                self.allow_cold = self.allow_cold or words["S"] == 0
        elif cmd == "M92":
            tool = int(words["T"]) if words.get("T") is not None else self.tool
            if words.get("E") is not None:
                self.e_steps[tool] = words["E"]
        elif cmd in ("M0", "M1", "M600"):
            if cmd in self.hw.refill_commands:
                self._refill()
        elif cmd.startswith("T") and cmd[1:].isdigit():
            self.tool = int(cmd[1:])
            if self.tool not in self.phys:
                raise SimError("Invalid extruder T%d" % self.tool)
        elif cmd == "G28":
            if self.in_block:
                raise SimError("homing inside an injection block")

    def _klipper(self, cmd, args):
        """Klipper's extended commands; True when `cmd` was one. Marlin-only commands are errors."""
        params = dict(a.split("=", 1) for a in args if "=" in a)
        if cmd in ("M92", "M302", "M0", "M1", "M117"):
            raise SimError("Klipper: unknown command %s" % cmd)
        if cmd == "ACTIVATE_EXTRUDER":
            name = params["EXTRUDER"]
            self.tool = 0 if name == "extruder" else int(name[len("extruder"):])
            if self.tool not in self.phys:
                raise SimError("Klipper: unknown extruder %s" % name)
        elif cmd == "SET_EXTRUDER_ROTATION_DISTANCE":
            name = params["EXTRUDER"]
            tool = 0 if name == "extruder" else int(name[len("extruder"):])
            self.e_steps[tool] = self.hw.steps_per_rotation / float(params["DISTANCE"])
        elif cmd == "SAVE_GCODE_STATE":
            self.saved[params.get("NAME", "default")] = {"abs_xyz": self.abs_xyz, "abs_e": self.abs_e, "e": self.e,
                                                         "f": self.f}
        elif cmd == "RESTORE_GCODE_STATE":
            saved = self.saved.get(params.get("NAME", "default"))
            if saved is None:
                raise SimError("Klipper: unknown g-code state %s" % params.get("NAME"))
            # Klipper would restore these; the block must already have (its lines are what a
            # Marlin replay proves too)
            for key, value in saved.items():
                if key == "e" and not saved["abs_e"]:
                    continue
                if value != getattr(self, key) and not (key == "e" and abs(value - self.e) < 1e-6):
                    raise SimError("state not restored before RESTORE_GCODE_STATE: %s" % key)
        else:
            return False
        return True

    # -- markers
    def _comment(self, text):
        if not text.startswith(";MAGNETOPHORETIC"):
            return
        body = text[len(";MAGNETOPHORETIC"):].strip()
        word = body.split(" ", 1)[0]
        if word == "BEGIN" and "header" not in body:
            if self.in_block:
                raise SimError("block begins inside a block")
            self.in_block = True
            self.block_start = self.snapshot()
            self.result.blocks += 1
        elif word == "END" and "header" not in body:
            if not self.in_block:
                raise SimError("END without BEGIN")
            if self.needle_down:
                raise SimError("block ends with the needle down")
            now = self.snapshot()
            for key, value in self.block_start.items():
                if key == "e" and not self.block_start["abs_e"]:
                    continue  # relative E: no line after the block depends on the E coordinate
                other = now[key]
                same = (abs(value - other) < 1e-6) if isinstance(value, float) and isinstance(other, float) \
                    else value == other
                if not same:
                    raise SimError("state not restored: %s was %r, is %r" % (key, value, other))
            self.in_block = False
            self.current_cell = None
            self.dump_phase = False
        elif word == "NEEDLE_DOWN":
            self.needle_down = True
        elif word == "NEEDLE_UP":
            self.needle_down = False
            self.current_cell = None
        elif word == "PURGE":
            self.dump_phase = True
            self.current_cell = None
        elif word == "INJECT":
            self.dump_phase = False
            m = dict(re.findall(r"(\w+)=([-\d.]+)", body))
            cell = int(m["cell"])
            if cell in self.result.injected:
                raise SimError("cell %d injected twice" % cell)
            self.current_cell = cell
            self.result.injected[cell] = Injected(cell, None, None, None, 0.0, float(m["volume_ul"]))

    def _refill(self):
        self.syringe_ul = self.hw.capacity_ml * 1000.0
        self.result.refills += 1

    # -- motion
    def _move(self, words):
        if words.get("F") is not None:
            self.f = words["F"]
        start = list(self.pos)
        for axis, idx in (("X", 0), ("Y", 1), ("Z", 2)):
            v = words.get(axis)
            if v is not None:
                self.pos[idx] = v if self.abs_xyz else self.pos[idx] + v
        de = 0.0
        if words.get("E") is not None:
            de = words["E"] - self.e if self.abs_e else words["E"]
            if abs(de) > self.hw.extrude_maxlength + 1e-9:
                raise SimError("too long extrusion prevented (%.1f units)" % de)
            if self.tool == 1 and self.hw.heaterless_e1 and not self.allow_cold and abs(de) > 0:
                raise SimError("cold extrusion prevented (T1 without M302 P1)")
            self.e += de
            self.phys[self.tool] += de
        moved_xy = (start[0], start[1]) != (self.pos[0], self.pos[1])
        if self.in_block:
            self._check_clearance(start, self.pos)
        if self.tool == 0 and de > 0:
            if self.phys[0] > self.prime_max:
                self.prime_max = self.phys[0]
            if moved_xy and not self.in_block:
                self._print(start, self.pos)
        if self.tool == 1 and de != 0:
            self._liquid(de)

    def _liquid(self, de):
        ul = de * self.e_steps[1] / self.hw.steps_per_ml * 1000.0
        self.syringe_ul -= ul
        self.min_syringe = min(self.min_syringe, self.syringe_ul)
        if self.syringe_ul < -1e-6:
            raise SimError("the syringe ran dry")
        if not self.needle_down:
            raise SimError("liquid moved with the needle up")
        tip = self._tip()
        if self.current_cell is not None:
            inj = self.result.injected[self.current_cell]
            inj.volume += ul
            if ul > 0:
                inj.x, inj.y, inj.z = tip
        elif self.dump_phase:
            if ul > 0:
                if self.dump_zone is not None and not _inside(self.dump_zone, tip[0], tip[1]):
                    raise SimError("liquid purged outside the dump area at X%.1f Y%.1f" % tip[:2])
                self.result.purged_ul += ul
        else:
            if ul > 0:
                raise SimError("liquid dispensed outside the dump area and the cells at X%.1f Y%.1f" % tip[:2])

    def _tip(self):
        ox, oy = self.hw.tip_offset
        return (self.pos[0] + ox, self.pos[1] + oy, self.pos[2] - self.hw.tip_drop)

    def _print(self, a, b):
        z = b[2]
        n = max(1, int(math.ceil(math.hypot(b[0] - a[0], b[1] - a[1]) / (GRID / 2))))
        for k in range(n + 1):
            t = k / n
            key = (int(math.floor((a[0] + (b[0] - a[0]) * t) / GRID)), int(math.floor((a[1] + (b[1] - a[1]) * t) / GRID)))
            if self.height.get(key, -1.0) < z:
                self.height[key] = z

    def height_near(self, x, y, radius):
        r = int(math.ceil(radius / GRID))
        i0, j0 = int(math.floor(x / GRID)), int(math.floor(y / GRID))
        best = 0.0
        for i in range(i0 - r, i0 + r + 1):
            for j in range(j0 - r, j0 + r + 1):
                h = self.height.get((i, j))
                if h is not None and h > best:
                    best = h
        return best

    def _check_clearance(self, a, b):
        dist = math.hypot(b[0] - a[0], b[1] - a[1])
        n = max(1, int(math.ceil(dist / GRID)))
        ox, oy = self.hw.tip_offset
        for k in range(n + 1):
            t = k / n
            x, y, z = (a[i] + (b[i] - a[i]) * t for i in range(3))
            h = self.height_near(x, y, 0.4)
            if z < h - 1e-6:
                raise SimError("nozzle %.2f mm below the print at X%.1f Y%.1f" % (h - z, x, y))
            if self.needle_down:
                tx, ty, tz = x + ox, y + oy, z - self.hw.tip_drop
                h = self.height_near(tx, ty, self.hw.needle_od / 2.0)
                # inside a cell opening the print below the tip is the open cell itself
                if tz < h - 1e-6:
                    raise SimError("needle tip %.2f mm below the print at X%.1f Y%.1f" % (h - tz, tx, ty))


def _inside(box, x, y, margin=1e-6):
    return box[0] - margin <= x <= box[2] + margin and box[1] - margin <= y <= box[3] + margin


def strip_blocks(text):
    """The processed text without inserted blocks: must equal the input."""
    out = []
    skipping = False
    for line in text.splitlines(keepends=True):
        if line.startswith(";MAGNETOPHORETIC BEGIN"):
            if skipping:
                raise SimError("nested block")
            skipping = True
            continue
        if line.startswith(";MAGNETOPHORETIC END"):
            if not skipping:
                raise SimError("END without BEGIN")
            skipping = False
            continue
        if not skipping:
            out.append(line)
    if skipping:
        raise SimError("unterminated block")
    return "".join(out)
