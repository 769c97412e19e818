"""A processed print's injection state at a file position: which phase, block and cell, the liquid
used and left in the syringe, and the time to the next block and the next refill.

`index_file` reads the processed file once (its `;MAGNETOPHORETIC` marks and the slicer's time
marks, with their byte offsets); `state_at` is then a pure function of the position OctoPrint
has sent up to (the end of the last line sent), so a reconnect, a page reload or a restart gives
the same state from the same position. A mark is passed once a line after it has been sent (the
mark itself is a comment, never sent).

Units: offsets bytes, volumes µl inside (ml in the state), times seconds (the slicer's estimate
plus the blocks' own estimate, times `pace`: how much slower the real printer runs).
"""

import bisect
import math
import os
import re
from dataclasses import dataclass, field

from .prusa import duration_seconds

MARK = rb";MAGNETOPHORETIC "
#: What one pass looks for: our marks, Cura's layer and time marks, PrusaSlicer's layer marks,
#: M73 progress lines and the estimate comment at its end.
_LINE = re.compile(rb"^(?:;MAGNETOPHORETIC [^\r\n]*|;TIME_ELAPSED:[^\r\n]*|;TIME:[^\r\n]*|;LAYER:-?\d+|;LAYER_CHANGE"
                   rb"|;Z:[^\r\n]*|M73 [^\r\n]*|; estimated printing time \(normal mode\)[^\r\n]*)", re.M)
_WORDS = re.compile(rb"(\w+)=(\S+)")
CHUNK = 1 << 20  # one regex call per MB: the serial thread is never held long (the GIL)
#: A file with more marks than this is not followed (a hostile or broken file; the print goes on).
MAX_MARKS = 2_000_000
#: A block's phases in order: a block that stops for a refill parks and waits first (refill).
PHASES = ("plastic", "refill", "to_dump", "purging", "injecting", "wiping", "done")


class ProgressError(ValueError):
    """The file cannot be followed (no blocks, too many marks, unreadable)."""


@dataclass
class Cell:
    id: int
    volume_ul: float
    x: float
    y: float
    z: float
    at: int             # offset of its INJECT mark
    done_at: int = 0    # offset of the next mark: the cell is filled once a line after it is sent


@dataclass
class Block:
    number: int         # 1-based, in print order
    layer: int          # the slicer's layer number it follows
    begin: int
    end: int = 0
    liquid_ul: float = 0.0
    seconds: float = 0.0
    refill_line: int = None   # offset of the line that stops for the refill (None: no refill)
    refill_mark: int = None
    needle_down: int = None
    purge: int = None
    purge_ul: float = 0.0
    needle_up: int = None
    cells: list = field(default_factory=list)


@dataclass
class PrintIndex:
    size: int
    blocks: list
    initial_ml: float = None
    capacity_ml: float = None
    reserve_ml: float = None
    layers: tuple = ((), (), ())     # (offsets, numbers, z or None) of the slicer's layer starts
    times: tuple = ((), ())          # (offsets, seconds) of the whole print, blocks included

    @property
    def total_s(self):
        """The whole print's estimate in seconds, None when the file has none."""
        return self.times[1][-1] if len(self.times[0]) else None

    def time_at(self, pos):
        """Estimated seconds of printing from the start to `pos` (None: the file has no estimate)."""
        offsets, seconds = self.times
        if len(offsets) < 2:
            return None
        i = bisect.bisect_right(offsets, pos)
        if i <= 0:
            return seconds[0]
        if i >= len(offsets):
            return seconds[-1]
        a, b = offsets[i - 1], offsets[i]
        return seconds[i - 1] + (seconds[i] - seconds[i - 1]) * (pos - a) / max(b - a, 1)

    def layer_at(self, pos):
        offsets, numbers, zs = self.layers
        i = bisect.bisect_right(offsets, pos) - 1
        return (numbers[i], zs[i]) if i >= 0 else (None, None)

    def public(self):
        """The plan as the browser draws it: each block's layer and cells (id, injection point)."""
        return {"blocks": [{"number": b.number, "layer": b.layer, "refill": b.refill_line is not None,
                            "liquid_ml": round(b.liquid_ul / 1000.0, 3),
                            "cells": [[c.id, c.x, c.y, c.z] for c in b.cells]} for b in self.blocks],
                "capacity_ml": self.capacity_ml}


def _words(text):
    return {k.decode(): v.decode() for k, v in _WORDS.findall(text)}


def _number(text, default=None):
    """A finite number from a mark's text, else `default` (NaN and infinity are no numbers here)."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        return default
    return value if math.isfinite(value) else default


def _float(words, key, default=None):
    return _number(words.get(key), default)


def _lines(path):
    """(offset, line) of every line `_LINE` matches, the file read in chunks cut at line ends."""
    with open(path, "rb") as f:
        base = 0
        rest = b""
        while True:
            data = f.read(CHUNK)
            buf = rest + data
            if not data:
                cut = len(buf)
            else:
                cut = buf.rfind(b"\n") + 1
            for m in _LINE.finditer(buf, 0, cut):
                yield base + m.start(), m.group(0)
            base += cut
            rest = buf[cut:]
            if not data:
                return


def index_file(path):
    """The PrintIndex of a processed G-code file (one read); ProgressError if it has no blocks."""
    size = os.path.getsize(path)
    blocks = []
    block = None
    layers_at, layer_numbers, layer_z = [], [], []
    slicer_times = []           # (offset, seconds) from Cura's TIME_ELAPSED or M73 percentages
    m73 = []
    block_clocks = []           # (offset, seconds) the engine estimated where the slicer gave no times
    total = None
    header = {}
    last_cell = None
    count = 0
    for at, line in _lines(path):
        count += 1
        if count > MAX_MARKS:
            raise ProgressError("the file has more than %d marks" % MAX_MARKS)
        if line.startswith(MARK):
            body = line[len(MARK):]
            word = body.split(b" ", 1)[0]
            w = _words(body)
            if word == b"BEGIN" and body.startswith(b"BEGIN layer="):
                block = Block(number=len(blocks) + 1, layer=int(_float(w, "layer", 0)), begin=at,
                              liquid_ul=_float(w, "liquid_ul", 0.0))
                blocks.append(block)
                clock = _float(w, "clock_s")  # (a finite number or None)
                if clock is not None and clock >= 0:
                    block_clocks.append((at, clock))
                last_cell = None
            elif block is None:
                if word == b"syringe":
                    header = w
                continue
            elif word == b"INJECT":
                cell = Cell(int(_float(w, "cell", -1)), _float(w, "volume_ul", 0.0), _float(w, "x", 0.0),
                            _float(w, "y", 0.0), _float(w, "z", 0.0), at)
                if last_cell is not None:
                    last_cell.done_at = at
                block.cells.append(cell)
                last_cell = cell
            elif word == b"PURGE":
                block.purge, block.purge_ul = at, _float(w, "volume_ul", 0.0)
            elif word == b"NEEDLE_DOWN":
                block.needle_down = at
            elif word == b"NEEDLE_UP":
                block.needle_up = at
                if last_cell is not None:
                    last_cell.done_at = at
                last_cell = None
            elif word == b"REFILL":
                block.refill_mark = at
            elif word == b"END" and body.startswith(b"END layer="):
                block.end = at
                block.seconds = _float(w, "seconds", 0.0)
                if last_cell is not None:
                    last_cell.done_at = at
                block = last_cell = None
        elif line.startswith(b";TIME_ELAPSED:"):
            t = _number(line[14:].decode("ascii", "replace"))
            if t is not None:
                slicer_times.append((at, t))
        elif line.startswith(b";TIME:"):
            total = _number(line[6:].decode("ascii", "replace"), total)
        elif line.startswith(b";LAYER:"):
            layers_at.append(at)
            layer_numbers.append(int(line[7:]))
            layer_z.append(None)
        elif line == b";LAYER_CHANGE":
            layers_at.append(at)
            layer_numbers.append(len(layer_numbers))
            layer_z.append(None)
        elif line.startswith(b";Z:") and layers_at and layer_z[-1] is None:
            layer_z[-1] = _number(line[3:].decode("ascii", "replace"))
        elif line.startswith(b"M73 "):
            p = re.search(rb"\bP(\d+(?:\.\d+)?)", line)
            if p:
                m73.append((at, float(p.group(1))))
        elif line.startswith(b"; estimated printing time"):
            total = duration_seconds(line) or total
    if not blocks:
        raise ProgressError("the file has no injection blocks")
    if any(b.end == 0 for b in blocks):
        raise ProgressError("an injection block has no end mark: the file is cut short")
    _refill_lines(path, blocks)
    _layer_heights(path, layers_at, layer_z)
    if not slicer_times and m73 and total:
        slicer_times = [(at, total * p / 100.0) for at, p in m73]
    if not slicer_times and block_clocks:
        # PrusaSlicer without M73: its total shared out by the moves' times, at each block
        slicer_times = block_clocks
    index = PrintIndex(size=size, blocks=blocks, initial_ml=_float(header, "initial_ml"),
                       capacity_ml=_float(header, "capacity_ml"), reserve_ml=_float(header, "reserve_ml"),
                       layers=(layers_at, layer_numbers, layer_z))
    index.times = _timeline(size, blocks, slicer_times, total)
    return index


def _refill_lines(path, blocks):
    """Each refill block's stop line: the line just before its REFILL mark."""
    with open(path, "rb") as f:
        for b in blocks:
            at = b.refill_mark
            if at is None:
                continue
            start = max(b.begin, at - 512)
            f.seek(start)
            before = f.read(at - start).rstrip(b"\r\n")
            b.refill_line = start + before.rfind(b"\n") + 1


_Z = re.compile(rb"^G[01] [^;\r\n]*?Z(-?\d+(?:\.\d*)?)", re.M)
_EXTRUDE = re.compile(rb"^G1 [^;\r\n]*?X[^;\r\n]*?E", re.M)


def _layer_heights(path, offsets, zs):
    """Heights of the layers whose mark says none (Cura's ;LAYER:): the Z in effect at the layer's
    first extrusion (Cura moves to it at the end of the layer before, or in the layer's first move)."""
    window = 4096
    with open(path, "rb") as f:
        for i, at in enumerate(offsets):
            if zs[i] is not None:
                continue
            f.seek(at)
            ahead = f.read(window)
            first = _EXTRUDE.search(ahead)
            forward = [m for m in _Z.finditer(ahead, 0, first.start() if first else len(ahead))]
            if forward:
                zs[i] = float(forward[-1].group(1))
                continue
            start = max(0, at - window)
            f.seek(start)
            behind = list(_Z.finditer(f.read(at - start)))
            zs[i] = float(behind[-1].group(1)) if behind else (zs[i - 1] if i else None)


def _timeline(size, blocks, slicer, total):
    """(offsets, seconds) for the whole print: the slicer's anchors (its times leave the blocks
    out) shifted by the blocks before them, each block from its begin to its end taking its
    seconds. Without any slicer time, ([], []) unless a total is known (then bytes stand in)."""
    if not slicer and not total:
        return [], []
    anchors = [(0, 0.0)] + sorted(slicer)
    if total and total > anchors[-1][1]:
        anchors.append((size, total))
    offsets, seconds = [], []
    added = 0.0
    k = 0
    for a, t in anchors:
        while k < len(blocks) and blocks[k].begin < a:
            b = blocks[k]
            base = _interp(anchors, b.begin, blocks) + added
            offsets += [b.begin, b.end]
            seconds += [base, base + b.seconds]
            added += b.seconds
            k += 1
        offsets.append(a)
        seconds.append(t + added)
    while k < len(blocks):
        b = blocks[k]
        base = seconds[-1]
        offsets += [b.begin, b.end]
        seconds += [base, base + b.seconds]
        k += 1
    # monotone: equal offsets keep their order, a time never decreases
    for i in range(1, len(seconds)):
        seconds[i] = max(seconds[i], seconds[i - 1])
    return offsets, seconds


def _interp(anchors, pos, blocks):
    """The slicer's time at `pos` (the blocks' bytes do not count)."""
    shift = lambda at: at - sum(b.end - b.begin for b in blocks if b.end <= at)  # noqa: E731
    i = bisect.bisect_right([a for a, _ in anchors], pos)
    if i <= 0:
        return 0.0
    if i >= len(anchors):
        return anchors[-1][1]
    (a, ta), (b, tb) = anchors[i - 1], anchors[i]
    sa, sb, sp = shift(a), shift(b), shift(pos)
    return ta + (tb - ta) * (sp - sa) / max(sb - sa, 1)


def state_at(index, pos, loaded=None, pace=1.0, capacity_ml=None, initial_ml=None, reserve_ml=None):
    """The injection state with every line up to byte `pos` sent (dict, the one shape the API,
    the browsers and the events use).

    `loaded`: {block number: ml loaded at that block's refill} (a refill with no entry loads the
    capacity, as the plan assumed); `pace`: real seconds per estimated second; the syringe's
    figures from the file's header, else the ones given (the current settings)."""
    loaded = loaded or {}
    capacity = index.capacity_ml if index.capacity_ml is not None else capacity_ml
    level = index.initial_ml if index.initial_ml is not None else (initial_ml if initial_ml is not None else capacity)
    reserve = index.reserve_ml if index.reserve_ml is not None else (reserve_ml or 0.0)
    level = (level or 0.0) * 1000.0
    used = 0.0
    cells_done = 0
    cells_total = sum(len(b.cells) for b in index.blocks)
    phase, current, cell, k = "plastic", None, None, None
    blocks_done = 0
    for b in index.blocks:
        if pos <= b.begin:
            break
        if b.refill_mark is not None and pos > b.refill_mark:
            level = 1000.0 * float(loaded.get(b.number, capacity or 0.0))
        if b.purge is not None and pos > b.purge:
            used += b.purge_ul
            level -= b.purge_ul
        for i, c in enumerate(b.cells):
            if pos > c.done_at:
                cells_done += 1
                used += c.volume_ul
                level -= c.volume_ul
            elif pos > c.at and cell is None:
                cell, k = c, i + 1
        if pos > b.end:
            blocks_done += 1
            continue
        current = b
        if cell is not None:
            phase = "injecting"
        elif b.needle_up is not None and pos > b.needle_up:
            phase = "wiping"
        elif b.purge is not None and pos > b.purge:
            phase = "purging"
        elif b.refill_line is not None and pos <= b.refill_mark:
            phase = "refill"  # parking, then (the stop line sent) waiting
        else:
            phase = "to_dump"
        break
    if blocks_done == len(index.blocks) and pos >= index.size:
        phase = "done"
    now = index.time_at(pos)
    ahead = [b for b in index.blocks if b.begin >= pos]
    after = lambda at: None if now is None else round(max(0.0, index.time_at(at) - now) * pace)  # noqa: E731
    nxt = ahead[0] if ahead else None
    refill = next((b for b in index.blocks if b.refill_line is not None and b.refill_mark >= pos), None)
    left_s = sum(b.seconds for b in ahead)
    if current is not None:
        span = max(current.end - current.begin, 1)
        left_s += current.seconds * max(0.0, (current.end - pos) / span)
    layer, z = index.layer_at(pos)
    state = {
        "phase": phase,
        "waiting": phase == "refill" and pos > current.refill_line,
        "block": current.number if current else None,
        "block_layer": current.layer if current else None,
        "blocks": len(index.blocks), "blocks_done": blocks_done,
        "cell": {"id": cell.id, "k": k, "of": len(current.cells)} if cell else None,
        "cells": cells_total, "cells_done": cells_done,
        "liquid_used_ml": round(used / 1000.0, 3),
        "syringe_ml": round(level / 1000.0, 3),
        "capacity_ml": capacity, "reserve_ml": reserve,
        "next_block": {"number": nxt.number, "layer": nxt.layer, "in_s": after(nxt.begin)} if nxt else None,
        "next_refill": None,
        "blocks_left_s": round(left_s * pace),
        "layer": layer, "z": z,
        "position": int(pos), "size": index.size,
        "remaining_s": None if now is None else round(max(0.0, index.total_s - now) * pace),
    }
    if refill is not None:
        need = _need_until_next_refill(index, refill)
        state["next_refill"] = {"block": refill.number, "layer": refill.layer, "in_s": after(refill.begin),
                                "load_ml": capacity, "need_ml": round(need / 1000.0, 3)}
    return state


def _need_until_next_refill(index, refill):
    """µl the blocks from `refill` up to (not including) the next refill block need."""
    need = 0.0
    for b in index.blocks[refill.number - 1:]:
        if b is not refill and b.refill_line is not None:
            break
        need += b.liquid_ul
    return need


def unfilled(index, pos):
    """Ids of the cells not filled with every line up to `pos` sent: the current block's remaining
    cells first, then the later blocks' (what a cancel or an interruption leaves)."""
    return [c.id for b in index.blocks for c in b.cells if pos <= c.done_at]


def marks(index):
    """Sorted offsets at which the state changes (each mark, each block's refill line): a line sent
    past the next one is worth a new state."""
    out = set()
    for b in index.blocks:
        out.update(v for v in (b.begin, b.end, b.refill_line, b.refill_mark, b.needle_down, b.purge, b.needle_up)
                   if v is not None)
        out.update(c.at for c in b.cells)
    return sorted(out)
