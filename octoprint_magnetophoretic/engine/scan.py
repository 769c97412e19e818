"""First pass over a slicer's G-code file: layers, their real tops, extents and the printer state at
every layer end, read as a stream in fixed-size chunks (memory does not grow with the file).

The reader of the slicer's format (`cura`, `prusa`: chosen from the header) follows each section;
this module feeds it the file, in two processes for large files. The data it returns is in
`layers`, the same whichever slicer wrote the file.
"""

import os
import re

from . import cura, mark, prusa
from .forked import fork_map, workers
from .layers import ForeignGcode, GcodeError, Layer, Scan  # noqa: F401 (this module's API)

#: The readers, each with `header(text, head)` (its facts, or None for another slicer's file) and a
#: `Scanner` whose `SECTION` marker begins each layer.
READERS = (cura, prusa)
#: Slicers whose G-code no reader takes, named in the refusal.
FOREIGN = ("Bambu Studio", "BambuStudio", "Simplify3D", "ideaMaker", "KISSlicer", "Slic3r", "IceSL", "Kiri:Moto")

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
        info = read_header(head, size)
        # processed: sealed by the engine (a copied mark line is not enough), or holding its
        # blocks (the sections find them): either way no blocks are added again
        info["processed"] = info["processed"] and mark.sealed(path, head)
        if parallel is None:
            parallel = size >= PARALLEL_MIN and workers() > 1
        if parallel:
            split = _split_point(handle, size, info["reader"].Scanner.SECTION)
            if split is not None:
                return _scan_parallel(path, handle, info, size, split, progress)
        scanner = info["reader"].Scanner(info)
        _feed(handle, scanner, 0, size, progress, size, final=True)
        return scanner.result(size)


def read_header(head, size):
    """What the first bytes `head` of a file of `size` bytes say: the reader for its slicer and
    the facts it needs ({"reader", "slicer", "generator", "flavor", "processed", "line_ending",
    "header_end"}). Raises ForeignGcode for another slicer's G-code, GcodeError for no G-code."""
    if size == 0:
        raise GcodeError("the file is empty")
    if head.startswith(b"GCDE"):
        raise GcodeError("this is binary G-code (.bgcode); export ASCII G-code (PrusaSlicer: Printer Settings > "
                         "General > Firmware > Supports binary G-code off)")
    if b"\0" in head:
        raise GcodeError("this is not G-code (binary data)")
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError as exc:
        # a chunk boundary may cut a multi-byte character; anything else is not text
        if exc.start < len(head) - 4:
            raise GcodeError("this is not G-code (not a text file)") from None
        text = head[:exc.start].decode("utf-8")
    for reader in READERS:
        info = reader.header(text, head)
        if info is not None:
            info.update(reader=reader, processed=mark.span(head) is not None,
                        line_ending=b"\r\n" if b"\r\n" in head[:4096] else b"\n")
            return info
    lower = text.lower()
    for name in FOREIGN:
        if re.search(r"generated (?:by|with) %s" % re.escape(name.lower()), lower) or \
                lower.startswith("; %s" % name.lower()):
            raise ForeignGcode("G-code from %s is not supported; slice the design's body with Cura or PrusaSlicer"
                               % name)
    if re.search(r"^\s*G[01]\s", text, re.M) or ";LAYER" in text:
        raise ForeignGcode("this G-code was not written by Cura or PrusaSlicer (no header of theirs)")
    raise GcodeError("this is not G-code (no G0/G1 moves in the first %d KiB)" % (len(head) >> 10))


def _feed(handle, scanner, start, stop, progress, size, final):
    """Feed the sections of bytes [start, stop) to `scanner`; `start` is 0 or a marker's newline."""
    section = scanner.SECTION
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
        cut = data.rfind(section)
        if cut <= 0:
            pending = data
            continue
        # sections begin at the reader's marker (b"\n;LAYER:" for Cura); keep the last (perhaps
        # incomplete) one pending
        at = 0
        while True:
            nxt = data.find(section, at + 1)
            if nxt < 0 or nxt > cut:
                break
            scanner.section(data[at:nxt], pending_offset + at, final=False)
            at = nxt
        pending = data[at:]
        pending_offset += at
        done += len(chunk)
        if progress:
            progress(min(done / max(size, 1), 1.0))


def _split_point(handle, size, section):
    """Offset of the newline of a `section` marker near the middle of the file, or None."""
    handle.seek(size // 2)
    data = handle.read(CHUNK)
    found = data.find(section)
    if found < 0:
        return None
    return size // 2 + found


def _scan_parallel(path, handle, info, size, split, progress):
    """Scan [0, split) here and [split, size) in a forked child, then join."""
    def half(which):
        if which == 0:
            scanner = info["reader"].Scanner(info)
            _feed(handle, scanner, 0, split, (lambda f: progress(f * split / size)) if progress else None, split,
                  final=False)
            return scanner
        rest = info["reader"].Scanner(info)
        with open(path, "rb") as h:
            _feed(h, rest, split, size, None, size, final=True)
        return rest.export()

    scanner, rest = fork_map(half, [0, 1])
    scanner.join(rest, handle, split, size, _feed)
    if progress:
        progress(1.0)
    return scanner.result(size)
