"""Gain: a scalar, elementwise or matrix multiplication."""

from __future__ import annotations

from typing import Any

import numpy as np

from .block import Function, as_shape
from .errors import BlockError
from .validation import real_array

__all__ = ["Gain"]


class Gain(Function):
    """``y = k * u`` (scalar or elementwise ``k``) or ``y = k @ u`` (matrix ``k``).

    Parameters
    ----------
    k
        The gain.  A matrix of shape ``(p, m)`` maps an input of shape ``(m,)``
        to an output of shape ``(p,)``.
    shape
        Input shape for a scalar or elementwise gain (default: the shape of ``k``).
    matrix
        Treat a 2-D ``k`` as a matrix (default) rather than elementwise.
    unit_in, unit_out, name
        Port units and block name.

    Examples
    --------
    >>> import numpy as np
    >>> from admittance.blocks import Gain, evaluate_block
    >>> evaluate_block(Gain([[1.0, 2.0]]), inputs={"u": [3.0, 4.0]})["y"]
    array([11.])
    >>> evaluate_block(Gain(2.0, shape=3), inputs={"u": [1.0, 2.0, 3.0]})["y"]
    array([2., 4., 6.])
    """

    def __init__(self, k: Any, shape: Any = None, *, matrix: bool = True,
                 unit_in: str | None = None, unit_out: str | None = None,
                 name: str | None = None):
        super().__init__(name)
        k = real_array(k, "k", self.name)
        self.matrix = bool(matrix and k.ndim == 2)
        if self.matrix:
            if shape is not None and tuple(np.atleast_1d(shape)) != (k.shape[1],):
                raise BlockError(f"a matrix gain of shape {k.shape} takes inputs of shape "
                                 f"({k.shape[1]},), not {shape}", block=self.name)
            shape_in, shape_out = (k.shape[1],), (k.shape[0],)
        else:
            shape_in = k.shape if shape is None else as_shape(shape, "shape of input 'u'")
            try:
                shape_out = np.broadcast_shapes(k.shape, shape_in)
            except ValueError:
                raise BlockError(f"gain of shape {k.shape} does not broadcast with inputs "
                                 f"of shape {shape_in}", block=self.name) from None
        self.add_input("u", shape_in, unit=unit_in)
        self.add_output("y", shape_out, unit=unit_out)
        self.add_parameter("k", k)

    def output(self, t, u, p, xp):
        if self.matrix:  # fixed at construction, not a branch on a signal
            return p.k @ u[0]
        return p.k * u[0]
