"""What a cell too close to its neighbours becomes: the one policy `design` (on the exact solids) and
`preview` (on distances between centres) both follow.

Cells are taken in placement order; each keeps the first step of `STEPS` with which it leaves the
minimum wall to every earlier kept neighbour (and stays injectable), else it is dropped.
"""

#: Shrink steps applied to a cell too close to its neighbours before it is dropped.
SHRINK = (0.9, 0.8, 0.7)
#: Tapering the outer end first: on concave regions the cells' outer ends converge (at M', `depth`
#: out along diverging normals) while their feet on M are far enough apart.
OUTER_TAPER = (0.8, 0.6, 0.45)
#: What a cell tries, in order: (size factor, outer-end factor); the first is the cell as placed.
STEPS = ((1.0, 1.0),) + tuple((1.0, t) for t in OUTER_TAPER) + tuple((k, OUTER_TAPER[-1]) for k in SHRINK)


def resolve(count, attempt):
    """The step each of `count` cells keeps, in order: a list of (size factor, outer factor), or
    None for a dropped cell.

    `attempt(i, step)` says whether cell `i` fits with `step` against the cells kept before it:
    True (it keeps this step), False (try the next step) or None (no smaller step can help: drop).
    It is called for cell i only after every earlier cell's step is decided.
    """
    chosen = []
    for i in range(count):
        kept = None
        for step in STEPS:
            verdict = attempt(i, step)
            if verdict is None:
                break
            if verdict:
                kept = step
                break
        chosen.append(kept)
    return chosen
