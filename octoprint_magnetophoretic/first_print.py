"""The calibration's first print: a 20 x 20 mm test panel of four 6 mm cells, designed in a worker
child, stored as the user's design, sliced by the plugin's slicer with the printer's profile,
processed as any slicing result is, and printed; the print pauses before its first injection
block (planning.confirm_first_block) so the user watches the needle enter. All of it in a thread
of its own: no request waits for it. No Flask here.
"""

import shutil
import tempfile
import threading
import time

from flask_babel import gettext

NAME = "calibration-panel"
#: The slicers the panel is sliced with, the first one OctoPrint has configured.
SLICERS = ("magnetophoretic_cura", "magnetophoretic_prusaslicer")


class FirstPrint:
    """`slicing`: OctoPrint's slicing manager; `files`: its file manager; `runner`: the engine's
    slots; `processor`: stores the design and adds the plugin's own files."""

    def __init__(self, config, printer, files, slicing, runner, processor, folder, logger):
        self._config = config
        self._printer = printer
        self._files = files
        self._slicing = slicing
        self._runner = runner
        self._processor = processor
        self._folder = folder
        self._logger = logger
        self._thread = None
        self._sliced = threading.Event()
        self._failure = None

    def slicing_failed(self, payload):
        """OctoPrint's SlicingFailed or SlicingCancelled for the panel: the waiting thread goes on."""
        if (payload or {}).get("stl") == NAME + ".body.stl":
            self._failure = str((payload or {}).get("reason") or gettext("cancelled"))
            self._sliced.set()

    def start(self, user, tell):
        """Begin the first print for `user`; `tell(state=..., ...)` reports each stage."""
        if self._thread is not None and self._thread.is_alive():
            tell(state="designing")
            return
        self._thread = threading.Thread(target=self._run, args=(user, tell), name="magnetophoretic-first-print",
                                        daemon=True)
        self._thread.start()

    def _run(self, user, tell):
        started = time.time()
        work = None
        try:
            slicer = next((n for n in SLICERS if n in (self._slicing.configured_slicers or [])), None)
            if slicer is None:
                raise RuntimeError(gettext("No slicer is set up: set CuraEngine or PrusaSlicer in the plugin's settings."))
            work = tempfile.mkdtemp(prefix="first-", dir=self._folder)
            s = self._config.engine()
            result = self._runner.run("panel", {"out": work, "name": NAME, "width": 20.0, "height": 20.0,
                                                "shape": "square", "size": 6.0, "gap": 2.0,
                                                "gauge": s["injector.needle_gauge"]}, "panel", wait=True)
            if not result.get("ok"):
                raise RuntimeError(result.get("error") or "the panel could not be designed")
            stored = self._processor.store_generated({"owner": user}, result)  # as the editor's designs
            body, design_id = stored["body_path"], stored["design_id"]
            tell(state="slicing", design=design_id, slicer=slicer)
            gcode = NAME + ".gcode"
            self._sliced.clear()
            self._failure = None
            self._files.slice(slicer, "local", body, "local", gcode, profile=None, callback=self._sliced.set)
            if not self._sliced.wait(self._config.get("slicer.timeout")):
                raise RuntimeError(gettext("Slicing the test panel did not finish."))
            if self._failure or not self._files.file_exists("local", gcode):
                raise RuntimeError(gettext("Slicing the test panel failed: %(reason)s",
                                           reason=self._failure or gettext("see OctoPrint's log")))
            self._printer.select_file(self._files.path_on_disk("local", gcode), False, printAfterSelect=True)
            tell(state="printing", path=gcode, seconds=round(time.time() - started, 1))
        except Exception as exc:  # every failure is the user's to read, never raised into OctoPrint
            self._logger.exception("The calibration's first print failed")
            tell(state="failed", error=str(exc))
        finally:
            if work:
                shutil.rmtree(work, ignore_errors=True)
