"""The plugin "Magnetophoretic PrusaSlicer": PrusaSlicer as OctoPrint's slicer for designs.

OctoPrint takes one SlicerPlugin per plugin, so this second plugin of the package offers it (the
implementation is `slicing.PrusaSlicer`; the main plugin keeps its settings and processes the
result like any upload).
"""

from .. import __version__

__plugin_name__ = "Magnetophoretic PrusaSlicer"
__plugin_version__ = __version__
__plugin_description__ = "PrusaSlicer with the paper's adjustments for magnetophoretic designs"
__plugin_pythoncompat__ = ">=3.9,<4"


def __plugin_load__():
    from .plugins import PrusaSlicer

    globals()["__plugin_implementation__"] = PrusaSlicer()
