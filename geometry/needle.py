"""Blunt needle gauges: gauge number -> outer / inner diameter.

Nominal regular-wall hypodermic tubing values (mm). Thin-wall dispensing tips share the outer
diameter but have a larger bore; only the outer diameter matters for fitting a cell opening.
"""

# gauge: (outer diameter mm, inner diameter mm)
GAUGES = {
    10: (3.404, 2.692),
    11: (3.048, 2.388),
    12: (2.769, 2.159),
    13: (2.413, 1.803),
    14: (2.108, 1.600),
    15: (1.829, 1.372),
    16: (1.651, 1.194),
    17: (1.473, 1.067),
    18: (1.270, 0.838),
    19: (1.067, 0.686),
    20: (0.9081, 0.603),
    21: (0.8192, 0.514),
    22: (0.7176, 0.413),
    23: (0.6414, 0.337),
    24: (0.5652, 0.311),
    25: (0.5144, 0.260),
    26: (0.4636, 0.260),
    27: (0.4128, 0.210),
}

#: The paper's mixture clogs needles finer than this gauge.
FINEST_RELIABLE_GAUGE = 14


def outer_diameter(gauge):
    """Outer diameter in mm of a needle of `gauge` (int, 10..27)."""
    return _row(gauge)[0]


def inner_diameter(gauge):
    """Inner diameter in mm of a regular-wall needle of `gauge`."""
    return _row(gauge)[1]


def _row(gauge):
    try:
        return GAUGES[int(gauge)]
    except (KeyError, ValueError, TypeError):
        raise ValueError(
            "needle gauge %r is not in the table (%d..%d Ga)" % (gauge, min(GAUGES), max(GAUGES))
        ) from None
