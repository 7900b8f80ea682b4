"""The C allocator of a training process: the top-level ``allocator`` setting.

glibc's malloc serves every block above its mmap threshold (dynamic, 128 KiB to 32 MiB) with
a fresh ``mmap`` and hands it back with ``munmap`` when torch frees the tensor, and it trims
the top of the heap back to the system as soon as 128 KiB lie free there. A learner update
allocates and frees the same few-MB activations hundreds of times, so each one is zeroed and
page-faulted afresh: measured on one core (docs/performance.md, "The allocator"), an update
took 1.3-1.4x as long as with the heap kept. ``retain`` raises the mmap threshold to glibc's
maximum and stops the trimming, so freed blocks stay in the heap and are reused; the
process's resident memory then stays at its peak instead of falling back between updates.
The setting changes no number a run computes, only where its memory comes from.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

ALLOCATORS = ("retain", "system")

# mallopt(3) parameter numbers, from glibc's <malloc.h>
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
# M_MMAP_THRESHOLD's documented ceiling on 64-bit systems (DEFAULT_MMAP_THRESHOLD_MAX); larger
# blocks are still mapped, which bounds what one stray huge tensor can pin in the heap
MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024
TRIM_THRESHOLD_BYTES = 2**31 - 1  # mallopt takes an int: "never trim" in practice


@functools.cache
def _glibc() -> ctypes.CDLL | None:
    """The process's C library if it is glibc (musl and macOS have no mallopt knobs)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.gnu_get_libc_version.restype = ctypes.c_char_p
        libc.gnu_get_libc_version()
    except (OSError, AttributeError):
        return None
    return libc


def use_allocator(name: str) -> bool:
    """Apply ``allocator=name`` to this process; True when the heap is now kept (``retain``
    on glibc). ``system`` leaves malloc as it is: mallopt has no getter, so a setting once
    made is not undone, and it needs none (it changes timing and residency, never results).
    """
    if name not in ALLOCATORS:
        raise ValueError(f"allocator={name!r}; choose one of {', '.join(ALLOCATORS)}")
    if name == "system":
        return False
    libc = _glibc()
    if libc is None:
        return False
    ok = libc.mallopt(ctypes.c_int(_M_MMAP_THRESHOLD), ctypes.c_int(MMAP_THRESHOLD_BYTES))
    ok &= libc.mallopt(ctypes.c_int(_M_TRIM_THRESHOLD), ctypes.c_int(TRIM_THRESHOLD_BYTES))
    return bool(ok)


__all__ = ["ALLOCATORS", "use_allocator"]
