"""The live print view's service: the injection state of the processed file being printed
(`engine.progress`), followed from the lines OctoPrint sends, pushed to the browsers, kept on disk
for a restart, and told to other plugins as OctoPrint events.

The serial hooks call `position` for every line sent: it stores an integer and compares it with
the next mark's offset; a state is computed only when a mark is passed or `TICK_S` has gone by.
Reading the file (`engine.progress.index_file`, one regex pass) runs in a thread of its own,
never in a request or in the serial thread. No Flask here: refusals are `errors.Refused`.
"""

import bisect
import json
import math
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor

from flask_babel import gettext

from geometry.atomic import write_json

from .engine import progress
from .errors import BadRequest, Conflict, NotFound

#: Seconds between pushes while no mark is passed (the time-to figures inside long layers).
TICK_S = 5.0
#: The OctoPrint events this plugin fires (`plugin_magnetophoretic_<name>`), payloads in the README.
EVENTS = ("block_started", "block_finished", "refill", "refilled", "cells_unfilled")


class PrintMonitor:
    """`publish(state)` tells every browser; `fire(event, payload)` fires an OctoPrint event (one
    of `EVENTS`); `settings()` the engine settings (the syringe's figures when a file lacks them);
    `resume()` resumes the paused print."""

    def __init__(self, folder, publish, fire, settings, resume, logger=None):
        self._path = os.path.join(folder, "print_state.json")
        self._publish = publish
        self._fire = fire
        self._settings = settings
        self._resume = resume
        self._logger = logger
        self._lock = threading.RLock()
        self._saver = ThreadPoolExecutor(max_workers=1, thread_name_prefix="magnetophoretic-state")
        self._index = None
        self._record = None          # what is kept on disk: the file, the position, the refills
        self._state = None           # the last state told
        self._next_mark = math.inf
        self._next_tick = 0.0
        self._marks = []
        self._active_since = None    # monotonic time printing (not paused) began, None while paused
        self._active_s = 0.0
        self._cells = {}             # design key -> the cells' triangles (the 3D view's, once per design)
        self._making = set()         # design keys whose cells a worker child is making
        self._load()

    # -- the print's lifecycle (OctoPrint's events)
    def started(self, name, disk, design=None, offset=None):
        """A processed file started printing: read it in a thread of its own, then follow it."""
        try:
            stat = os.stat(disk)
        except OSError:
            return
        record = {"file": name, "disk": disk, "size": stat.st_size, "mtime": stat.st_mtime, "pos": 0,
                  "loaded": {}, "ended": None, "design": design, "offset": offset, "started": time.time(),
                  "paused": None, "unfilled": None}
        with self._lock:
            self._index, self._record, self._state = None, record, None
            self._next_mark, self._next_tick, self._marks = math.inf, 0.0, []
            self._active_since, self._active_s = time.monotonic(), 0.0
        threading.Thread(target=self._read, args=(record,), name="magnetophoretic-index", daemon=True).start()

    def _read(self, record):
        try:
            index = progress.index_file(record["disk"])
        except (OSError, progress.ProgressError) as exc:
            if self._logger:
                self._logger.warning("The live print view cannot follow %s: %s", record["file"], exc)
            with self._lock:
                if self._record is record:  # the browser gets the reason, never a path on the server
                    record["error"] = str(exc) if isinstance(exc, progress.ProgressError) else "the file cannot be read"
            self._push(force=True)
            return
        with self._lock:
            if self._record is not record:
                return
            self._index = index
            self._marks = progress.marks(index)
            self._next_mark = self._mark_after(record["pos"])
            interrupted = record["ended"] == "interrupted" and record.get("unfilled") is None
            if record["ended"] and record.get("unfilled") is None:
                record["unfilled"] = progress.unfilled(index, record["pos"])
        if interrupted and record["unfilled"]:  # OctoPrint stopped mid-print: said once, after the restart
            self._fire("cells_unfilled", {"file": record["file"], "reason": "interrupted", "cells": record["unfilled"],
                                          "block": None})
        self._push(force=True)

    def paused(self, reason=None):
        with self._lock:
            if self._record is None or self._record["ended"]:
                return
            if self._active_since is not None:
                self._active_s += time.monotonic() - self._active_since
                self._active_since = None
            state = self._compute()
            reason = reason or self._record.pop("pause_for", None)
            self._record["paused"] = reason or ("refill" if state and state.get("phase") == "refill" else "user")
        self._push(force=True)

    def resumed(self):
        with self._lock:
            if self._record is None:
                return
            self._record["paused"] = None
            self._active_since = time.monotonic()
        self._push(force=True)

    def pause_reason(self, reason):
        """Why the plugin itself is pausing the print (confirm, needle, refused), before OctoPrint's
        PrintPaused event comes."""
        with self._lock:
            if self._record is not None:
                self._record["pause_for"] = reason

    def ended(self, how):
        """`how`: done, cancelled or failed. A print that ends inside its blocks says which cells
        were left unfilled (an event and the state)."""
        with self._lock:
            record = self._record
            if record is None or record["ended"]:
                return
            record["ended"], record["paused"] = how, None
            if self._active_since is not None:
                self._active_s += time.monotonic() - self._active_since
                self._active_since = None
            index = self._index
            if how == "done" and index is not None:
                record["pos"] = index.size  # the file's last lines are comments, never sent
            if index is not None:
                record["unfilled"] = progress.unfilled(index, record["pos"])
            state = self._compute()
        if index is not None and record["unfilled"] and how != "done":
            self._fire("cells_unfilled", {"file": record["file"], "reason": how, "cells": record["unfilled"],
                                          "block": state and state["block"]})
        self._push(force=True)

    def forget(self):
        """Another (unprocessed) print started: the last processed print's state is not shown."""
        with self._lock:
            if self._record is None:
                return
            self._record = self._index = self._state = None
            self._next_mark = math.inf
        self._publish(None)
        self._saver.submit(self._remove)

    def _remove(self):
        try:
            os.unlink(self._path)
        except OSError:
            pass

    # -- the serial hooks: every line sent
    def position(self, tags):
        """A line from the file went out; `tags` carry its end offset ("filepos:<n>")."""
        record = self._record
        if record is None or not tags or record["ended"]:
            return
        for tag in tags:
            if tag.startswith("filepos:"):
                try:
                    pos = int(tag[8:])
                except ValueError:
                    return
                break
        else:
            return
        record["pos"] = pos
        if pos > self._next_mark or time.monotonic() >= self._next_tick:
            self._push()

    # -- the refill
    def refill(self, loaded_ml, resume=True):
        """The user loaded `loaded_ml` ml at the refill the print stands at (or, before it, the next
        one): the syringe's state from it; the print resumed if OctoPrint paused it for this."""
        try:
            ml = float(loaded_ml)
        except (TypeError, ValueError):
            raise BadRequest(gettext("The amount loaded must be a number of ml.")) from None
        with self._lock:
            state = self._compute()
            if state is None:
                raise NotFound(gettext("No processed print is being followed."))
            capacity = state["capacity_ml"]
            if not math.isfinite(ml) or ml <= 0 or (capacity is not None and ml > capacity + 1e-9):
                raise BadRequest(gettext("The amount loaded must be more than 0 ml and at most the syringe's "
                                         "capacity (%(capacity)s ml).", capacity=_g(capacity)))
            target = state["block"] if state["phase"] == "refill" else (state["next_refill"] or {}).get("block")
            if target is None:
                raise Conflict(gettext("This print has no refill ahead."))
            self._record["loaded"][str(target)] = ml
            waiting = state["phase"] == "refill" and self._record["paused"] == "refill"
            need = (state["next_refill"] or {}).get("need_ml")
        self._fire("refilled", {"file": self._record["file"], "block": target, "loaded_ml": ml})
        self._push(force=True)
        if waiting and resume:
            self._resume()
        short = need is not None and ml + 1e-9 < need + (state["reserve_ml"] or 0.0)
        return {"ok": True, "block": target, "loaded_ml": ml, "resumed": bool(waiting and resume),
                "short": bool(short), "need_ml": need}

    # -- the state
    def state(self):
        """The state the browsers show (None: no processed print since the plugin started, or kept)."""
        with self._lock:
            return self._compute()

    def plan(self):
        """The followed file's blocks and cells (their ids and injection points) for the 3D view."""
        with self._lock:
            if self._index is None:
                raise NotFound(gettext("No processed print is being followed."))
            return dict(self._index.public(), file=self._record["file"], design=self._record.get("design"))

    def cells_job(self):
        """(key, job) of the worker's cells job for the followed print's design, or (None, None)
        when its design or frame is unknown (the view then shows the injection points)."""
        with self._lock:
            record = self._record
            if record is None or not record.get("design") or not record.get("offset"):
                return None, None
            key = (record["design"], tuple(record["offset"]))
            return key, {"design": record["design"], "offset": record["offset"]}

    def cached_cells(self, key):
        return self._cells.get(key)

    def claim_cells(self, key):
        """True for the one caller who is to make the cells of `key` (none made, none being made)."""
        with self._lock:
            if key in self._making or key in self._cells:
                return False
            self._making.add(key)
            return True

    def keep_cells(self, key, answer):
        """The cells of `key` made (`answer`), or None when making them failed."""
        with self._lock:
            self._making.discard(key)
            if answer is not None:
                self._cells = {key: answer}  # one design's at a time: it is the print's

    def _compute(self):
        record, index = self._record, self._index
        if record is None:
            return None
        out = {"file": record["file"], "ended": record["ended"], "paused": record["paused"],
               "error": record.get("error"), "updated": time.time()}
        if index is None:
            out.update(phase=record["ended"] or ("reading" if not record.get("error") else "unknown"))
            return out
        s = self._settings()
        elapsed = self._active_s + (time.monotonic() - self._active_since if self._active_since is not None else 0.0)
        state = progress.state_at(index, record["pos"], loaded={int(k): v for k, v in record["loaded"].items()},
                                  pace=self._pace(index, record["pos"], elapsed),
                                  capacity_ml=s["syringe.capacity_ml"], initial_ml=s["syringe.initial_ml"],
                                  reserve_ml=s["syringe.reserve_ml"])
        state.update(out)
        state["refill_command"] = s["syringe.refill_command"]
        state["park"] = [s["syringe.park_x"], s["syringe.park_y"]]
        state["unfilled"] = record["unfilled"] if record["ended"] else None
        if record["ended"] in ("cancelled", "failed", "interrupted") and state["phase"] != "done":
            state["phase"] = record["ended"]
        return state

    @staticmethod
    def _pace(index, pos, elapsed):
        """Real seconds per estimated second so far (1 until a minute of the estimate has passed)."""
        estimated = index.time_at(pos)
        if not estimated or estimated < 60 or elapsed < 30:
            return 1.0
        return min(20.0, max(0.05, elapsed / estimated))

    def _mark_after(self, pos):
        i = bisect.bisect_left(self._marks, pos)
        return self._marks[i] if i < len(self._marks) else math.inf

    def _push(self, force=False):
        with self._lock:
            before = self._state
            state = self._compute()
            if state is None:
                return
            self._state = state  # what was told: the next push's events compare with it
            record = self._record
            if self._index is not None:
                self._next_mark = self._mark_after(record["pos"])
            self._next_tick = time.monotonic() + TICK_S
            changed = before is None or any(before.get(k) != state.get(k) for k in (
                "phase", "block", "cell", "cells_done", "blocks_done", "paused", "ended", "error"))
            kept = dict(record, loaded=dict(record["loaded"])) if changed or force else None
        self._events(before, state)
        self._publish(state)
        if kept is not None:
            self._saver.submit(self._write, kept)

    def _events(self, before, state):
        if "blocks" not in state or state["ended"]:
            return  # an ended print's last state (or one read back after a restart) starts nothing
        was = before if before and "blocks" in before else {}
        file = state["file"]
        if state["block"] is not None and state["block"] != was.get("block"):
            block = self._index.blocks[state["block"] - 1]
            self._fire("block_started", {"file": file, "block": block.number, "blocks": state["blocks"],
                                         "layer": block.layer, "cells": [c.id for c in block.cells],
                                         "liquid_ml": round(block.liquid_ul / 1000.0, 3)})
        if state["blocks_done"] > was.get("blocks_done", 0):
            block = self._index.blocks[state["blocks_done"] - 1]
            self._fire("block_finished", {"file": file, "block": block.number, "blocks": state["blocks"],
                                          "layer": block.layer, "cells_done": state["cells_done"],
                                          "cells": state["cells"], "syringe_ml": state["syringe_ml"]})
        if state["phase"] == "refill" and state["waiting"] and not (was.get("phase") == "refill" and was.get("waiting")):
            refill = state["next_refill"] or {}
            self._fire("refill", {"file": file, "block": state["block"], "load_ml": refill.get("load_ml"),
                                  "need_ml": refill.get("need_ml"), "syringe_ml": state["syringe_ml"],
                                  "park": state["park"]})

    # -- kept on disk (each push that changed something): a restart mid-print shows where it stood
    def _write(self, record):
        try:
            write_json(self._path, record, indent=None)
        except OSError as exc:
            if self._logger:
                self._logger.warning("The print's state could not be kept: %s", exc)

    def _load(self):
        try:
            with open(self._path, encoding="utf-8") as handle:
                record = json.load(handle)
            if not isinstance(record, dict) or not isinstance(record.get("disk"), str):
                return
            record["pos"] = int(record.get("pos") or 0)
            record["loaded"] = {str(k): float(v) for k, v in (record.get("loaded") or {}).items()}
        except (OSError, ValueError, TypeError, AttributeError):
            return
        if not record.get("ended"):
            record["ended"] = "interrupted"  # OctoPrint stopped while it printed
        record["paused"] = None
        try:
            same = os.path.getsize(record["disk"]) == record.get("size")
        except OSError:
            same = False
        self._record = record
        if same:  # read in a thread: a large file must not hold up OctoPrint's start
            threading.Thread(target=self._read, args=(record,), name="magnetophoretic-index", daemon=True).start()

    def close(self):
        self._saver.shutdown(wait=True)


def _g(value):
    return "?" if value is None else ("%g" % value)
