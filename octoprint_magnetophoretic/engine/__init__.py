"""The injection engine: Cura G-code + a design in, G-code that fills every cell out.

Pure Python, no OctoPrint import: `scan` reads the file, `registration` finds the design in it,
`plan` decides the injections as data, `render` writes blocks, `rewrite` splices them in.
"""

from .rewrite import inject_file, plan_file  # noqa: F401
from .scan import ForeignGcode, GcodeError  # noqa: F401
from .settings import Settings, SettingsError  # noqa: F401
