"""The design's check beside it in a forked child: the same answer as done in place, whatever
becomes of the child."""

import os
import time

import numpy as np
import pytest

from geometry.background import Background


def _where_and_what(values, scale=1.0):
    return os.getpid(), (np.asarray(values) * scale).tolist()


def _dies(path):
    """Ends its process at once when it runs in a child (so its answer never comes), answers in
    the parent; counts its calls in `path`."""
    with open(path, "a") as handle:
        handle.write("%d\n" % os.getpid())
    if os.getpid() != PARENT:
        os._exit(3)
    return "done here"


def _fails():
    raise ValueError("the check's own error")


def _sleeps():
    time.sleep(30)
    return "late"


PARENT = os.getpid()


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork here: Background does the work in place")
def test_the_answer_comes_from_a_child_and_is_the_same():
    job = Background(_where_and_what, [1.0, 2.5], child_only={"scale": 2.0})
    pid, values = job.result()
    assert pid != os.getpid() and values == [2.0, 5.0]  # the child had the extra argument
    job.close()  # (after the answer: nothing to do)


def test_without_fork_the_work_is_done_here(monkeypatch):
    monkeypatch.delattr(os, "fork")
    job = Background(_where_and_what, [1.0, 2.5], child_only={"scale": 2.0})
    # (done where asked for, without what only a child could share at no cost)
    assert job.result() == (os.getpid(), [1.0, 2.5])


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork here")
def test_a_child_that_dies_without_an_answer_leaves_the_work_to_the_parent(tmp_path):
    calls = tmp_path / "calls"
    job = Background(_dies, str(calls))
    child = job._pid
    assert job.result() == "done here"
    pids = calls.read_text().split()
    assert pids == [str(child), str(os.getpid())]  # tried in the child, then here
    with pytest.raises(ChildProcessError):
        os.waitpid(child, os.WNOHANG)  # and the child was reaped


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork here")
def test_the_checks_own_error_reaches_the_caller():
    with pytest.raises(ValueError, match="the check's own error"):
        Background(_fails).result()


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork here")
def test_closing_ends_a_child_whose_answer_is_not_wanted():
    job = Background(_sleeps)
    child = job._pid
    t = time.monotonic()
    job.close()
    assert time.monotonic() - t < 5.0  # killed, not waited for (its sleep is 30 s)
    with pytest.raises(ChildProcessError):
        os.waitpid(child, os.WNOHANG)  # and reaped: no zombie left
