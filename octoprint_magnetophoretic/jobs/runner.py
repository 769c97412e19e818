"""The engine's slots: at most `SLOTS` worker children do heavy work at once (processing, reading a
bundle, drawing), each within the processing limits (`processing.memory_mb`, `processing.timeout`).

A request thread never waits for a slot: OctoPrint serves requests from a handful of threads, and
one that waited would hold up the job API, pause and cancel. Elsewhere (slicing results, the
plugin's own threads) a job waits for one.
"""

import os
import threading

from . import children

SLOTS = 2
BUSY = "%d files are being processed; try again shortly" % SLOTS


class Runner:
    """`config`: the plugin's Config (limits); `folder`: where the children's logs go;
    `in_request()`: whether this thread serves an HTTP request."""

    def __init__(self, config, folder, in_request=lambda: False):
        self._config = config
        self._folder = folder
        self._in_request = in_request
        self._slots = threading.BoundedSemaphore(SLOTS)

    def take(self, wait=None):
        """A slot: at once or not at all in a request thread, else for up to processing.timeout;
        `wait` True: for as long as it takes (the plugin's own threads). Release with `release`."""
        if wait:
            return self._slots.acquire()
        if self._in_request():
            return self._slots.acquire(timeout=0)
        return self._slots.acquire(timeout=self._config.get("processing.timeout"))

    def release(self):
        self._slots.release()

    def run(self, job_name, job, what, progress=None, wait=None):
        """Run the worker's `job_name` on `job` in a slot: its result message; {"ok": False, "kind":
        "busy"} when no slot could be taken. `what` names its log; `progress(msg)` gets each
        progress message (and may raise to end the child)."""
        if not self.take(wait):
            return {"ok": False, "kind": "busy", "error": BUSY}
        try:
            return self.run_taken(job_name, job, what, progress)
        finally:
            self.release()

    def run_taken(self, job_name, job, what, progress=None):
        """`run` in a slot the caller has taken already."""
        log = os.path.join(self._folder, "%s-%d.log" % (what, threading.get_ident()))
        try:
            return children.run(job_name, job, self._config.get("processing.timeout"), log,
                                memory=self._config.memory("processing"), on_progress=progress or (lambda msg: None))
        finally:
            try:
                os.unlink(log)
            except OSError:
                pass
