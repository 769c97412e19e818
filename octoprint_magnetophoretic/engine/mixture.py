"""The display liquid: the paper's mixture of mineral oil, talc, iron powder and dye.

Two mixtures by weight (`syringe.mixture`): the paper's 25:35:40:1 ("hold"), thick enough that the
powder stays where the magnet left it, and 20:20:40:1 ("shake"), the paper's bound for
shake-to-erase: the powder spreads again when the display is shaken (for cells the eraser cannot
reach from inside), but it settles and the picture fades within about 5 minutes. Densities are
handbook values (g/ml); the mixture's density assumes the parts' volumes add up (no air), so the
grams are an estimate for weighing out a batch.
"""

RATIOS = {
    "hold": (("mineral_oil", 25.0), ("talc", 35.0), ("iron_powder", 40.0), ("dye", 1.0)),
    "shake": (("mineral_oil", 20.0), ("talc", 20.0), ("iron_powder", 40.0), ("dye", 1.0)),
}
RATIO = RATIOS["hold"]
DENSITY = {"mineral_oil": 0.85, "talc": 2.75, "iron_powder": 7.87, "dye": 1.0}


def ratio_text(kind="hold"):
    """The weight ratio as the paper writes it, e.g. "25:35:40:1"."""
    return ":".join("%g" % w for _, w in RATIOS[kind])


def density(kind="hold"):
    """Density of the mixed liquid, g/ml."""
    mass = sum(w for _, w in RATIOS[kind])
    volume = sum(w / DENSITY[name] for name, w in RATIOS[kind])
    return mass / volume


def grams(volume_ml, kind="hold"):
    """{component: grams} for `volume_ml` ml of mixture, plus 'total'."""
    total = volume_ml * density(kind)
    mass = sum(w for _, w in RATIOS[kind])
    parts = {name: total * w / mass for name, w in RATIOS[kind]}
    parts["total"] = total
    return parts
