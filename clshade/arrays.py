"""Host arrays kept from one frame to the next (G-buffer and colour images).

A frame's G-buffer and colour arrays are large (about 100 MB at 1920x1080)
and a fresh array costs a page fault per page on first touch: more than
the rasterizer's own work for simple scenes, and far more in virtual
machines under memory pressure (where transparent huge pages make each
fault compact memory).  An ArrayPool hands out arrays and takes them back
only once nothing refers to them any more:

- every array it keeps track of is an owner (it owns its memory); what
  the pool hands out is that owner itself;
- an owner is free when its reference count is the pool's own: any user
  reference, to the array, to a view of it (a view's base is the owner),
  to a GBuffer or Frame holding it, or to an OpenCL buffer wrapping it,
  keeps it from being handed out again.  A Frame the caller still holds,
  or any piece of it, is therefore never overwritten;
- at most KEEP_PER_KEY owners are kept per (shape, dtype) (four: two
  frames of a G-buffer's two arrays of one shape, face and material ids;
  ``frame = render(...)`` in a loop holds the old frame while the new one
  is made) and at most `max_bytes` in all; beyond that, arrays are
  handed out untracked and freed as usual, and free owners of other keys
  are dropped first, least recently used first.

Every array the pool hands out, kept or not, starts at a page boundary
(:func:`aligned_empty`): OpenCL runtimes may wrap a host array in a
zero-copy buffer only where it is aligned to the device's
``CL_DEVICE_MEM_BASE_ADDR_ALIGN`` (1024 bits on PoCL and Intel's CPU
runtime), and Intel's copies every buffer that is not (numpy's own arrays
are 16-byte aligned).  Such an array is still its own owner: its base is
the anonymous memory map it lives in, not another array, so a view's base
is the owner as before.

Freeing relies on CPython's reference counting (sys.getrefcount).  Kept
arrays are not zeroed: callers write every element (the rasterizers do).
"""
from __future__ import annotations

import mmap
import sys
import threading
from collections import OrderedDict

import numpy as np

KEEP_PER_KEY = 4            # owners kept per (shape, dtype)
MAX_BYTES = 512 << 20       # bytes of owners kept per pool, in use or free


#: Arrays from aligned_empty start at a multiple of this (a page, the
#: alignment of an anonymous memory map; more than any device asks for).
ALIGNMENT = mmap.PAGESIZE
# numpy asks the kernel for transparent huge pages on allocations of at least
# 4 MiB (unless told not to): aligned_empty does the same, so that the pool's
# arrays fault their pages in as numpy's would
_HUGE_BYTES = 4 << 20


def _numpy_madvises_hugepages() -> bool:
    try:
        from numpy._core.multiarray import _get_madvise_hugepage
    except ImportError:             # numpy < 2
        try:
            from numpy.core.multiarray import _get_madvise_hugepage
        except ImportError:
            return False
    return bool(_get_madvise_hugepage())


def aligned_empty(shape, dtype) -> np.ndarray:
    """An uninitialised C-contiguous array of shape and dtype whose data
    starts at a multiple of ALIGNMENT bytes.

    It lives in a private anonymous memory map (untouched pages cost nothing
    until written, as with numpy's large arrays; private, so a forked process
    gets its own copy) and owns it: its base is the map, and views of it have
    the array itself as their base."""
    shape = tuple(int(n) for n in (shape if isinstance(shape, (tuple, list)) else (shape,)))
    dtype = np.dtype(dtype)
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if nbytes <= 0:                  # a map cannot be empty
        return np.empty(shape, dtype)
    flags = {"flags": mmap.MAP_PRIVATE} if hasattr(mmap, "MAP_PRIVATE") else {}
    memory = mmap.mmap(-1, nbytes, **flags)
    if nbytes >= _HUGE_BYTES and hasattr(mmap, "MADV_HUGEPAGE") and _numpy_madvises_hugepages():
        try:
            memory.madvise(mmap.MADV_HUGEPAGE)
        except OSError:              # kernels without transparent huge pages
            pass
    return np.ndarray(shape, dtype, buffer=memory)


def _refcount(owners: list, i: int) -> int:
    return sys.getrefcount(owners[i])


# What _refcount says of an array only a list refers to (the list's reference
# and getrefcount's argument: 2 on CPython 3.11), measured rather than assumed,
# since interpreters differ in the references they count on their own stack.
_FREE = _refcount([np.empty(1)], 0)


def _is_free(owners: list, i: int) -> bool:
    # no reference but the pool's: nobody holds the array or a view of it
    return _refcount(owners, i) <= _FREE


class ArrayPool:
    """Arrays reused across frames once released (see the module docstring).

    max_bytes: the most bytes of arrays kept track of (in use or free).
    Thread-safe: an array is handed to one caller at a time."""

    def __init__(self, max_bytes: int = MAX_BYTES):
        self.max_bytes = int(max_bytes)
        self._owners: OrderedDict = OrderedDict()   # key -> [owner arrays], least recently used key first
        self._lock = threading.Lock()

    def empty(self, shape, dtype) -> np.ndarray:
        """An uninitialised C-contiguous array of shape and dtype, aligned
        to ALIGNMENT bytes: one of the pool's that nothing refers to any
        more, or a new one (aligned_empty)."""
        shape = tuple(int(n) for n in (shape if isinstance(shape, (tuple, list)) else (shape,)))
        dtype = np.dtype(dtype)
        key = (shape, dtype.str)
        with self._lock:
            owners = self._owners.get(key)
            if owners is not None:
                self._owners.move_to_end(key)
                for i in range(len(owners)):
                    if _is_free(owners, i):
                        return owners[i]
            array = aligned_empty(shape, dtype)
            if (owners is None or len(owners) < KEEP_PER_KEY) and self._make_room(array.nbytes, key):
                self._owners.setdefault(key, []).append(array)
            return array

    def _make_room(self, nbytes: int, key) -> bool:
        """Whether nbytes more may be kept, after dropping free owners of
        other keys (least recently used first) where needed.  Lock held."""
        if nbytes > self.max_bytes:
            return False
        for other in list(self._owners):
            if self.nbytes + nbytes <= self.max_bytes:
                break
            if other == key:
                continue
            owners = self._owners[other]
            keep = [owners[i] for i in range(len(owners)) if not _is_free(owners, i)]
            if keep:
                self._owners[other] = keep
            else:
                del self._owners[other]
        return self.nbytes + nbytes <= self.max_bytes

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays kept track of, in use or free."""
        return sum(a.nbytes for owners in self._owners.values() for a in owners)

    def clear(self) -> None:
        """Stop keeping any array (those in use stay with their users)."""
        with self._lock:
            self._owners.clear()


#: The pool of clshade.raster.rasterize calls that are not given one.
DEFAULT = ArrayPool()
