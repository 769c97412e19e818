"""Memory the design frees goes back to the system at once.

glibc's malloc raises its mmap threshold each time a large block is freed (up to 32 MB), so the
design's short-lived arrays of many MB each come to live on the heap, whose freed pages it keeps:
the process's resident size then grows stage by stage toward the sum of their peaks (on the bunny
40 MB more than with the threshold held). Held at 4 MB, every larger block is its own mapping,
returned when freed. Elsewhere (other C libraries) this does nothing.
"""

import ctypes

M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter number (malloc.h)
#: Blocks at least this large (bytes) are mapped on their own: the lattices, point sets and meshes
#: of a design (most of its peak), not the many small arrays (a 128 kB threshold cost 15 % more time).
THRESHOLD = 4 * 2 ** 20


def return_freed_memory(threshold=THRESHOLD):
    """Hold glibc's mmap threshold at `threshold` bytes in this process; True where it took."""
    try:
        return bool(ctypes.CDLL(None).mallopt(M_MMAP_THRESHOLD, int(threshold)))  # the C library's own
    except (OSError, AttributeError, TypeError):
        return False
