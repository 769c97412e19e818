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
