"""First pass over a slicer's G-code file: layers, their real tops, extents and the printer state at
every layer end, read as a stream in fixed-size chunks (memory does not grow with the file).

The reader of the slicer's format (`cura`) follows each section; this module feeds it the file,
in two processes for large files. The data it returns is in `layers`.
"""

import os
import pickle
import threading

from .cura import SECTION
from .cura import Scanner as _Scanner
from .cura import read_header as _check_header
from .layers import ForeignGcode, GcodeError, Layer, Scan  # noqa: F401 (this module's API)

CHUNK = 4 << 20
HEAD_BYTES = 64 << 10
#: Files at least this large are scanned by two processes (this one and a forked child).
PARALLEL_MIN = 24 << 20


def scan_file(path, progress=None, parallel=None):
    """Scan the G-code file at `path`. Raises GcodeError for files it cannot process.

    `parallel` (default: large files, when this process may fork) scans the second half of the
    file in a forked child process while this one scans the first half.
    """
    with open(path, "rb") as handle:
        head = handle.read(HEAD_BYTES)
        size = os.fstat(handle.fileno()).st_size
        info = _check_header(head, size)
        if parallel is None:
            parallel = size >= PARALLEL_MIN and _may_fork()
        if parallel:
            split = _split_point(handle, size)
            if split is not None:
                result = _scan_parallel(path, handle, info, size, split, progress)
                if result is not None:
                    return result
        scanner = _Scanner(info)
        _feed(handle, scanner, 0, size, progress, size, final=True)
        return scanner.result(size)


def _feed(handle, scanner, start, stop, progress, size, final):
    """Feed the sections of bytes [start, stop) to `scanner`; `start` is 0 or a marker's newline."""
    handle.seek(start)
    if start == 0:
        pending = b"\n"  # a virtual newline so that line-anchored patterns match on the first line
        pending_offset = -1
    else:
        pending = b""
        pending_offset = start
    remaining = stop - start
    done = 0
    while True:
        chunk = handle.read(min(CHUNK, remaining)) if remaining > 0 else b""
        remaining -= len(chunk)
        data = pending + chunk
        if not chunk:
            scanner.section(data, pending_offset, final=final)
            return
        cut = data.rfind(SECTION)
        if cut <= 0:
            pending = data
            continue
        # sections begin at b"\n;LAYER:"; keep the last (perhaps incomplete) one pending
        at = 0
        while True:
            nxt = data.find(SECTION, at + 1)
            if nxt < 0 or nxt > cut:
                break
            scanner.section(data[at:nxt], pending_offset + at, final=False)
            at = nxt
        pending = data[at:]
        pending_offset += at
        done += len(chunk)
        if progress:
            progress(min(done / max(size, 1), 1.0))


def _may_fork():
    # forking a process that runs other threads can deadlock the child (held locks)
    return hasattr(os, "fork") and (os.cpu_count() or 1) > 1 and threading.active_count() == 1


def _split_point(handle, size):
    """Offset of the newline of a ;LAYER: marker near the middle of the file, or None."""
    handle.seek(size // 2)
    data = handle.read(CHUNK)
    found = data.find(SECTION)
    if found < 0:
        return None
    return size // 2 + found


def _scan_parallel(path, handle, info, size, split, progress):
    """Scan [0, split) here and [split, size) in a forked child, then join. None if the child failed."""
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        code = 0
        try:
            os.close(read_end)
            child = _Scanner(info)
            with open(path, "rb") as h:
                _feed(h, child, split, size, None, size, final=True)
            payload = pickle.dumps(("ok", child.export()), protocol=pickle.HIGHEST_PROTOCOL)
        except GcodeError as exc:
            payload = pickle.dumps(("error", str(exc)))
        except BaseException as exc:  # anything else: the parent scans alone
            payload = pickle.dumps(("crash", repr(exc)))
            code = 1
        try:
            with os.fdopen(write_end, "wb") as out:
                out.write(payload)
        finally:
            os._exit(code)
    os.close(write_end)
    try:
        scanner = _Scanner(info)
        _feed(handle, scanner, 0, split, (lambda f: progress(f * split / size)) if progress else None, split,
              final=False)
        with os.fdopen(read_end, "rb") as inp:
            payload = inp.read()
    finally:
        os.waitpid(pid, 0)
    try:
        kind, value = pickle.loads(payload)
    except Exception:
        return None
    if kind == "error":
        raise GcodeError(value)
    if kind != "ok":
        return None
    scanner.join(value, handle, split, size, _feed)
    if progress:
        progress(1.0)
    return scanner.result(size)
