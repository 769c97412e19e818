"""Files written whole or not at all: into a new file beside the target, then renamed over it, so
that a reader (OctoPrint's file list, a slicer, the next run) never sees half a file and an error
or a crash leaves the old one as it was. The only way this project writes a file it keeps.
"""

import json
import os
import secrets
from contextlib import contextmanager


@contextmanager
def replacing(path, binary=False):
    """A new file beside `path` opened for writing (binary 'w+b', else UTF-8 text with '\\n' line
    ends), put in place of `path` when the block ends without an error and removed when it does
    not. It is created as an ordinary file (0666 less the umask), never through a link."""
    folder = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(folder, ".%s.%s.part" % (os.path.basename(path)[:80], secrets.token_hex(6)))
    fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o666)
    try:
        if binary:
            handle = os.fdopen(fd, "w+b")
        else:
            handle = os.fdopen(fd, "w", encoding="utf-8", newline="\n")
        with handle:
            yield handle
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def write_json(path, data, indent=1):
    """`data` as JSON at `path`, replaced whole (`replacing`)."""
    with replacing(path) as handle:
        json.dump(data, handle, indent=indent)
