"""The real Klipper host software (klippy in batch mode, `../shared/tools/klipper/klippy-check`)
replaying a G-code file against an Ender 3 Pro-like printer.cfg with the syringe as [extruder1];
and the same klippy answering over a pseudo-terminal (`Host`), as a printer answers OctoPrint."""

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


CONFIG = os.path.join(os.path.dirname(CHECK), "printer.cfg")


class Host:
    """klippy (the one klippy-check built) answering G-code lines over a pseudo-terminal, as it
    answers OctoPrint on a printer: `ask(line)` -> its answer lines up to its "ok". Its MCU
    output goes to a file (klippy's -o), so no hardware is needed; `config` is a printer.cfg.
    Without `attach`, the terminal (`tty`) is left for another program to talk over."""

    def __init__(self, folder, config=CONFIG, timeout=60.0, attach=True):
        import hashlib
        import time

        warm()
        with open(os.path.join(os.path.dirname(CHECK), "klipper-src.tar.gz"), "rb") as handle:
            stamp = hashlib.sha1(handle.read()).hexdigest()[:12]
        cache = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "klippy-check", stamp)
        if not os.path.isfile(os.path.join(cache, "klipper", "out", "klipper.dict")):
            raise RuntimeError("klippy-check has not built Klipper in %s" % cache)
        self.tty = os.path.join(str(folder), "printer-tty")
        self.proc = subprocess.Popen(
            [os.path.join(cache, "venv", "bin", "python"), "klippy/klippy.py", config, "-I", self.tty,
             "-o", os.path.join(str(folder), "mcu.out"), "-d", "out/klipper.dict",
             "-l", os.path.join(str(folder), "klippy.log")],
            cwd=os.path.join(cache, "klipper"), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        end = time.time() + timeout
        while not os.path.exists(self.tty):
            if time.time() > end or self.proc.poll() is not None:
                self.close()
                raise RuntimeError("klippy did not open its terminal")
            time.sleep(0.05)
        self.fd = None
        if not attach:  # (for another reader of the terminal: OctoPrint)
            return
        self.fd = os.open(self.tty, os.O_RDWR | os.O_NOCTTY)
        self.pending = b""
        try:
            while "Klipper state: Ready" not in " ".join(self.ask("M115", timeout)):
                if time.time() > end:
                    raise RuntimeError("klippy did not become ready")
        except RuntimeError:
            self.close()  # (no klippy left running behind a failed start)
            raise

    def ask(self, line, timeout=10.0):
        """klippy's answer lines (str) to one G-code `line`, its "ok" line last."""
        import select
        import time

        os.write(self.fd, (line + "\n").encode())
        out, end = [], time.time() + timeout
        while time.time() < end:
            while b"\n" in self.pending:
                one, self.pending = self.pending.split(b"\n", 1)
                out.append(one.decode("utf-8", "replace"))
                if out[-1].startswith("ok"):
                    return out
            if select.select([self.fd], [], [], 0.2)[0]:
                self.pending += os.read(self.fd, 4096)
        raise RuntimeError("klippy did not answer %r: %r" % (line, out))

    def close(self):
        if getattr(self, "fd", None) is not None:
            os.close(self.fd)
            self.fd = None
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
