"""The design's check beside it in a forked child (`geometry.forked.Background`): the same answer
as worked out in place, whatever becomes of the child. In a fresh interpreter, as the engine's
fork test: forking needs a process without other threads, which a test run is not always."""

import os
import subprocess
import sys

import pytest

BACKGROUND_CHECK = r"""
import os, sys, time
sys.path.insert(0, %(root)r)
from geometry import forked
from geometry.forked import Background

parent = os.getpid()

def where(values, scale=1.0):
    return os.getpid(), [v * scale for v in values]

def dies(path):
    with open(path, "a") as handle:
        handle.write("%%d\n" %% os.getpid())
    if os.getpid() != parent:
        os._exit(3)  # a child that dies: its work is done again here
    return "done here"

def fails():
    raise ValueError("the check's own error")

assert forked.workers() >= 2, forked.workers()
# the answer comes from a child and is the one worked out in place
job = Background(where, [1.0, 2.5], scale=2.0)
pid, values = job.result()
assert pid != parent and values == [2.0, 5.0], (pid, values)
job.close()  # (after the answer: nothing left to end)
# a child that dies without an answer leaves the work to the parent, and is reaped
path = %(calls)r
job = Background(dies, path)
child = job._child[0]
assert job.result() == "done here"
assert open(path).read().split() == [str(child), str(parent)]
# the check's own error reaches the caller
try:
    Background(fails).result()
except ValueError as exc:
    assert str(exc) == "the check's own error"
else:
    raise AssertionError("no error")
# closing ends a child whose answer is not wanted, at once
job = Background(time.sleep, 30)
t = time.monotonic()
job.close()
assert time.monotonic() - t < 5.0
try:
    os.waitpid(-1, os.WNOHANG)
except ChildProcessError:
    pass  # no child left behind
else:
    raise AssertionError("a child is left")
# one core: worked out in place, no child
os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
assert forked.workers() == 1 and Background(where, [1.0]).result() == (parent, [1.0])
print("ok")
"""


def test_the_check_beside_the_design_answers_as_in_place_whatever_the_child_does(tmp_path):
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("one core: Background works in place (its own rule)")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    script = BACKGROUND_CHECK % {"root": root, "calls": str(tmp_path / "calls")}
    proc = subprocess.run([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-3000:]
