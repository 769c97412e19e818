"""Work in forked copies of this process, for the other cores: the engine's two heavy loops (the
scan of a large file, the search of many cells) split over processes.

A child shares the parent's memory as it was when forked (what the parent frees while the child
runs stays resident until the child ends), does its part and sends the answer back pickled
through a pipe; it runs with the garbage collector off (it would write to every shared page)
and, on Linux, ends with its parent. A child that fails (an exception, a crash, an answer that
cannot be read) costs only time: its part is done again here, where an exception then reaches
the caller.
"""

import gc
import os
import pickle
import signal
import threading
import warnings

#: Most processes one map uses (a Raspberry Pi 4 has 4 cores).
MAX_WORKERS = 4
PR_SET_PDEATHSIG = 1  # prctl(2)


def workers():
    """How many processes a map may use here: 1 where forking is unsafe or there is one core."""
    if not hasattr(os, "fork") or threading.active_count() != 1:
        # forking a process that runs other threads can deadlock the child (locks held by them)
        return 1
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return max(1, min(cores, MAX_WORKERS))


def fork_map(fn, parts):
    """[fn(part) for part in parts]: parts[1:] each in a forked child while this process does
    parts[0]. Without forking (`workers()` is 1, or one part) everything runs here, in order."""
    parts = list(parts)
    if len(parts) < 2 or workers() < 2:
        return [fn(part) for part in parts]
    children = []
    try:
        for part in parts[1:]:
            children.append(_start(lambda part=part: fn(part)))
        results = [fn(parts[0])]
    finally:
        answers = [_collect(child) for child in children]  # always reaped, also when fn failed here
    for part, answer in zip(parts[1:], answers):
        results.append(answer[1] if answer is not None else fn(part))
    return results


def _start(call):
    """(pid, read end) of a child that writes ("ok", call()) pickled to the pipe, or None where
    the fork failed."""
    read_end, write_end = os.pipe()
    parent = os.getpid()
    try:
        with warnings.catch_warnings():
            # (3.12+ warns of forking with threads of C libraries running: manifold3d's idle
            # pool; `workers` already refuses where Python threads run)
            warnings.simplefilter("ignore", DeprecationWarning)
            pid = os.fork()
    except OSError:
        os.close(read_end)
        os.close(write_end)
        return None
    if pid == 0:  # child: never returns
        code = 1
        try:
            os.close(read_end)
            gc.disable()
            _die_with(parent)
            payload = pickle.dumps(("ok", call()), protocol=pickle.HIGHEST_PROTOCOL)
            code = 0
        except BaseException:
            payload = b""
        try:
            with os.fdopen(write_end, "wb") as out:
                out.write(payload)
        finally:
            os._exit(code)
    os.close(write_end)
    return pid, read_end


def _collect(child):
    """("ok", result) from a child, or None if it failed (or was not started)."""
    if child is None:
        return None
    pid, read_end = child
    try:
        with os.fdopen(read_end, "rb") as inp:
            payload = inp.read()  # read before waiting: a large answer fills the pipe
    finally:
        _, status = os.waitpid(pid, 0)
    if status != 0 or not payload:
        return None
    try:
        answer = pickle.loads(payload)
    except Exception:
        return None
    return answer if isinstance(answer, tuple) and answer[:1] == ("ok",) else None


def _die_with(parent):
    """Linux: the child is killed when its parent ends (a cancelled design's worker)."""
    try:
        import ctypes

        ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # (it ended before the signal was asked for)
        os._exit(1)
