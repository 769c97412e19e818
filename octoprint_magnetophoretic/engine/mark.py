"""The processed mark: the header line that says the engine wrote a file, sealed with a digest of the
whole file, so that the line copied into another file (a slicer's start G-code, an upload) or a
processed file edited afterwards does not pass for a processed one.

The line is `;MAGNETOPHORETIC PROCESSED <fields> sha256=<64 hex digits>`; the digest is the
SHA-256 of the file's bytes with those 64 digits read as zeros. The engine writes the line with
zeros, hashes what it writes and puts the digest in place at the end (`seal_at`); a file changed
later (a drawing appended) is sealed again by `reseal` (`seal` for a file on disk).
"""

import hashlib
import re

from .writer import MARK

PROCESSED = MARK + " PROCESSED"
ZEROS = b"0" * 64
#: Where the mark is looked for: the engine's header follows the slicer's first lines.
HEAD = 64 << 10
_LINE = re.compile(rb"^;MAGNETOPHORETIC PROCESSED [^\r\n]*?\bsha256=([0-9a-f]{64})[ \t]*\r?$", re.M)
#: What an injection block of the engine starts with: a file with blocks was processed once, and
#: gets none again (sealed or not).
BLOCK = b";MAGNETOPHORETIC BEGIN layer"
_CHUNK = 1 << 20


def line(fields):
    """The mark line (text) for `fields` ("version=… settings=… design=…"), its digest zeros."""
    return "%s %s sha256=%s" % (PROCESSED, fields, ZEROS.decode("ascii"))


def span(head):
    """(start, end) byte offsets of the digest in the first mark line of `head`, or None."""
    found = _LINE.search(head)
    return found.span(1) if found else None


def digest(path, where):
    """The SHA-256 (hex) of the file at `path` with the bytes [start, end) of `where` as zeros."""
    with open(path, "rb") as handle:
        return _digest(handle, where)


def _digest(handle, where):
    start, end = where
    h = hashlib.sha256()
    handle.seek(0)
    pos = 0
    for chunk in iter(lambda: handle.read(_CHUNK), b""):
        lo, hi = max(start - pos, 0), min(end - pos, len(chunk))
        if lo < hi:
            chunk = chunk[:lo] + b"0" * (hi - lo) + chunk[hi:]
        h.update(chunk)
        pos += len(chunk)
    return h.hexdigest()


def sealed(path, head=None):
    """Whether the file at `path` carries the engine's mark and is unchanged since (`head`: its
    first HEAD bytes, if read already). Only a file with a mark line is read whole."""
    if head is None:
        with open(path, "rb") as handle:
            head = handle.read(HEAD)
    where = span(head)
    return where is not None and digest(path, where).encode("ascii") == head[where[0]:where[1]]


def seal(path):
    """Put the digest of the file at `path` into its mark line (in place). False if it has none."""
    with open(path, "r+b") as handle:
        where = span(handle.read(HEAD))
        if where is None:
            return False
        reseal(handle, where)
    return True


def reseal(handle, where):
    """Put the digest of the open, readable and writable file `handle` into its mark line at
    `where` (`span`) once everything is written (a drawing appended to a sealed print)."""
    handle.flush()
    value = _digest(handle, where).encode("ascii")
    handle.seek(where[0])
    handle.write(value)


def seal_at(handle, offset, hasher):
    """Write the digest `hasher` made of everything written through it at `offset` of the open,
    writable `handle` (the engine hashes as it writes, so the file is not read again)."""
    handle.flush()
    handle.seek(offset)
    handle.write(hasher.hexdigest().encode("ascii"))
