"""Array namespaces handed to block methods as ``xp``.

Blocks compute with ``xp``: :mod:`numpy` for numeric simulation, and
:data:`casadi_xp` when the compiled backend traces a diagram into CasADi
symbols.  Under :data:`casadi_xp` every signal is a CasADi matrix: a scalar
port is 1x1, a vector port of length ``n`` a column ``n x 1``, a matrix port
``r x c``; numpy parameters mix with symbols as they do in CasADi
(``K @ x``, ``k * x``).

Only the functions below exist in :data:`casadi_xp`; a block that needs
another one, or that branches in Python on a signal value, cannot be traced
and the compiled backend says which block and why.  Blocks that need
CasADi-specific code test ``xp is numpy`` (a branch on the namespace, not on
a signal, is allowed).

Examples
--------
>>> import casadi as ca
>>> from admittance.blocks.namespaces import casadi_xp
>>> x = ca.SX.sym("x", 2)
>>> casadi_xp.stack([x[0], casadi_xp.sin(x[1])]).shape
(2, 1)
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["BufferedFunction", "SameInputs", "casadi_xp", "to_casadi"]


def to_casadi(value: Any) -> Any:
    """A numpy array, number or object array of symbols as a CasADi matrix
    (vectors become columns, scalars 1x1)."""
    if isinstance(value, (ca.SX, ca.MX, ca.DM)):
        return value
    arr = np.asarray(value)
    if arr.dtype == object:
        flat = [to_casadi(v) for v in arr.ravel()]
        col = ca.vertcat(*flat) if flat else ca.DM.zeros(0, 1)
        if arr.ndim <= 1:
            return col
        r, c = arr.shape
        return ca.reshape(col, c, r).T  # numpy is row-major
    arr = arr.astype(float)
    if arr.ndim == 0:
        return ca.DM(float(arr))
    if arr.ndim == 1:
        return ca.DM(arr.reshape(-1, 1))
    return ca.DM(arr)


def _where(cond: Any, a: Any, b: Any) -> Any:
    return ca.if_else(to_casadi(cond), to_casadi(a), to_casadi(b))


def _clip(x: Any, lo: Any, hi: Any) -> Any:
    return ca.fmin(ca.fmax(to_casadi(x), to_casadi(lo)), to_casadi(hi))


def _stack(values: Any) -> Any:
    return ca.vertcat(*[to_casadi(v) for v in values])


def _concatenate(values: Any) -> Any:
    return ca.vertcat(*[to_casadi(v) for v in values])


def _asarray(value: Any, dtype: Any = None) -> Any:
    return to_casadi(value)


def _reshape(x: Any, shape: Any) -> Any:
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    x = to_casadi(x)
    if len(shape) == 0:
        return ca.reshape(x, 1, 1)
    if len(shape) == 1:
        return ca.reshape(x.T, -1, 1) if x.shape[1] > 1 else ca.reshape(x, shape[0], 1)
    r, c = shape
    return ca.reshape(ca.reshape(x.T, -1, 1), c, r).T  # row-major, as numpy


def _sum(x: Any) -> Any:
    return ca.sum1(ca.sum2(to_casadi(x)))


casadi_xp = SimpleNamespace(
    __name__="casadi_xp",
    sin=ca.sin, cos=ca.cos, tan=ca.tan, exp=ca.exp, log=ca.log, sqrt=ca.sqrt,
    tanh=ca.tanh, arctan2=ca.atan2, abs=ca.fabs, sign=ca.sign,
    maximum=lambda a, b: ca.fmax(to_casadi(a), to_casadi(b)),
    minimum=lambda a, b: ca.fmin(to_casadi(a), to_casadi(b)),
    where=_where, clip=_clip, stack=_stack, concatenate=_concatenate, asarray=_asarray,
    reshape=_reshape, sum=_sum, dot=lambda a, b: ca.dot(to_casadi(a), to_casadi(b)),
    matmul=lambda a, b: ca.mtimes(to_casadi(a), to_casadi(b)),
    zeros=lambda shape: to_casadi(np.zeros(shape)),
    eye=lambda n: ca.DM.eye(int(n)),
    kron=lambda a, b: ca.kron(to_casadi(a), to_casadi(b)),
    outer=lambda a, b: ca.mtimes(to_casadi(a), to_casadi(b).T),
    diag=lambda v: ca.diag(to_casadi(v)),
    linalg=SimpleNamespace(solve=lambda A, b: ca.solve(to_casadi(A), to_casadi(b))),
    pi=np.pi,
)
"""The CasADi array namespace (see the module documentation)."""


class SameInputs:
    """The last value computed from some inputs, returned again for the same objects.

    A traced block's output and derivative are handed the same input symbols
    by the engine; what both compute from them (a basis, a linear solve)
    is then one node of the graph, evaluated once per RK4 stage, where two
    separately built copies were evaluated twice (CasADi does not merge
    them).  Inputs are compared by identity, and the memo keeps them alive,
    so a new object never passes for an old one.

    Examples
    --------
    >>> import casadi as ca
    >>> memo, q = SameInputs(), ca.MX.sym("q", 2)
    >>> a = memo((q,), lambda: ca.exp(q))
    >>> memo((q,), lambda: ca.exp(q)) is a, memo((ca.MX.sym("r", 2),), lambda: q) is a
    (True, False)
    """

    def __init__(self) -> None:
        self._inputs: tuple = ()
        self._value: Any = None

    def __call__(self, inputs: tuple, compute: Any) -> Any:
        """``compute()``, or its last result if ``inputs`` are the same objects as then."""
        if len(inputs) == len(self._inputs) and all(
                a is b for a, b in zip(inputs, self._inputs, strict=True)):
            return self._value
        value = compute()
        self._inputs, self._value = tuple(inputs), value
        return value


class BufferedFunction:
    """Evaluate a CasADi function on preallocated numpy buffers (not re-entrant).

    A plain call converts every argument through SWIG, tens of microseconds
    for a few numbers and ~0.1 ms for a few thousand; ``Function.buffer``
    reads ``args`` and writes ``res`` in place.  The results are overwritten
    by the next call: copy what must be kept.

    Examples
    --------
    >>> import casadi as ca
    >>> x = ca.SX.sym("x", 2)
    >>> f = BufferedFunction(ca.Function("f", [x], [ca.sum1(x), x * x]))
    >>> total, squares = f([3.0, 4.0])
    >>> float(total[0]), squares.tolist()
    (7.0, [9.0, 16.0])
    """

    def __init__(self, fn: Any):
        self.fn = fn
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._buf, self.evaluate = fn.buffer()  # evaluate(): on args as they are now
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *values: Any) -> list[np.ndarray]:
        """Copy ``values`` (one per input, flattened) into the buffers and evaluate."""
        for arg, value in zip(self.args, values, strict=True):
            arg[:] = np.ravel(value)
        self.evaluate()
        return self.res
