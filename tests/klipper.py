"""The real Klipper host software (klippy in batch mode, `../shared/tools/klipper/klippy-check`)
replaying a G-code file against an Ender 3 Pro-like printer.cfg with the syringe as [extruder1]."""

import os
import re
import shutil
import subprocess

from conftest import ROOT

CHECK = os.environ.get("MAGNETOPHORETIC_KLIPPY_CHECK") or os.path.normpath(
    os.path.join(ROOT, "..", "shared", "tools", "klipper", "klippy-check"))
_PROBLEM = re.compile(r"^\s*(\d+)\s+(.*\S)\s*$")
#: klippy killed by a signal (139: SIGSEGV, 134: SIGABRT), not a verdict on the G-code
CRASH = re.compile(r"klippy exit (139|134)\b")
#: Runs of a file alone after a crash before the crash is the answer.
RETRIES = 3


def available():
    return os.access(CHECK, os.X_OK) and all(shutil.which(t) for t in ("gcc", "make", "python3"))


def problems(path, timeout=1800):
    """{problem text: count} klippy reports for the file (empty: Klipper accepts every command).
    A klippy crash or a build failure raises."""
    return problems_of([path], timeout)[0]


_warm = False


def warm(timeout=1800):
    """klippy-check's cache built once, by one run alone (under a lock all test processes share):
    first runs side by side build into the same files (the tool unpacks Klipper afresh when its
    dictionary is missing; Klipper compiles its C helper to one temporary name and moves it into
    place), and a klippy that loads a helper another run is still writing crashes (SIGABRT
    "munmap_chunk(): invalid pointer", SIGSEGV), as fresh CI runs showed."""
    global _warm
    if _warm:
        return
    import fcntl
    import tempfile

    with open(os.path.join(tempfile.gettempdir(), "magnetophoretic-klippy-warm.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            with tempfile.NamedTemporaryFile("w", suffix=".gcode", delete=False) as tiny:
                tiny.write("G4 P1\n")
            try:
                subprocess.run([CHECK, tiny.name], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=timeout)
            finally:
                os.unlink(tiny.name)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    _warm = True


def _run_shifted(path, attempt, timeout):
    """klippy-check's output for `path` behind a leading comment line of `attempt`-dependent length."""
    import tempfile

    folder = tempfile.mkdtemp(prefix="klippy-retry-")
    copy = os.path.join(folder, os.path.basename(path))
    try:
        with open(path, "rb") as src, open(copy, "wb") as dst:
            dst.write(b"; klippy-check retry %d %s\n" % (attempt, b"x" * (37 * attempt)))
            shutil.copyfileobj(src, dst, 1 << 20)
        return subprocess.run([CHECK, copy], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              timeout=timeout).stdout.decode("utf-8", "replace")
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def problems_of(paths, timeout=1800):
    """`problems` of each file, the klippy runs side by side (each is one busy process)."""
    warm(timeout)
    procs = [subprocess.Popen([CHECK, path], stdout=subprocess.PIPE, stderr=subprocess.STDOUT) for path in paths]
    out = []
    for path, proc in zip(paths, procs):
        text = proc.communicate(timeout=timeout)[0].decode("utf-8", "replace")
        for attempt in range(RETRIES):
            if not CRASH.search(text):
                break
            # klippy itself crashed: its C helper corrupts the heap on some files ("munmap_chunk():
            # invalid pointer", "double free or corruption", a segfault), the same bytes every
            # time, while the same commands behind one more comment line replay cleanly (seen on a
            # fresh PrusaSlicer slice of the bunny: the crash went with the file's first 6 000
            # lines and came and went with our 6-line header comment). So: the same file behind a
            # comment of another length, alone; its answer counts (the commands are unchanged)
            text = _run_shifted(path, attempt + 1, timeout)
        out.append(verdict(text))
    return out


def verdict(text):
    """{problem: count} of klippy-check's output; RuntimeError when klippy did not finish."""
    if "klippy exit 0" not in text and "accepts every command" not in text:
        raise RuntimeError("klippy-check failed: %s" % text[-2000:])
    found = {}
    for line in text.splitlines():
        m = _PROBLEM.match(line)
        if m and not line.startswith("klippy"):
            found[m.group(2)] = int(m.group(1))
    return found
