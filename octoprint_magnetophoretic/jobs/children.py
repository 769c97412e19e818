"""Worker child processes: native code that aborts or runs out of memory ends the child, never the
OctoPrint server. A child reads one JSON job on stdin and writes JSON lines on stdout: progress,
then one result (a line with "ok"). Its stderr goes to a log file (a pipe nobody reads would fill
up and block it).
"""

import contextlib
import json
import os
import subprocess
import sys
import threading

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


#: Children run at a lower priority: their numpy and KD searches use every core, and a print's
#: serial traffic in the server must not wait for them (a Raspberry Pi has four cores in all).
NICE = 10


#: The one child entry point (`worker`): every job of the plugin runs as `python -m WORKER <job>`.
WORKER = "octoprint_magnetophoretic.jobs.worker"

#: The variables that set the BLAS libraries' thread counts (OpenBLAS, OpenMP, MKL).
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def spawn(job_name, log, memory=None):
    """Start the worker child for `job_name` with this checkout importable; stderr to the file `log`.

    `memory`: the child's address space limit in bytes (RLIMIT_AS, where the system has it): a
    hostile file that would take gigabytes ends the child with a MemoryError, not the server."""
    env = dict(os.environ)
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    # OpenBLAS (numpy's, scipy's) sizes a buffer per thread when it loads; under a tight address
    # space limit that fails and it hangs instead of raising (a 256 MB child sat until its deadline,
    # 120 s). The work here is small matrices and our own numpy loops: one BLAS thread loses nothing.
    for var in BLAS_THREADS:
        env.setdefault(var, "1")
    with open(log, "w", encoding="utf-8") as err:
        return subprocess.Popen([sys.executable, "-m", WORKER, job_name], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, stderr=err, env=env, text=True, bufsize=1,
                                preexec_fn=(lambda: _limit(memory)) if hasattr(os, "nice") else None)


def start(cmd, memory=None, **popen):
    """Start another program (a slicer) as a child like the worker: a lower priority and at most
    `memory` bytes of address space; text output. `popen`: subprocess.Popen's other arguments."""
    return subprocess.Popen(cmd, text=True, errors="replace",
                            preexec_fn=(lambda: _limit(memory)) if hasattr(os, "nice") else None, **popen)


def _limit(memory):
    try:
        os.nice(NICE)
    except OSError:
        pass
    if memory:
        try:
            import resource

            resource.setrlimit(resource.RLIMIT_AS, (int(memory), int(memory)))
        except (ImportError, ValueError, OSError):
            pass


def run(job_name, job, timeout, log, memory=None, on_progress=lambda msg: None):
    """One job in a new child: its result message, or {"ok": False, "kind": "internal", "error"}
    saying why there is none (it took too long, or it stopped: killed, out of memory, crashed).
    An exception `on_progress` raises ends the child and is raised here."""
    proc = spawn(job_name, log=log, memory=memory)
    try:
        result, expired = converse(proc, job, timeout, on_progress)
    except BaseException:  # `on_progress` refused what the child said so far: the child is not needed
        proc.kill()
        proc.wait()
        raise
    if result is None:
        reason = "it took longer than %d s" % timeout if expired else \
            "it stopped (exit %s) %s" % (proc.returncode, last_line(log))
        result = {"ok": False, "error": reason.strip(), "kind": "internal"}
    return result


@contextlib.contextmanager
def deadline(proc, timeout):
    """Kill `proc` if the block takes longer than `timeout` s (None: no deadline); yields an Event
    that says whether it did (a child killed by someone else is not one that ran out of time)."""
    expired = threading.Event()
    if timeout is None:
        yield expired
        return

    def expire():
        expired.set()
        proc.kill()

    timer = threading.Timer(timeout, expire)
    timer.start()
    try:
        yield expired
    finally:
        timer.cancel()


def converse(proc, job, timeout, on_progress):
    """Send `job` to `proc`, hand every progress line to `on_progress(msg)` and wait for the end.

    Returns (result message or None, True if the child was killed for taking over `timeout` s).
    """
    with deadline(proc, timeout) as expired:
        return _converse(proc, job, on_progress), expired.is_set()


def _converse(proc, job, on_progress):
    result = None
    try:
        proc.stdin.write(json.dumps(job))
        proc.stdin.close()
        for line in proc.stdout:
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if "ok" in msg:
                result = msg
            else:
                on_progress(msg)
        proc.wait()
    except (BrokenPipeError, OSError):
        proc.kill()
        proc.wait()
    return result


def tail(log, chars=2000):
    """The end of a child's log, or ''."""
    try:
        with open(log, "r", encoding="utf-8", errors="replace") as handle:
            return handle.read()[-chars:]
    except OSError:
        return ""


def last_line(log):
    lines = tail(log).strip().splitlines()
    return lines[-1] if lines else ""


def emit(obj):
    """In a child: write one JSON line to stdout, at once (the parent reads as it goes)."""
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()
