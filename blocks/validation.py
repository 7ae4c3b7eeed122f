"""Parameter checks shared by blocks and analysis functions.

Every check returns the value in the form the caller stores (a ``float``,
an ``int``, a float array) or raises with the value and the rule in the
message.  The same check serves two kinds of caller:

* a block's constructor passes ``block`` (the block's name): the error is a
  :class:`~admittance.blocks.errors.BlockError` naming the block, and the
  message reads ``parameter 'what' must be ..., got value``;
* a function (``block=None``) gets a plain :class:`ValueError` whose message
  reads ``what = value must be ...``.

Both are :class:`ValueError`; a block that calls a function raising the
second kind turns it into the first with
:func:`~admittance.blocks.errors.as_block_error`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .errors import BlockError

__all__ = [
    "DEFAULT_JOINTS",
    "SYMMETRY_TOLERANCE",
    "broadcast_parameters",
    "finite_parameter",
    "finite_scalar",
    "format_eigenvalues",
    "joint_count",
    "nonnegative_scalar",
    "policy_gain",
    "positive_definite",
    "positive_integer",
    "positive_scalar",
    "positive_vector",
    "real_array",
    "square_matrix",
    "symmetric_matrix",
]


def _error(message: str, block: str | None) -> ValueError:
    return BlockError(message, block=block) if block is not None else ValueError(message)


def _subject(what: str, block: str | None) -> str:
    return f"parameter '{what}'" if block is not None else what


def _rule(what: str, block: str | None, value: Any, rule: str) -> str:
    """``parameter 'what' <rule>, got value`` (a block) or ``what = value <rule>``."""
    if block is not None:
        return f"parameter '{what}' {rule}, got {value!r}"
    return f"{what} = {value!r} {rule}"


def _as_float_array(value: Any) -> np.ndarray | None:
    if value is None or isinstance(value, str):
        return None
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):  # OverflowError: an int beyond 1e308
        return None


def format_eigenvalues(eig: Any, digits: int = 6) -> str:
    """Eigenvalues for a message, to ``digits`` significant digits (``numpy.round``
    to decimals overflows near the largest float), real ones without ``+0j``.

    Examples
    --------
    >>> format_eigenvalues([-1.0 + 0j, 2.5 - 1.0j, -1e308])
    '[-1, 2.5-1j, -1e+308]'
    """
    return "[" + ", ".join(f"{complex(e):.{digits}g}" if complex(e).imag else
                           f"{complex(e).real:.{digits}g}"
                           for e in np.ravel(np.asarray(eig, dtype=complex))) + "]"


def finite_parameter(value: Any, what: str, block: str | None,
                     expected: str = "real numbers") -> np.ndarray:
    """A block parameter as a finite float array; a :class:`BlockError` naming the
    block and parameter otherwise (``expected`` says what was wanted).

    Examples
    --------
    >>> finite_parameter([1, 2], "decay", "desired")
    array([1., 2.])
    """
    arr = _as_float_array(value)
    if arr is None:
        raise BlockError(f"parameter '{what}' must be {expected}, got {value!r}",
                         block=block) from None
    if not np.all(np.isfinite(arr)):
        raise BlockError(f"parameter '{what}' has non-finite entries: {arr}", block=block)
    return arr


def finite_scalar(value: Any, what: str, block: str | None = None, *,
                  low: float | None = None, strict: bool = False,
                  high: float | None = None, unit: str = "", reason: str = "") -> float:
    """``value`` as a finite ``float``, optionally within ``[low, high]``.

    Parameters
    ----------
    value
        A real number (a 0-d array will do; ``bool``, strings, ``None`` and
        vectors will not).
    what
        The parameter's name, for the message.
    block
        The block's name: a :class:`BlockError` naming it; ``None`` for a
        plain :class:`ValueError` (module documentation).
    low, strict
        Refuse values below ``low`` (at ``low`` too when ``strict``).
    high
        Refuse values above ``high``.
    unit
        Appended to the rule, e.g. ``"rad/s"``.
    reason
        Why the rule holds, appended in parentheses.

    Examples
    --------
    >>> finite_scalar(0.5, "wall", "floor")
    0.5
    >>> finite_scalar(float("nan"), "wall", "floor")
    Traceback (most recent call last):
    ...
    admittance.blocks.errors.BlockError: block 'floor': parameter 'wall' must be finite, got nan
    >>> finite_scalar(-1.0, "tol", low=0.0, strict=True, reason="a stopping tolerance")
    Traceback (most recent call last):
    ...
    ValueError: tol = -1.0 must be a positive number (a stopping tolerance)
    """
    units = f" [{unit}]" if unit else ""
    why = f" ({reason})" if reason else ""
    arr = None if isinstance(value, (bool, np.bool_)) else _as_float_array(value)
    if arr is None or arr.ndim != 0:
        raise _error(_rule(what, block, value, f"must be a real number{units}"), block)
    out = float(arr)
    if not np.isfinite(out):
        raise _error(_rule(what, block, out, f"must be finite{units}"), block)
    if low is not None and (out < low or (strict and out == low)):
        rule = ("must be a positive number" if low == 0 and strict else
                f"must be {'>' if strict else '>='} {low:g}")
        raise _error(_rule(what, block, out, rule + units + why), block)
    if high is not None and out > high:
        raise _error(_rule(what, block, out, f"must be <= {high:.6g}{units}{why}"), block)
    return out


def positive_scalar(value: Any, what: str, block: str | None = None, *, unit: str = "",
                    reason: str = "", high: float | None = None) -> float:
    """``value`` as a finite ``float > 0`` (:func:`finite_scalar` with ``low = 0``, strict).

    Examples
    --------
    >>> positive_scalar(30, "bandwidth", "adm", unit="rad/s")
    30.0
    >>> positive_scalar(0.0, "bandwidth", "adm", unit="rad/s")
    Traceback (most recent call last):
    ...
    admittance.blocks.errors.BlockError: block 'adm': parameter 'bandwidth' must be a positive
    number [rad/s], got 0.0
    """
    return finite_scalar(value, what, block, low=0.0, strict=True, high=high, unit=unit,
                         reason=reason)


def nonnegative_scalar(value: Any, what: str, block: str | None = None, *, unit: str = "",
                       reason: str = "") -> float:
    """``value`` as a finite ``float >= 0`` (:func:`finite_scalar` with ``low = 0``).

    Examples
    --------
    >>> nonnegative_scalar(-1.0, "k", "wall", reason="a passive environment")
    Traceback (most recent call last):
    ...
    admittance.blocks.errors.BlockError: block 'wall': parameter 'k' must be >= 0 (a passive
    environment), got -1.0
    """
    return finite_scalar(value, what, block, low=0.0, unit=unit, reason=reason)


def positive_integer(value: Any, what: str, block: str | None = None, *,
                     reason: str = "") -> int:
    """``value`` as an ``int >= 1``; ``bool`` and floats (even ``3.0``) are refused.

    Examples
    --------
    >>> positive_integer(40, "intervals", "learner")
    40
    >>> positive_integer(0, "n", reason="the number of joints")
    Traceback (most recent call last):
    ...
    ValueError: n = 0 must be a positive integer (the number of joints)
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or value < 1:
        why = f" ({reason})" if reason else ""
        raise _error(_rule(what, block, value, "must be a positive integer" + why), block)
    return int(value)


def positive_vector(value: Any, n: int, what: str, block: str | None = None, *,
                    above: float = 0.0, rule: str | None = None) -> np.ndarray:
    """``value`` as a float vector of shape ``(n,)`` whose entries are finite and ``> above``.

    A scalar is broadcast (the same value for every joint).  ``rule`` replaces
    the ``"> above"`` of the message (e.g. ``"> 1/2 (eq. 48)"``).

    Examples
    --------
    >>> positive_vector(2.0, 2, "Lambda", "ctrl")
    array([2., 2.])
    >>> positive_vector([1.0, -1.0], 2, "kp", "pd")
    Traceback (most recent call last):
    ...
    admittance.blocks.errors.BlockError: block 'pd': parameter 'kp' must have every entry finite
    and > 0, got [1.0, -1.0]
    """
    arr = _as_float_array(value)
    if arr is None or arr.ndim > 1 or arr.size not in (1, n):
        raise _error(_rule(what, block, value, f"must be a scalar or {n} per-joint values"),
                     block)
    arr = np.broadcast_to(arr.reshape(-1), (n,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr <= above):
        raise _error(_rule(what, block, value, "must have every entry finite and "
                           + (rule or f"> {above:g}")), block)
    return arr


def square_matrix(value: Any, n: int, what: str, block: str | None = None) -> np.ndarray:
    """``value`` as a finite ``n x n`` float matrix.

    A scalar means ``value * I`` and a vector of ``n`` a diagonal matrix;
    anything else raises (a :class:`ValueError`, or a :class:`BlockError`
    when ``block`` is given) naming ``what``, the shape and what is allowed.

    Examples
    --------
    >>> square_matrix(2.0, 2, "R")
    array([[2., 0.],
           [0., 2.]])
    """
    arr = _as_float_array(value)
    if arr is None:
        raise _error(_rule(what, block, value, "must be a real scalar, vector or matrix"),
                     block)
    if arr.ndim == 0 or arr.shape == (n,):
        arr = np.diag(np.broadcast_to(arr, (n,))).astype(float)
    elif arr.shape != (n, n):
        raise _error(f"{_subject(what, block)} has shape {arr.shape}; allowed: a scalar (a "
                     f"multiple of I), a vector of {n} (a diagonal) or an {n} x {n} matrix",
                     block)
    if not np.all(np.isfinite(arr)):
        raise _error(f"{_subject(what, block)} has non-finite entries: {arr.tolist()}", block)
    return arr


#: Relative asymmetry ``max|A - A^T| / max|A|`` that :func:`symmetric_matrix` accepts as
#: rounding (a matrix computed as ``B^T C B`` is symmetric to ~1e-16 of its size).
SYMMETRY_TOLERANCE = 1e-12


def symmetric_matrix(arr: Any, what: str, block: str | None = None) -> np.ndarray:
    """``arr`` (a finite square matrix) symmetrized, if it is symmetric to
    :data:`SYMMETRY_TOLERANCE` of its largest entry; raises otherwise.

    Examples
    --------
    >>> symmetric_matrix([[1.0, 0.1], [0.0, 1.0]], "R_c")
    Traceback (most recent call last):
    ...
    ValueError: R_c must be symmetric, got [[1.0, 0.1], [0.0, 1.0]]
    """
    arr = np.asarray(arr, dtype=float)
    if np.max(np.abs(arr - arr.T), initial=0.0) > \
            SYMMETRY_TOLERANCE * np.max(np.abs(arr), initial=0.0):
        kind = "a symmetric matrix" if block is not None else "symmetric"
        raise _error(f"{_subject(what, block)} must be {kind}, got {arr.tolist()}", block)
    return 0.5 * arr + 0.5 * arr.T  # halves first: no overflow near the largest float


def _lowest_eigenvalue(sym: np.ndarray) -> float:
    """Smallest eigenvalue of a finite symmetric matrix, computed on the matrix scaled to
    unit size (so that entries near the largest float do not overflow)."""
    if sym.size == 0:
        return 0.0
    scale = float(np.max(np.abs(sym)))
    if scale == 0.0:
        return 0.0
    return float(np.linalg.eigvalsh(sym / scale)[0]) * scale


def positive_definite(value: Any, n: int, what: str, block: str | None = None, *,
                      semidefinite: bool = False, symmetric: bool = True, floor: float = 0.0,
                      rtol: float | None = None, reason: str = "") -> np.ndarray:
    """``value`` as an ``n x n`` (symmetric) positive (semi)definite matrix.

    The forms of :func:`square_matrix` (a scalar, a diagonal, a matrix).
    With ``symmetric`` the matrix must be symmetric (:func:`symmetric_matrix`)
    and is returned symmetrized; without, only its symmetric part must be
    definite (a damping matrix may have a skew part) and it is returned as
    given.

    The smallest eigenvalue ``lowest`` of the (symmetric part of the)
    matrix is compared with ``rtol * max(floor, max|entries|)``:

    * definite: ``lowest > rtol * scale`` (``rtol`` default 1e-14: the matrix
      is invertible to working precision, condition below 1e14);
    * semidefinite: ``lowest >= -rtol * scale`` (``rtol`` default 1e-12:
      eigenvalues that are zero up to rounding).

    ``floor = 0`` makes the rule scale-free (``1e-20 I`` is definite);
    ``floor = 1`` is the rule of :func:`admittance.analysis.lqr.check_weight`
    (absolute below unit size), for weights that later meet that check.

    Examples
    --------
    >>> positive_definite(1e-20, 2, "Q_tau")
    array([[1.e-20, 0.e+00],
           [0.e+00, 1.e-20]])
    >>> positive_definite([[1.0, 2.0], [2.0, 1.0]], 2, "stiffness", "env", semidefinite=True)
    Traceback (most recent call last):
    ...
    admittance.blocks.errors.BlockError: block 'env': parameter 'stiffness' must be positive
    semidefinite; its smallest eigenvalue is -1 (stiffness = [[1.0, 2.0], [2.0, 1.0]])
    """
    arr = square_matrix(value, n, what, block)
    part = symmetric_matrix(arr, what, block) if symmetric else 0.5 * arr + 0.5 * arr.T
    if symmetric:
        arr = part
    lowest = _lowest_eigenvalue(part)
    scale = max(floor, float(np.max(np.abs(arr), initial=0.0)))
    if rtol is None:
        rtol = 1e-12 if semidefinite else 1e-14
    ok = lowest >= -rtol * scale if semidefinite else lowest > rtol * scale
    if not ok:
        why = f" ({reason})" if reason else ""
        of = "its smallest eigenvalue" if symmetric else \
            "the smallest eigenvalue of its symmetric part"
        below = "" if lowest <= 0 else (f", not above {rtol:g} x max({floor:g}, max|entries|) "
                                         f"= {rtol * scale:.3g}: singular to working precision")
        raise _error(f"{_subject(what, block)} must be positive "
                     f"{'semi' if semidefinite else ''}definite{why}; {of} is {lowest:.6g}"
                     f"{below} ({what} = {arr.tolist()})", block)
    return arr


def policy_gain(value: Any, what: str = "K0", block: str | None = None) -> np.ndarray:
    """``value`` as a finite ``(n, 2n)`` admittance policy gain (``u = -K xi``,
    ``xi = [q~; q~_d]``); raises :class:`ValueError` (a :class:`BlockError`
    with ``block``) naming ``what`` otherwise: the shape when it is wrong,
    the entries when they are not finite.

    Examples
    --------
    >>> policy_gain([[-1.0, 0.1]]).shape
    (1, 2)
    >>> policy_gain([[float("nan"), 0.1]])
    Traceback (most recent call last):
    ...
    ValueError: parameter 'K0' has non-finite entries [[nan, 0.1]]: a policy gain must be finite
    """
    K = _as_float_array(value)
    if K is None:
        raise _error(f"parameter '{what}' must be a real (n, 2n) policy gain, got {value!r}",
                     block)
    if K.ndim != 2 or K.shape[0] == 0 or K.shape[1] != 2 * K.shape[0]:
        raise _error(f"parameter '{what}' must be a finite (n, 2n) policy gain, got shape "
                     f"{K.shape}", block)
    if not np.all(np.isfinite(K)):
        raise _error(f"parameter '{what}' has non-finite entries {K.tolist()}: a policy gain "
                     "must be finite", block)
    return K


def check_weight(arr: Any, what: str, *, definite: bool) -> np.ndarray:
    """A cost weight, symmetrized, checked positive definite (``definite``) or
    semidefinite: :func:`positive_definite` with the absolute floor 1 below unit
    size (``floor=1``), as the Riccati solvers need.

    Raises :class:`ValueError` naming ``what``, its smallest eigenvalue and what is
    allowed.

    Examples
    --------
    >>> check_weight([[2.0, 0.0], [0.0, 1.0]], "R", definite=True)
    array([[2., 0.],
           [0., 1.]])
    """
    arr = np.asarray(arr, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} has non-finite entries: {arr.tolist()}")
    return positive_definite(arr, arr.shape[0] if arr.ndim else 1, what,
                             semidefinite=not definite, floor=1.0)


#: Joints assumed when every joint parameter of a *block* is a scalar and no
#: ``n`` or arm model says otherwise: the paper's two-link arm.
DEFAULT_JOINTS = 2


def joint_count(values: Mapping[str, Any], n: Any = None, block: str | None = None, *,
                default: int = DEFAULT_JOINTS, n_from: str = "n") -> int:
    """The number of joints the shapes of ``values`` imply: the one rule of the toolbox.

    A vector of ``n`` (one entry per joint) or an ``n x n`` matrix implies
    ``n``; a scalar implies nothing (it is broadcast); another shape is
    refused.  ``n``, when given (``n_from`` names where it came from, e.g. an
    arm model), must agree with every implied count.  With every value a
    scalar and no ``n``: ``default`` (blocks: :data:`DEFAULT_JOINTS`, the
    paper's arm; a study of one scalar system passes 1).  Disagreements raise
    :class:`BlockError` naming the block (``ValueError`` without one) and every
    count.

    Examples
    --------
    >>> joint_count({"damping": [0.1, 0.2], "stiffness": 3.0})
    2
    >>> joint_count({"damping": 0.1}, default=1)
    1
    >>> joint_count({"mass": [[1.0, 0.0], [0.0, 1.0]]}, n=3)
    Traceback (most recent call last):
    ...
    ValueError: the parameters imply different numbers of joints (n -> 3, mass -> 2)
    """
    found: dict[str, int] = {}
    if n is not None:
        found[n_from] = positive_integer(n, "n", block, reason="the number of joints")
    for what, value in values.items():
        if value is None:
            continue
        shape = np.shape(value)
        if len(shape) == 1 or (len(shape) == 2 and shape[0] == shape[1]):
            found[what] = shape[0]
        elif len(shape) > 0:
            raise _error(f"parameter '{what}' has shape {shape}: give a scalar, a vector of "
                         "n (a diagonal) or an n x n matrix", block)
    sizes = set(found.values())
    if len(sizes) > 1:
        text = ", ".join(f"{k} -> {v}" for k, v in found.items())
        raise _error(f"the parameters imply different numbers of joints ({text})", block)
    return sizes.pop() if sizes else int(default)


def real_array(value: Any, what: str, block: str | None = None, *,
               finite: bool = True) -> np.ndarray:
    """``value`` as a float array: a scalar or a rectangular array of real numbers
    (``finite=False`` lets ``+-inf`` through, e.g. for saturation limits).

    Ragged lists, text and other objects numpy cannot read as numbers raise
    :class:`BlockError` naming ``what`` (``ValueError`` without a block).

    Examples
    --------
    >>> real_array([1, 2], "value")
    array([1., 2.])
    >>> real_array([1.0, [2.0, 3.0]], "value")
    Traceback (most recent call last):
    ...
    ValueError: value must be a number or a rectangular array of numbers, got [1.0, [2.0, 3.0]]
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise _error(f"{_subject(what, block)} must be a number or a rectangular array of "
                     f"numbers, got {_short(value)}", block) from None
    bad = np.isnan(arr) if not finite else ~np.isfinite(arr)
    if np.any(bad):
        raise _error(f"{_subject(what, block)} has {'NaN' if not finite else 'non-finite'} "
                     f"entries: {arr.tolist()}", block)
    return arr


def broadcast_parameters(values: Mapping[str, np.ndarray], block: str | None = None
                         ) -> list[np.ndarray]:
    """The arrays broadcast to one common shape (copies); a :class:`BlockError` naming
    every shape if they do not broadcast.

    Examples
    --------
    >>> [a.shape for a in broadcast_parameters({"after": np.ones(2), "before": np.zeros(())})]
    [(2,), (2,)]
    """
    try:
        return [a.copy() for a in np.broadcast_arrays(*values.values())]
    except ValueError:
        shapes = ", ".join(f"{k} {np.shape(v)}" for k, v in values.items())
        raise _error(f"the parameters do not broadcast to one shape: {shapes}", block) \
            from None


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."
