"""The display liquid: the paper's mixture of mineral oil, talc, iron powder and dye.

Weight ratio 25:35:40:1. Densities are handbook values (g/ml); the mixture's density assumes
the parts' volumes add up (no air), so the grams are an estimate for weighing out a batch.
"""

RATIO = (("mineral_oil", 25.0), ("talc", 35.0), ("iron_powder", 40.0), ("dye", 1.0))
DENSITY = {"mineral_oil": 0.85, "talc": 2.75, "iron_powder": 7.87, "dye": 1.0}


def density():
    """Density of the mixed liquid, g/ml."""
    mass = sum(w for _, w in RATIO)
    volume = sum(w / DENSITY[name] for name, w in RATIO)
    return mass / volume


def grams(volume_ml):
    """{component: grams} for `volume_ml` ml of mixture, plus 'total'."""
    total = volume_ml * density()
    mass = sum(w for _, w in RATIO)
    parts = {name: total * w / mass for name, w in RATIO}
    parts["total"] = total
    return parts
