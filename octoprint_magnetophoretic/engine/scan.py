"""First pass over a slicer's G-code file: layers, their real tops, extents and the printer state at
every layer end, read as a stream in fixed-size chunks (memory does not grow with the file).

The reader of the slicer's format (`cura`) follows each section; this module feeds it the file,
in two processes for large files. The data it returns is in `layers`.
"""

import os

from .cura import SECTION
from .cura import Scanner as _Scanner
from .cura import read_header as _check_header
from .forked import fork_map, workers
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
            parallel = size >= PARALLEL_MIN and workers() > 1
        if parallel:
            split = _split_point(handle, size)
            if split is not None:
                return _scan_parallel(path, handle, info, size, split, progress)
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


def _split_point(handle, size):
    """Offset of the newline of a ;LAYER: marker near the middle of the file, or None."""
    handle.seek(size // 2)
    data = handle.read(CHUNK)
    found = data.find(SECTION)
    if found < 0:
        return None
    return size // 2 + found


def _scan_parallel(path, handle, info, size, split, progress):
    """Scan [0, split) here and [split, size) in a forked child, then join."""
    def half(which):
        if which == 0:
            scanner = _Scanner(info)
            _feed(handle, scanner, 0, split, (lambda f: progress(f * split / size)) if progress else None, split,
                  final=False)
            return scanner
        rest = _Scanner(info)
        with open(path, "rb") as h:
            _feed(h, rest, split, size, None, size, final=True)
        return rest.export()

    scanner, rest = fork_map(half, [0, 1])
    scanner.join(rest, handle, split, size, _feed)
    if progress:
        progress(1.0)
    return scanner.result(size)
