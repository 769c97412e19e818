"""Slices cached by content, so a test run slices each distinct input once.

A slice is keyed by everything that decides its bytes: the slicer's version line and the digest of
its executable, the digest of the printer definitions it reads, every option passed, and each
model's file name and bytes (PrusaSlicer names objects after their files). Entries live in
`.cache/slices/` (shared by every test of a run, by pytest-xdist's workers and by the next local
run; CI starts without one) and are written atomically under a lock, so two workers asking for the
same slice run the slicer once. `MAGNETOPHORETIC_SLICE_CACHE=0` turns the cache off.

Slicers see each model at a path named by its bytes (`stage`): CuraEngine writes the model's full
path into its `;MESH:` lines, so a slice from a test's temporary folder would differ from the same
slice made elsewhere. CuraEngine 4.13 is then deterministic: a cached slice is the fresh slice byte
for byte. PrusaSlicer 2.5 is not: two fresh slices of one model with one set of options differ in
the order of perimeter loops (and so in travel and the time estimate; the slicer's per-layer lists
fill in thread-arrival order, even on one core) besides the time in its first line;
`same_prusaslicer_slice` compares what stays the same from run to run.
"""

import fcntl
import hashlib
import json
import os
import re
import shutil
import subprocess
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FOLDER = os.path.join(ROOT, ".cache", "slices")
#: Bumped when what an entry holds changes (2: models staged by `stage`).
FORMAT = 2
_digests = {}


def enabled():
    return os.environ.get("MAGNETOPHORETIC_SLICE_CACHE", "1") not in ("0", "false", "no", "off")


def file_digest(path):
    """sha256 of a file's bytes, computed once per process for a given (path, size, mtime)."""
    st = os.stat(path)
    key = (os.path.abspath(path), st.st_size, st.st_mtime_ns)
    if key not in _digests:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        _digests[key] = h.hexdigest()
    return _digests[key]


def tree_digest(folder):
    """sha256 over the relative names and bytes of every file under `folder`."""
    key = ("tree", os.path.abspath(folder))
    if key not in _digests:
        h = hashlib.sha256()
        for base, dirs, files in sorted(os.walk(folder)):
            dirs.sort()
            for name in sorted(files):
                path = os.path.join(base, name)
                h.update(os.path.relpath(path, folder).encode() + b"\0" + file_digest(path).encode())
        _digests[key] = h.hexdigest()
    return _digests[key]


def slicer_identity(executable, version_args):
    """(version line, executable digest) of a slicer on PATH."""
    key = ("exe", executable)
    if key not in _digests:
        path = shutil.which(executable)
        proc = subprocess.run([path] + list(version_args), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              timeout=60)
        line = next((ln.strip() for ln in proc.stdout.decode("utf-8", "replace").splitlines()
                     if re.search(r"\d+\.\d+", ln) and ("version" in ln.lower() or "slicer" in ln.lower())), "")
        _digests[key] = (line, file_digest(os.path.realpath(path)))
    return _digests[key]


def stage(models):
    """The paths to slice `models` from: each file copied once to `.cache/slices/models/<digest>/`
    under its own name, so a slice does not depend on the folder a test made the model in."""
    staged = []
    for model in models:
        folder = os.path.join(FOLDER, "models", file_digest(model)[:32])
        target = os.path.join(folder, os.path.basename(model))
        if not os.path.isfile(target):
            os.makedirs(folder, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".model-", dir=folder)
            os.close(fd)
            shutil.copyfile(model, tmp)
            os.replace(tmp, target)
        staged.append(target)
    return staged


def key_of(identity, options, models, extra=None):
    """The cache key: a sha256 over the slicer's identity, its options, the models' names and bytes."""
    record = {"format": FORMAT, "slicer": identity, "options": options, "extra": extra,
              "models": [[[os.path.basename(m), file_digest(m)] for m in group] for group in models]}
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()


def cached(key, out, run):
    """Copy the cached slice `key` to `out`, or `run(path)` to make it first (under the key's lock,
    written atomically). Returns `out`."""
    if not enabled():
        return run(out)
    os.makedirs(FOLDER, exist_ok=True)
    entry = os.path.join(FOLDER, key + ".gcode")
    with open(os.path.join(FOLDER, key + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not os.path.isfile(entry):
            fd, tmp = tempfile.mkstemp(prefix=".slice-", suffix=".gcode", dir=FOLDER)
            os.close(fd)
            try:
                run(tmp)
                os.replace(tmp, entry)
            finally:
                if os.path.exists(tmp):
                    os.unlink(tmp)
    shutil.copyfile(entry, out)
    return out


def prusaslicer_facts(path):
    """What two PrusaSlicer 2.5 slices of the same model and options share exactly: the
    configuration block, the layers' heights, the object labels; and what varies a little with the
    loops' order: {"seconds": the time estimate, "filament_mm": the filament used}."""
    with open(path, "rb") as f:
        data = f.read()
    config = data[data.rindex(b"; prusaslicer_config = begin"):]
    heights = re.findall(rb"^;Z:([\d.]+)$", data, re.M)
    labels = sorted(set(re.findall(rb"^; printing object ([^\n]*)$", data, re.M)))
    filament = float(re.search(rb"^; filament used \[mm\] = ([\d.]+)$", data, re.M).group(1))
    t = re.search(rb"^; estimated printing time \(normal mode\) = (?:(\d+)h )?(?:(\d+)m )?(\d+)s$", data, re.M)
    seconds = sum(int(v or 0) * k for v, k in zip(t.groups(), (3600, 60, 1)))
    return {"config": config, "heights": heights, "labels": labels}, {"seconds": seconds, "filament_mm": filament}
