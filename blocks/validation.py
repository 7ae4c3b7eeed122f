"""Parameter checks shared by blocks and analysis functions."""

from __future__ import annotations

from typing import Any

import numpy as np

from .errors import BlockError

__all__ = ["finite_parameter", "policy_gain", "square_matrix"]


def finite_parameter(value: Any, what: str, block: str | None,
                     expected: str = "real numbers") -> np.ndarray:
    """A block parameter as a finite float array; a :class:`BlockError` naming the
    block and parameter otherwise (``expected`` says what was wanted).

    Examples
    --------
    >>> finite_parameter([1, 2], "decay", "desired")
    array([1., 2.])
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise BlockError(f"parameter '{what}' must be {expected}, got {value!r}",
                         block=block) from None
    if not np.all(np.isfinite(arr)):
        raise BlockError(f"parameter '{what}' has non-finite entries: {arr}", block=block)
    return arr


def square_matrix(value: Any, n: int, what: str) -> np.ndarray:
    """``value`` as a finite ``n x n`` float matrix.

    A scalar means ``value * I`` and a vector of ``n`` a diagonal matrix;
    anything else raises :class:`ValueError` naming ``what``, the shape and
    what is allowed.

    Examples
    --------
    >>> square_matrix(2.0, 2, "R")
    array([[2., 0.],
           [0., 2.]])
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} = {value!r} must be a real scalar, vector or matrix") from None
    if arr.ndim == 0 or arr.shape == (n,):
        arr = np.diag(np.broadcast_to(arr, (n,))).astype(float)
    elif arr.shape != (n, n):
        raise ValueError(f"{what} has shape {arr.shape}; allowed: a scalar (a multiple of I), "
                         f"a vector of {n} (a diagonal) or an {n} x {n} matrix")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} has non-finite entries: {arr.tolist()}")
    return arr


def policy_gain(value: Any, what: str = "K0") -> np.ndarray:
    """``value`` as a finite ``(n, 2n)`` admittance policy gain (``u = -K xi``,
    ``xi = [q~; q~_d]``); raises :class:`ValueError` naming ``what`` otherwise.

    Examples
    --------
    >>> policy_gain([[-1.0, 0.1]]).shape
    (1, 2)
    """
    K = np.array(value, dtype=float)
    if K.ndim != 2 or K.shape[1] != 2 * K.shape[0] or not np.all(np.isfinite(K)):
        raise ValueError(f"parameter '{what}' must be a finite (n, 2n) policy gain, got shape "
                         f"{K.shape}")
    return K
