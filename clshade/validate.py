"""Argument checking shared by every public constructor and function.

Each helper returns a clean numpy array (float64 for geometry, so float32 and
float64 input are both accepted) or raises :class:`ValidationError` whose
message starts with the argument's name.
"""
from __future__ import annotations

import numbers

import numpy as np

from . import rows_compiled, transforms
from .errors import ValidationError

#: Coordinates beyond this magnitude could overflow float32 when the lighting
#: squares distances (d**2 * 3 must stay below 3.4e38).
MAX_COORDINATE = 1e18
#: Colour components (light and material, RGB) at most this: a lit point sums
#: products material * light * attenuation (<= 1 / ATT_MIN_DENOM = 1e6) over
#: its lights, 1e12 * 1e12 * 1e6 = 1e30 per term, which float32 (3.4e38)
#: holds for a million lights; larger colours would render Inf.
MAX_COLOUR = 1e12


def as_array(name: str, value) -> np.ndarray:
    """np.asarray(value), with a ValidationError naming the argument where
    numpy cannot make one array of it (ragged rows and the like)."""
    try:
        return np.asarray(value)
    except Exception as exc:
        raise ValidationError(f"{name}: expected a numeric array, got {type(value).__name__} ({exc})") from None


def _as_float_array(name: str, value) -> np.ndarray:
    arr = as_array(name, value)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise ValidationError(f"{name}: expected a numeric array, got dtype {arr.dtype}")
    if np.issubdtype(arr.dtype, np.complexfloating):
        raise ValidationError(f"{name}: expected real numbers, got complex dtype {arr.dtype}")
    return arr.astype(np.float64, copy=False)


def finite_array(name: str, value, shape: tuple) -> np.ndarray:
    """float64 array of the given shape; ``None`` in ``shape`` means any size."""
    arr = _as_float_array(name, value)
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValidationError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValidationError(f"{name}: expected finite values, found NaN or Inf")
    return arr


def bounded_coordinates(name: str, arr: np.ndarray, limit: float = MAX_COORDINATE) -> np.ndarray:
    """Reject coordinates whose magnitude would overflow the float lighting, or
    that are not finite (a product that overflowed)."""
    if not arr.size:
        return arr
    compiled = rows_compiled.for_rows(arr.shape[0]) if arr.ndim == 2 and arr.shape[1] == 3 else None
    if compiled is not None and compiled.within(np.ascontiguousarray(arr, np.float64), float(limit)):
        return arr              # the common case, in one pass without temporaries
    magnitude = np.max(np.abs(arr))
    if not magnitude <= limit:
        raise ValidationError(f"{name}: coordinates must lie within +-{limit:g}, got magnitude {magnitude:g}")
    return arr


def vector(name: str, value, n: int | tuple) -> np.ndarray:
    """A finite float64 vector of length n (or of any length in the tuple n)."""
    lengths = (n,) if isinstance(n, int) else tuple(n)
    arr = _as_float_array(name, value)
    if arr.ndim != 1 or arr.shape[0] not in lengths:
        want = " or ".join(map(str, lengths))
        raise ValidationError(f"{name}: expected a vector of {want} numbers, got shape {arr.shape}")
    return finite_array(name, arr, (arr.shape[0],))


def scalar(name: str, value, *, minimum: float | None = None, maximum: float | None = None,
           exclusive_minimum: bool = False) -> float:
    """A finite real number within the given bounds."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise ValidationError(f"{name}: expected a real number, got {type(value).__name__}")
    v = float(value)
    if not np.isfinite(v):
        raise ValidationError(f"{name}: expected a finite number, got {v}")
    if minimum is not None and (v <= minimum if exclusive_minimum else v < minimum):
        op = ">" if exclusive_minimum else ">="
        raise ValidationError(f"{name}: expected a value {op} {minimum:g}, got {v:g}")
    if maximum is not None and v > maximum:
        raise ValidationError(f"{name}: expected a value <= {maximum:g}, got {v:g}")
    return v


def rgba(name: str, value) -> np.ndarray:
    """An RGBA colour: 3 or 4 finite non-negative numbers; alpha defaults to 1 and must be <= 1."""
    arr = _as_float_array(name, value)
    if arr.ndim != 1 or arr.shape[0] not in (3, 4):
        raise ValidationError(f"{name}: expected an RGB or RGBA tuple of 3 or 4 numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValidationError(f"{name}: expected finite colour components, found NaN or Inf")
    if np.any(arr < 0):
        raise ValidationError(f"{name}: colour components must be >= 0, got {tuple(arr.tolist())}")
    if np.any(arr > MAX_COLOUR):
        raise ValidationError(f"{name}: colour components must be <= {MAX_COLOUR:g} (float32 lighting "
                              f"must hold their sums of products), got {tuple(arr.tolist())}")
    if arr.shape[0] == 3:
        arr = np.append(arr, 1.0)
    if arr[3] > 1:
        raise ValidationError(f"{name}: alpha must lie in [0, 1], got {arr[3]:g}")
    return arr


def flag(name: str, value) -> bool:
    """True or False (a numpy bool too), not anything with a truth value: a
    string such as "no" or an array would otherwise pass as one."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValidationError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


def unit_vector(name: str, value, what: str = "direction") -> np.ndarray:
    """(3,) float64 unit vector along value, a finite non-zero 3-vector of any
    magnitude: scaled first (transforms.scaled_for_length), so that neither
    1e300 nor 1e-300 overflows or underflows to a vector that looks zero or
    parallel to something."""
    arr = vector(name, value, 3)
    if not np.max(np.abs(arr)) > 0:
        raise ValidationError(f"{name}: expected a non-zero {what}, got a zero vector")
    arr = transforms.scaled_for_length(arr)
    return arr / np.linalg.norm(arr)


def choice(name: str, value, options: tuple) -> str:
    """One of a fixed set of names."""
    if not isinstance(value, str) or value not in options:
        raise ValidationError(f"{name}: expected one of {', '.join(map(repr, options))}, got {value!r}")
    return value


def image_size(width, height) -> tuple[int, int]:
    """Positive integer image dimensions (at most 16384 each, like common GPU limits)."""
    out = []
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, (numbers.Integral, np.integer)):
            raise ValidationError(f"{name}: expected a positive integer, got {type(v).__name__} {v!r}")
        if not 1 <= int(v) <= 16384:
            raise ValidationError(f"{name}: expected an integer in [1, 16384], got {int(v)}")
        out.append(int(v))
    return out[0], out[1]
