"""Benchmark of design generation in the editor against the command line (not a test).

The bundled Stanford bunny (60 mm, Y up, the default 4 mm hexagons) designed three ways, each
timed from start to finish, best of `RUNS`, alternating so that a noisy machine hurts both alike:
- `magnetophoretic design` on the command line (a fresh process, as a user runs it);
- `POST /plugin/magnetophoretic/editor/generate` on a real `octoprint serve` (Virtual Printer),
  from the request until the job reads "done": the editor's worker child, the injectability check
  and both planning strategies' figures included;
- the editor's own stages, from the worker's messages: where the difference goes.

Target (issue #14): the editor within 1.3x the command line.
"""

import gzip
import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))
RUNS = 3
PARAMS = {"model_size": 60, "up": "y"}


def main():
    from octoserver import Server

    work = tempfile.mkdtemp(prefix="mag-bench-generate-")
    model = os.path.join(work, "stanford-bunny.obj")
    with gzip.open(os.path.join(ROOT, "samples", "stanford-bunny.obj.gz"), "rb") as src, open(model, "wb") as dst:
        shutil.copyfileobj(src, dst)
    server = Server(os.path.join(work, "octoprint")).start()
    try:
        r = server.upload(model, name="stanford-bunny.obj")
        assert r.status_code == 201, r.text
        cli, editor, stages = [], [], None
        for run in range(RUNS):
            out = os.path.join(work, "cli-%d" % run)
            t = time.perf_counter()
            subprocess.run([sys.executable, "-m", "octoprint_magnetophoretic.cli", "design", model, "-o", out,
                            "--size", str(PARAMS["model_size"]), "--up", PARAMS["up"]], check=True,
                           stdout=subprocess.DEVNULL, cwd=ROOT)
            cli.append(time.perf_counter() - t)
            seconds, seen = _generate(server, "bunny%d" % run)
            if not editor or seconds < min(editor):
                stages = seen
            editor.append(seconds)
        best_cli, best_editor = min(cli), min(editor)
        print("command line     %.1f s  (runs: %s)" % (best_cli, ", ".join("%.1f" % x for x in cli)))
        print("editor generate  %.1f s  (runs: %s)" % (best_editor, ", ".join("%.1f" % x for x in editor)))
        print("ratio            %.2f  (target <= 1.3)" % (best_editor / best_cli))
        print("editor stages    %s" % ", ".join("%s %.1f s" % kv for kv in stages))
    finally:
        server.stop()
        shutil.rmtree(work, ignore_errors=True)


def _generate(server, name):
    """Seconds from the request to the job's end, and [(stage, seconds)] as the job reported them."""
    editor = "/plugin/magnetophoretic/editor/"
    t = time.perf_counter()
    r = server.post(editor + "generate", json={"path": "stanford-bunny.obj", "name": name, "params": PARAMS})
    assert r.status_code == 200, r.text
    marks, job = [], None
    while True:
        job = server.get(editor + "job").json()["job"]
        now = time.perf_counter() - t
        stage = (job or {}).get("stage")
        if stage and (not marks or marks[-1][0] != stage):
            marks.append((stage, now))
        if job and job["state"] in ("done", "failed", "cancelled"):
            break
        time.sleep(0.05)
    assert job["state"] == "done", job
    end = time.perf_counter() - t
    spans = [(s, b - a) for (s, a), (_, b) in zip(marks, marks[1:] + [("end", end)])]
    return end, [("start", marks[0][1] if marks else end)] + spans


if __name__ == "__main__":
    main()
