"""Work split over forked copies of this process: the engine's two heavy loops (the scan of a
large file, the search of many cells) use the machine's other cores without a process pool.

A child shares the parent's memory until it writes, does its part and sends the answer back
pickled through a pipe. A child that fails (an exception, a crash, an answer that cannot be read)
costs only time: its part is done again here, where an exception then reaches the caller.
"""

import os
import pickle
import threading

#: Most processes one map uses (a Raspberry Pi 4 has 4 cores).
MAX_WORKERS = 4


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
            children.append(_start(fn, part))
        results = [fn(parts[0])]
    finally:
        answers = [_collect(child) for child in children]  # always reaped, also when fn failed here
    for part, answer in zip(parts[1:], answers):
        results.append(answer[1] if answer is not None else fn(part))
    return results


def _start(fn, part):
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: never returns
        code = 1
        try:
            os.close(read_end)
            payload = pickle.dumps(("ok", fn(part)), protocol=pickle.HIGHEST_PROTOCOL)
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
    """("ok", result) from a child, or None if it failed."""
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
