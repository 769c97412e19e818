"""A check run beside the design in a forked child, where the design's own threads cannot help.

The design's serial stretches (the cells' booleans, the body) are manifold3d's, which holds the
interpreter while it works, so a thread beside them waits. A forked child shares the parent's
memory as it was (the model and its search structures are not copied) and runs on the other
core; only its answer comes back, pickled through a pipe. Where fork is missing (not Linux or
macOS), fails, or the child ends without an answer (killed, out of memory), the work is done in
the parent when its answer is asked for: the same answer, later.

The child runs only numpy, scipy and our own C (never manifold3d, whose thread pool the fork does
not carry over), with the garbage collector off (it would write to every shared page) and, on
Linux, a signal that ends it with its parent.
"""

import gc
import os
import pickle
import signal
import warnings

PR_SET_PDEATHSIG = 1  # prctl(2)


class Background:
    """`fn(*args, **kwargs)` started in a forked child; `result()` is its answer, `close()` ends
    it (a design that failed on the way leaves no child behind).

    `child_only`: more keyword arguments for the child alone, what it shares with the parent at
    no cost and the parent can then let go of (a search structure the answer can also be found
    without): not kept for the work done here instead."""

    def __init__(self, fn, *args, child_only=None, **kwargs):
        self._call = (fn, args, kwargs)
        self._pid, self._read = None, None
        if hasattr(os, "fork"):
            self._start(dict(kwargs, **(child_only or {})))

    def _start(self, child_kwargs):
        read, write = os.pipe()
        parent = os.getpid()
        try:
            with warnings.catch_warnings():
                # (3.12+ warns of forking a threaded process: manifold3d's idle pool threads,
                # which the child never uses)
                warnings.simplefilter("ignore", DeprecationWarning)
                pid = os.fork()
        except OSError:
            os.close(read)
            os.close(write)
            return
        if pid == 0:  # the child: never returns into the caller's code
            status = 1
            try:
                os.close(read)
                gc.disable()
                _die_with_parent(parent)
                fn, args, _ = self._call
                data = pickle.dumps(fn(*args, **child_kwargs), protocol=pickle.HIGHEST_PROTOCOL)
                with os.fdopen(write, "wb") as out:
                    out.write(data)
                status = 0
            finally:
                os._exit(status)
        os.close(write)
        self._pid, self._read = pid, read

    def result(self):
        """The answer: the child's, or computed here where the child gave none."""
        data = b""
        if self._read is not None:
            chunks = []
            with os.fdopen(self._read, "rb") as pipe:
                self._read = None
                for chunk in iter(lambda: pipe.read(1 << 20), b""):
                    chunks.append(chunk)
            data = b"".join(chunks)
            ok = self._reap() == 0
            if ok and data:
                try:
                    return pickle.loads(data)
                except Exception:  # a torn answer: do the work here
                    pass
        fn, args, kwargs = self._call
        return fn(*args, **kwargs)

    def close(self):
        """End the child if it still runs (its answer was not asked for)."""
        if self._read is not None:
            os.close(self._read)
            self._read = None
        if self._pid is not None:
            try:
                os.kill(self._pid, signal.SIGKILL)
            except OSError:
                pass
            self._reap()

    def _reap(self):
        pid, self._pid = self._pid, None
        if pid is None:
            return None
        try:
            _, status = os.waitpid(pid, 0)
        except ChildProcessError:
            return None
        return os.waitstatus_to_exitcode(status) if hasattr(os, "waitstatus_to_exitcode") else status

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _die_with_parent(parent):
    """Linux: the child is killed when its parent ends (a cancelled design's worker)."""
    try:
        import ctypes

        ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # (it ended before the signal was asked for)
        os._exit(1)
