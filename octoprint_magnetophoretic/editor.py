"""The design editor's back end inside OctoPrint: a kept-alive preview process and one generation
job at a time, both worker children (`worker serve` / `worker generate`, the jobs in
`editor_worker`) so the server survives whatever they do.

No Flask here: the plugin's routes check permissions and paths, then call `Editor`.
"""

import json
import os
import shutil
import tempfile
import threading
import time

from .jobs import children
#: Longest a preview request may take (the first one loads and repairs the model).
PREVIEW_TIMEOUT = 120.0


class EditorError(Exception):
    """A request the editor cannot serve now (busy, worker gone); the message says why."""


class EditorBusy(EditorError):
    """The preview process is answering another request: try again in a moment (never queued, so
    no request thread of the server waits behind a slow model)."""


def _child(mode, log, memory=None):
    return children.spawn(mode, log=log, memory=memory)


class PreviewWorker:
    """One long-lived `serve` child; requests are answered in order; a dead child is replaced."""

    def __init__(self, log, memory=lambda: None):
        self._log = log
        self._memory = memory
        self._proc = None
        self._lock = threading.Lock()

    def request(self, req, timeout=PREVIEW_TIMEOUT):
        if not self._lock.acquire(blocking=False):
            raise EditorBusy("the preview is busy with another request; try again in a moment")
        try:
            return self._request(req, timeout)
        finally:
            self._lock.release()

    def _request(self, req, timeout):
        if self._proc is None or self._proc.poll() is not None:
            self._proc = _child("serve", self._log, self._memory())
        proc = self._proc
        with children.deadline(proc, timeout) as expired:
            try:
                proc.stdin.write(json.dumps(req) + "\n")
                proc.stdin.flush()
                line = proc.stdout.readline()
            except (BrokenPipeError, OSError):
                line = ""
        if not line:
            code = proc.wait()
            self._proc = None
            if expired.is_set():
                return {"ok": False, "kind": "timeout", "error": "the preview took longer than %d s" % timeout}
            return {"ok": False, "kind": "internal", "error": "the preview process stopped (exit %s) %s; it "
                    "restarts on the next change" % (code, children.last_line(self._log))}
        return json.loads(line)

    def close(self):
        with self._lock:
            if self._proc is not None and self._proc.poll() is None:
                self._proc.kill()
                self._proc.wait()
            self._proc = None


class Editor:
    """Preview requests and generation jobs for the plugin.

    `on_update(job)` is called (from a reader thread) whenever the job's state changes;
    `on_finished(job, result)` once a generation succeeded, to store its files; it returns what
    to add to the job (paths of the stored files) or raises to fail the job.
    """

    def __init__(self, work_folder, on_update=None, on_finished=None, logger=None, memory=lambda: None):
        """`memory()`: the address space (bytes) each child may take, None for no limit."""
        self.work = os.path.join(work_folder, "editor")
        os.makedirs(self.work, exist_ok=True)
        self._memory = memory
        self.preview_worker = PreviewWorker(os.path.join(self.work, "preview.log"), memory)
        self._on_update = on_update or (lambda job: None)
        self._on_finished = on_finished or (lambda job, result: {})
        self._logger = logger
        self._lock = threading.Lock()
        self._job = None
        self._proc = None
        self._counter = 0

    # -- previews
    def model(self, path, params, gauge, max_faces, label=None):
        return self.preview_worker.request({"op": "model", "path": path, "params": params, "gauge": gauge,
                                            "max_faces": max_faces, "label": label})

    def preview(self, path, params, gauge, max_faces, settings, layer_height, label=None):
        return self.preview_worker.request({"op": "preview", "path": path, "params": params, "gauge": gauge,
                                            "max_faces": max_faces, "settings": settings,
                                            "layer_height": layer_height, "label": label})

    def outline(self, svg):
        """An own cell outline's points from the text of an SVG file (read in the preview child)."""
        return self.preview_worker.request({"op": "outline", "svg": svg})

    # -- generation
    def job(self):
        with self._lock:
            return dict(self._job) if self._job else None

    def start(self, path, params, gauge, max_faces, name, model_name, layer_height=0.2, timeout=1800, owner=None,
              settings=None):
        """Start generating a design; `settings`: the engine settings (nested) its figures use."""
        with self._lock:
            if self._job and self._job["state"] == "running":
                raise EditorError("a design is being generated already; cancel it or wait")
            self._counter += 1
            out = tempfile.mkdtemp(prefix="job-", dir=self.work)
            job_id = "%d-%d" % (int(time.time()), self._counter)
            self._job = {"id": job_id, "state": "running", "stage": "starting", "progress": 0.0, "name": name,
                         "model": model_name, "started": time.time(), "error": None, "result": None,
                         "owner": owner}
            log = os.path.join(self.work, "generate.log")
            try:
                proc = _child("generate", log, self._memory())
            except OSError as exc:
                # a job that never started must not stay "running" and block the next one
                self._job.update(state="failed", error="the worker could not start: %s" % exc.strerror)
                shutil.rmtree(out, ignore_errors=True)
                raise EditorError(self._job["error"]) from None
            self._proc = proc
        req = {"path": path, "params": params, "gauge": gauge, "max_faces": max_faces, "out": out, "name": name,
               "model_name": model_name, "label": model_name, "layer_height": layer_height, "settings": settings}
        thread = threading.Thread(target=self._run, args=(job_id, proc, req, out, timeout, log), daemon=True)
        thread.start()
        self._on_update(self.job())
        return self.job()

    def cancel(self):
        with self._lock:
            if not self._job or self._job["state"] != "running":
                raise EditorError("no design is being generated")
            self._job["state"] = "cancelling"
            proc = self._proc
        proc.kill()

    def _run(self, job_id, proc, req, out, timeout, log):
        result, expired = children.converse(
            proc, req, timeout, lambda msg: self._update(job_id, stage=msg.get("stage"), progress=msg.get("progress")))
        err = children.tail(log)
        with self._lock:
            cancelled = self._job and self._job["id"] == job_id and self._job["state"] == "cancelling"
        try:
            if cancelled:
                self._finish(job_id, "cancelled", None, None)
            elif result is None:
                reason = ("it took longer than %d s (setting editor.timeout)" % timeout if expired else
                          "the design process stopped (exit %s) %s" % (proc.returncode, children.last_line(log)))
                if self._logger:
                    self._logger.error("Design generation failed: %s\n%s", reason, err)
                self._finish(job_id, "failed", reason, None)
            elif not result.get("ok"):
                self._finish(job_id, "failed", result.get("error"), None, kind=result.get("kind"))
            else:
                try:
                    stored = self._on_finished(self.job(), result) or {}
                except Exception as exc:
                    if self._logger:
                        self._logger.exception("Storing the design failed")
                    self._finish(job_id, "failed", "storing the design failed: %s" % exc, None)
                else:
                    result.update(stored)
                    self._finish(job_id, "done", None, result)
        finally:
            shutil.rmtree(out, ignore_errors=True)

    def _update(self, job_id, **changes):
        with self._lock:
            if not self._job or self._job["id"] != job_id:
                return
            if changes.get("progress") is None:
                changes.pop("progress", None)
            self._job.update(changes)
            job = dict(self._job)
        self._on_update(job)

    def _finish(self, job_id, state, error, result, kind=None):
        with self._lock:
            if not self._job or self._job["id"] != job_id:
                return
            self._job.update(state=state, error=error, kind=kind, result=result, finished=time.time(),
                             progress=1.0 if state == "done" else self._job["progress"])
            self._proc = None
            job = dict(self._job)
        self._on_update(job)

    def close(self):
        self.preview_worker.close()
        with self._lock:
            proc = self._proc
        if proc is not None and proc.poll() is None:
            proc.kill()
