"""File content quoted in messages: short, on one line, control characters escaped.

Messages reach the log, the CLI's terminal and (as text, never markup) the browser; what a file
says is shown as a Python literal cut to `limit` characters, so a line of a G-code file can
neither run on for megabytes nor carry a line break or a terminal escape into them.
"""


def shown(text, limit=60):
    """repr() of `text` (str or bytes, decoded leniently), at most about `limit` characters."""
    if isinstance(text, bytes):
        text = text.decode("utf-8", "replace")
    text = str(text)
    if len(text) > limit:
        return repr(text[:limit]) + "…"
    return repr(text)


def printable(text, limit=300):
    """`text` (str or bytes, decoded leniently) as it reads, every character that does not print
    (control characters, a terminal's escapes) as U+FFFD, cut to `limit` characters: a line a
    printer said, kept to be read again (repr would quote it)."""
    if isinstance(text, bytes):
        text = text.decode("utf-8", "replace")
    return "".join(ch if ch.isprintable() else "\ufffd" for ch in str(text)[:limit])
