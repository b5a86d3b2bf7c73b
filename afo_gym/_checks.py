"""Argument checks shared by every layer: a bad value fails early, with its name.

Every bad setting raises ``ValueError`` naming it; an unknown keyword argument raises
:class:`UnexpectedKeywordError`, which is also a ``TypeError`` with Python's own wording
(``"X() got an unexpected keyword argument 'name'"``), so libraries that probe optional
keyword arguments (torchrl's ``GymEnv`` tries ``frameskip``) recognise it.
"""

from __future__ import annotations

import inspect
from collections.abc import Iterable
from typing import Any

import numpy as np
from numba import njit


class UnexpectedKeywordError(TypeError, ValueError):
    """An unknown keyword argument: a TypeError (what Python raises, what libraries that probe
    keyword arguments expect) and a ValueError (what every other bad setting here raises)."""


def check_keywords(owner: str, kwargs: Iterable[str], valid: Iterable[str]) -> None:
    """Raise :class:`UnexpectedKeywordError` in Python's words if a name of ``kwargs`` is
    not ``valid`` (the first one as Python names it, then any others, then the valid
    names)."""
    valid = set(valid)
    bad = [name for name in kwargs if name not in valid]
    if bad:
        more = f" (and {', '.join(map(repr, bad[1:]))})" if len(bad) > 1 else ""
        raise UnexpectedKeywordError(f"{owner}() got an unexpected keyword argument "
                                     f"{bad[0]!r}{more}; valid: {sorted(valid)}")


def _is_number(value: Any) -> bool:
    """Whether ``value`` is a real number (Python or numpy), not a bool."""
    return not isinstance(value, (bool, np.bool_)) and isinstance(
        value, (int, float, np.integer, np.floating))


def check_number(name: str, value: Any, lo: float | None = None, hi: float | None = None,
                 strict: bool = True) -> float:
    """``value`` as a finite float in (lo, hi] (``strict``) or [lo, hi]; else ValueError."""
    if not _is_number(value):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    if lo is not None and (v <= lo if strict else v < lo):
        raise ValueError(f"{name} must be {'>' if strict else '>='} {lo}, got {v}")
    if hi is not None and v > hi:
        raise ValueError(f"{name} must be <= {hi}, got {v}")
    return v


def is_sequence(value: Any) -> bool:
    """Whether ``value`` is a list, a tuple or an array of at least one dimension."""
    return isinstance(value, (tuple, list)) or (isinstance(value, np.ndarray) and value.ndim > 0)


def real_array(name: str, value: Any) -> np.ndarray:
    """``value`` as a float64 array of real numbers (bool, int or float; not complex, str,
    object or ragged); else ValueError naming ``name``."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of real numbers, got {value!r}") from None
    if raw.dtype.kind not in "biuf":
        raise ValueError(f"{name} must be real numbers, got dtype {raw.dtype}")
    return raw.astype(np.float64)


def check_int(name: str, value: Any, lo: int | None = None) -> int:
    """``value`` as an int (Python or numpy integer, not bool) >= ``lo``; else ValueError."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if lo is not None and value < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(value)


def check_int_tuple(name: str, value: Any, lo: int) -> tuple[int, ...]:
    """``value`` as a non-empty tuple of integers >= ``lo`` (integral floats accepted); else
    ValueError."""
    try:
        items = () if isinstance(value, (str, bytes)) else tuple(value)
    except TypeError:
        items = ()
    if not items or not all(_is_number(v) and float(v).is_integer() and v >= lo
                            for v in items):
        raise ValueError(f"{name} must be a non-empty sequence of integers >= {lo}, "
                         f"got {value!r}")
    return tuple(int(v) for v in items)


def check_bool(name: str, value: Any) -> bool:
    """``value`` as a bool (Python or numpy); else ValueError."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a bool, got {value!r}")
    return bool(value)


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """``value`` if it is one of ``choices``; else ValueError naming ``name``."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")
    return value


def check_bool_array(name: str, value: Any, n: int) -> np.ndarray:
    """``value`` as a C-contiguous bool array of shape (n,) (bool dtype: 0/1 are not read as
    flags); else ValueError."""
    a = np.asarray(value)
    if a.shape != (n,) or a.dtype != bool:
        raise ValueError(f"{name} must be a boolean array of shape ({n},), got {a.dtype} "
                         f"of shape {a.shape}")
    return np.ascontiguousarray(a)


def check_kernel(name: str, fn: Any, signature: str) -> None:
    """ValueError unless ``fn`` is a numba-jitted function that takes the arguments of
    ``signature`` (``"rhs(t, x, u, w, p, dx)"``): found when a plug-in is built, not by
    numba's typing of the core a minute later."""
    py = getattr(fn, "py_func", None)
    if py is None:
        raise ValueError(f"{name} must be a numba-jitted function (@njit) {signature}, "
                         f"got {fn!r}")
    sig = inspect.signature(py)
    try:
        sig.bind(*signature[signature.index("(") + 1:-1].split(", "))
    except TypeError:
        raise ValueError(f"{name} must have the signature {signature}, got "
                         f"{py.__name__}{sig}") from None


def as_floats(name: str, value: Any, what: str = "an array") -> np.ndarray:
    """``value`` as a float array; else (a string, a ragged list) ValueError naming it."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {what} of numbers, got {value!r}") from None


def as_batch(v: Any, n: int, width: int, name: str) -> np.ndarray:
    """``v`` as a finite, writeable C array (n, width); a (width,) vector is broadcast."""
    v = as_floats(name, v)
    if v.ndim == 1:
        v = np.broadcast_to(v, (n, v.shape[0]))
    if v.shape != (n, width):
        raise ValueError(f"{name} must have shape ({width},) or ({n}, {width}), got {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError(f"{name} must be finite")
    flags = v.flags  # one compiled signature of the kernels that take it
    return v if flags.c_contiguous and flags.writeable else v.copy()


@njit(cache=True, _nrt=False)
def all_finite(a):
    """Whether every entry of the 2-D array ``a`` is finite (compiled: cheaper than numpy's for
    a few values, and callable from compiled code)."""
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not np.isfinite(a[i, j]):
                return False
    return True
