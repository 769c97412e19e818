"""Design back end of magnetophoretic displays: models -> shells with cells, and where to inject.

Pure geometry: no OctoPrint import. Units are mm and µl (= mm³) throughout.
"""

__version__ = "0.1.0"
