"""Hand the heap's free pages back to the operating system (glibc's ``malloc_trim``).

The split builds its tree level by level from many temporaries of a few MB each; glibc serves
those from its heap, not from mmap, and keeps the freed pages resident (a sizeable fraction
of the input, measured with VmRSS), so the merge that follows would start above them. Elsewhere
than on glibc this does nothing.
"""

import ctypes


def _malloc_trim():
    """glibc's ``malloc_trim`` among the process's own symbols, else None (macOS, musl, Windows)."""
    try:
        return ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError, TypeError):
        return None


_TRIM = _malloc_trim()


def release_free_memory():
    """Return the heap's free pages to the system, where the C library can (glibc)."""
    if _TRIM is not None:
        _TRIM(0)
