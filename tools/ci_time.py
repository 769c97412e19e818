"""The step table of a `.ci/run` log: each step's wall time, its tests' count and pytest's own time.

    python tools/ci_time.py LOG [LOG2]     one table, or two side by side (before, after)

A step's time is what `.ci/run` printed when it ended ('[ci] step "NAME" took N s'); for a log
whose lines start with a Unix time (`... | while read l; do echo "$(date +%s) $l"; done`), a step
without that line runs from its '[ci] NAME' header to the next header or the last line.
"""

import re
import sys

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_STAMPED = re.compile(r"^(\d{9,11}) (.*)$")
_HEADER = re.compile(r"^\[ci\] (?!step \")(?!steps:)(.+)$")
_TOOK = re.compile(r'^\[ci\] step "(.+)" took (\d+) s')
_SUMMARY = re.compile(r"=*\s*(?:(\d+) failed, )?(\d+) passed.* in ([\d.]+)s")


def steps(path):
    """[(name, seconds or None, tests passed or None, pytest seconds or None, failed)] of a log."""
    found, current, last_stamp = [], None, None
    with open(path, encoding="utf-8", errors="replace") as f:
        for raw in f:
            line = _ANSI.sub("", raw.rstrip("\n"))
            stamp = None
            m = _STAMPED.match(line)
            if m:
                stamp, line = int(m.group(1)), m.group(2)
                last_stamp = stamp
            m = _TOOK.match(line)
            if m and current is not None and current["name"] == m.group(1):
                current["seconds"] = int(m.group(2))
                continue
            m = _HEADER.match(line)
            if m:
                if current is not None and current["seconds"] is None and stamp is not None and current["t0"]:
                    current["seconds"] = stamp - current["t0"]
                current = {"name": m.group(1).strip(), "seconds": None, "t0": stamp, "passed": None, "pytest": None,
                           "failed": 0}
                found.append(current)
                continue
            m = _SUMMARY.search(line)
            if m and current is not None:
                current["failed"] = int(m.group(1) or 0)
                current["passed"] = int(m.group(2))
                current["pytest"] = float(m.group(3))
    if current is not None and current["seconds"] is None and current["t0"] and last_stamp:
        current["seconds"] = last_stamp - current["t0"]
    return [(s["name"], s["seconds"], s["passed"], s["pytest"], s["failed"]) for s in found]


def _fmt(seconds):
    return "%5.1f min" % (seconds / 60.0) if seconds is not None else "        -"


def table(paths):
    runs = [steps(p) for p in paths]
    names = []
    for run in runs:
        for name, *_ in run:
            if name not in names:
                names.append(name)
    width = max([len(n) for n in names] + [10])
    head = "%-*s" % (width, "step") + "".join("  %-26s" % ("log %d" % (i + 1) if len(paths) > 1 else "")
                                              for i in range(len(paths)))
    out = [head.rstrip()]
    totals = [0] * len(runs)
    for name in names:
        row = "%-*s" % (width, name)
        for i, run in enumerate(runs):
            hit = [s for s in run if s[0] == name]
            if not hit:
                row += "  %-26s" % "-"
                continue
            _, seconds, passed, pytest_s, failed = hit[0]
            totals[i] += seconds or 0
            tests = "" if passed is None else " %d passed%s" % (passed, ", %d failed" % failed if failed else "")
            row += "  %-26s" % (_fmt(seconds) + tests)
        out.append(row.rstrip())
    out.append(("%-*s" % (width, "in all") + "".join("  %-26s" % _fmt(t) for t in totals)).rstrip())
    return "\n".join(out)


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    print(table(sys.argv[1:]))
