"""OctoPrint-Magnetophoretic: print magnetophoretic displays (cells filled with an oil / iron
powder liquid by a syringe injector) from Cura G-code.

This module stays importable without OctoPrint: the engine (`octoprint_magnetophoretic.engine`)
and the CLI use none of it. OctoPrint calls `__plugin_load__`, which imports the plugin class.
"""

__version__ = "0.1.0"

__plugin_name__ = "Magnetophoretic"
__plugin_version__ = __version__
__plugin_description__ = "Injects magnetophoretic display liquid into printed cells, layer by layer"
__plugin_pythoncompat__ = ">=3.9,<4"


def __plugin_load__():
    from .plugin import load

    load(globals())
