"""One warning where numba's compiled passes cannot be used.

Each compiled pass (the rasterizer, the vertex transforms, the tile light
lists) falls back to its numpy code, which gives the same results, where
numba cannot be imported or cannot compile or cache it.  Those passes
usually fail together and for one reason (numba missing, nowhere to cache):
the first to fail warns, naming the reason, and later failures for a reason
of the same kind say nothing more, so that a process gets one warning per
cause, not one per pass.
"""
from __future__ import annotations

import threading
import warnings

_LOCK = threading.Lock()
_WARNED: set = set()        # the kinds of failure (exception class names) warned of in this process


def warn_compiled_unusable(what: str, instead: str, exc: BaseException, stacklevel: int = 3) -> None:
    """RuntimeWarning that `what` (e.g. "the compiled rasterizer") cannot be
    used because of exc and that `instead` (e.g. "numpy, the same results")
    runs; only the first time an exception of exc's class is reported."""
    cause = type(exc).__name__
    with _LOCK:
        if cause in _WARNED:
            return
        _WARNED.add(cause)
    warnings.warn(f"clshade: {what} cannot be used ({cause}: {exc}); using {instead}, slower. Other compiled "
                  "passes that fail for this reason use their numpy code too, without another warning",
                  RuntimeWarning, stacklevel=stacklevel + 1)
