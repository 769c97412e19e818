"""The injection engine end to end: scan, plan, render, splice; the entry point of CLI and plugin.

The output is the input with every line unchanged and in order plus the inserted blocks. It is
written to a temporary file beside the destination and moved into place only when complete, so
an error never leaves a partial file and never touches the input.
"""

import hashlib
import os
from geometry.atomic import replacing

from .. import __version__
from . import mark, mixture
from .estimate import strategy
from .plan import make_plan
from .render import RenderError, render_block, render_header
from .scan import scan_file

COPY_CHUNK = 1 << 20


def plan_file(gcode_path, design, settings, progress=None):
    """(scan, plan) of a G-code file for a design, without writing anything."""
    scan = scan_file(gcode_path, progress=progress)
    if scan.processed:
        return scan, None
    return scan, make_plan(scan, design, settings)


def inject_file(gcode_path, design, settings, out_path, progress=None):
    """Write the injected G-code of `gcode_path` to `out_path`; return the report (dict).

    An already processed file is copied unchanged (report["already_processed"] is True).
    Raises scan.GcodeError (and its subclasses) or render.RenderError with a one-line reason.
    """
    report_progress = progress or (lambda fraction: None)
    if os.path.lexists(out_path) and not os.path.isfile(out_path):
        # the output replaces what is there: never a device, a folder or a pipe
        raise OSError("the output %s exists and is not a regular file" % out_path)
    scan, plan = plan_file(gcode_path, design, settings, progress=lambda f: report_progress(0.6 * f))
    if plan is None:
        if os.path.abspath(gcode_path) != os.path.abspath(out_path):
            _splice(gcode_path, out_path, [], report_progress)
        return {"version": __version__, "already_processed": True, "gcode": os.path.basename(gcode_path)}
    inserts = []
    added = 0.0
    block_reports = []
    for block in plan.blocks:
        phases = {}
        lines, seconds = render_block(block, block.layer.state, plan, settings, phases=phases)
        inserts.append((block.layer.end, lines))
        added += seconds
        block_reports.append({"layer": block.layer.number, "layer_index": block.layer.index,
                              "cells": [c.id for c in block.cells], "liquid_ul": round(block.liquid, 2),
                              "refill": block.refill, "seconds": round(seconds, 1),
                              "purge_ul": round(block.purge_ul(settings), 2),
                              "phases": {k: round(v, 2) for k, v in phases.items()}})
    grams = mixture.grams(plan.liquid_ul / 1000.0, settings["syringe.mixture"])
    header = _encode(render_header(plan, design, settings, added, grams), scan.line_ending)
    report_progress(0.8)
    # the header is the first insert: in the output, it begins where it is inserted in the input
    seal = scan.header_end + header.index(b"sha256=" + mark.ZEROS) + len(b"sha256=")
    _splice(gcode_path, out_path, [(scan.header_end, header)] +
            [(pos, _encode(lines, scan.line_ending)) for pos, lines in inserts],
            lambda f: report_progress(0.8 + 0.2 * f), seal=seal)
    report = _report(gcode_path, design, settings, scan, plan, block_reports, added, grams)
    report["strategies"] = _strategies(plan, added, settings)
    return report


def _strategies(plan, added, settings):
    """What the chosen strategy gives, and with fewest_stops what the paper's rule would have:
    blocks, added time (its blocks written and timed, not kept), liquid purged, fill."""
    chosen = settings["planning.strategy"]
    out = {chosen: _summary(plan.blocks, added, settings)}
    if plan.paper_blocks is not None:
        try:
            seconds = sum(render_block(b, b.layer.state, plan, settings)[1] for b in plan.paper_blocks)
        except RenderError:
            return out
        out["highest"] = _summary(plan.paper_blocks, seconds, settings)
    return out


def _summary(blocks, seconds, settings):
    return strategy(len(blocks), seconds, [c.fill for b in blocks for c in b.cells], settings,
                    purge_ul=sum(b.purge_ul(settings) for b in blocks))


def _encode(lines, ending):
    return ending.join(line.encode("utf-8") for line in lines) + ending


def _splice(src, dst, inserts, progress, seal=None):
    """Copy `src` to `dst`, adding bytes at the given offsets [(offset, bytes)] (sorted). `seal`:
    the output's offset of the processed mark's digest (mark.py), filled in from what was written."""
    inserts = sorted(inserts, key=lambda item: item[0])
    hasher = hashlib.sha256() if seal is not None else None
    size = os.path.getsize(src)
    with open(src, "rb") as inp, replacing(dst, binary=True) as out:
        write = out.write if hasher is None else (lambda data: (hasher.update(data), out.write(data)))
        pos = 0
        for offset, data in inserts + [(size, b"")]:
            remaining = offset - pos
            while remaining > 0:
                chunk = inp.read(min(COPY_CHUNK, remaining))
                if not chunk:
                    raise IOError("the input file changed while it was processed")
                write(chunk)
                remaining -= len(chunk)
            pos = offset
            write(data)
            progress(pos / max(size, 1))
        if hasher is not None:
            mark.seal_at(out, seal, hasher)


def _report(gcode_path, design, settings, scan, plan, blocks, added, grams):
    by_index = {layer.index: layer for layer in scan.layers}
    cells = [{"id": t.id, "x": round(t.x, 3), "y": round(t.y, 3), "z": round(t.z, 3),
              "layer": by_index[t.layer].number, "layer_index": t.layer, "layer_thickness": round(t.thickness, 4),
              "volume_ul": round(t.volume, 2),
              "opening_mm": round(t.opening, 3), "fill": round(t.fill, 4)} for t in plan.targets]
    return {
        "version": __version__,
        "already_processed": False,
        "design": design.name,
        "gcode": os.path.basename(gcode_path),
        "generator": scan.generator,
        "settings_digest": settings.digest(),
        "registration": {"mesh": plan.registration.mesh, "offset": [round(v, 3) for v in plan.registration.offset],
                         "bottom": round(plan.registration.bottom, 3)},
        "warnings": plan.warnings,
        "cells": sorted(cells, key=lambda c: c["id"]),
        "not_injectable": [{"id": cid, "reason": reason} for cid, reason in plan.skipped],
        "blocks": blocks,
        "totals": {
            "cells": len(design.cells),
            "cells_injected": len(plan.targets),
            "cells_not_injectable": len(plan.skipped),
            "liquid_ml": round(plan.liquid_ul / 1000.0, 4),
            "cells_liquid_ml": round(sum(t.volume for t in plan.targets) / 1000.0, 4),
            "purge_ml": round(sum(b.purge_ul(settings) for b in plan.blocks) / 1000.0, 4),
            "blocks": len(plan.blocks),
            "refills": sum(1 for b in plan.blocks if b.refill),
            "added_time_s": round(added, 1),
            "mixture_g": {k: round(v, 3) for k, v in grams.items()},
            "mixture_ratio": mixture.ratio_text(settings["syringe.mixture"]),
        },
    }
