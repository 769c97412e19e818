"""The slicers the plugin offers OctoPrint: CuraEngine (`cura`) and PrusaSlicer (`prusaslicer`) as
command lines without OctoPrint, their SlicerPlugins (`plugins`), and the second plugin that
offers PrusaSlicer (`prusa_plugin`: OctoPrint takes one slicer per plugin)."""
