"""Memory the design frees goes back to the system at once.

glibc's malloc raises its mmap threshold each time a large block is freed (up to 32 MB), so the
design's short-lived arrays of many MB each come to live on the heap, whose freed pages it keeps:
the process's resident size then grows stage by stage toward the sum of their peaks (on the bunny
40 MB more than with the threshold held). Held at 4 MB, every larger block is its own mapping,
returned when freed. And each thread that allocates gets a heap (an arena) of its own, whose freed
pages it keeps too: the shell's offsets made on threads raised the bunny's peak 285 -> 315 MB; with
one heap for all, no time lost (paired runs). Elsewhere (other C libraries) this does nothing.
"""

import ctypes

M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter numbers (malloc.h)
M_ARENA_MAX = -8
#: Blocks at least this large (bytes) are mapped on their own: the lattices, point sets and meshes
#: of a design (most of its peak), not the many small arrays (a 128 kB threshold cost 15 % more time).
THRESHOLD = 4 * 2 ** 20


def return_freed_memory(threshold=THRESHOLD):
    """Hold glibc's mmap threshold at `threshold` bytes in this process, and its threads to the
    one heap (before they start); True where it took."""
    try:
        libc = ctypes.CDLL(None)  # the C library's own
        return bool(libc.mallopt(M_MMAP_THRESHOLD, int(threshold))) and bool(libc.mallopt(M_ARENA_MAX, 1))
    except (OSError, AttributeError, TypeError):
        return False
