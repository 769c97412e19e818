"""What the plugin refuses, as domain errors: the modules behind the HTTP layer raise these (never
Flask's `abort`), and `api.STATUS` is the one table that turns them into HTTP answers.
"""


class Refused(Exception):
    """A request refused with a reason for the user; `kind` names why (see `api.STATUS`)."""

    kind = "bad"

    def __init__(self, message, **extra):
        super().__init__(message)
        self.extra = extra


class BadRequest(Refused):
    kind = "bad"


class NotFound(Refused):
    kind = "missing"


class Forbidden(Refused):
    kind = "forbidden"


class Conflict(Refused):
    """The request is fine but the printer or the plugin is in a state that forbids it now."""

    kind = "conflict"


class Busy(Refused):
    """Every slot for this work is taken: try again shortly (nothing waits in a request thread)."""

    kind = "busy"


class Printing(Conflict):
    """The file would replace the one being printed."""

    kind = "printing"


class TooLarge(Refused):
    kind = "too_large"


class TimedOut(Refused):
    """A worker child took longer than its setting allows and was stopped."""

    kind = "timeout"


class Unavailable(Refused):
    """A worker child stopped without an answer (killed, out of memory, crashed): the server is
    fine, the work was not done."""

    kind = "unavailable"


def worker_failure(result, what):
    """The Refused for a worker's failed result message (`what`: "the drawing", "processing"):
    the user's input (400), the child's deadline (504) or its end without an answer (503)."""
    error = result.get("error") or "it failed"
    kind = result.get("kind")
    if kind == "busy":
        return Busy(error)
    if kind == "internal":
        if "took longer than" in error:
            return TimedOut("%s took too long: %s" % (what, error))
        return Unavailable("%s failed: %s" % (what, error))
    return BadRequest(error)
