"""A one-dimensional lookup table: piecewise linear interpolation written with ``xp``."""

from __future__ import annotations

from typing import Any

import numpy as np

from .block import Function
from .errors import BlockError
from .validation import finite_parameter

__all__ = ["LookupTable1D", "interpolate"]

EXTRAPOLATIONS = ("clip", "linear")


def interpolate(u: Any, x: Any, y: Any, extrapolation: str = "clip", xp: Any = np) -> Any:
    """Piecewise linear interpolation of the table ``(x, y)`` at ``u``, elementwise.

    Written with ``xp.clip`` and ``xp.minimum``/``xp.maximum`` only, so it
    traces into CasADi: the value is a sum of hat functions,
    ``y = sum_i y_i w_i(u)``, where on the segment ``[x_k, x_k+1]`` only
    ``w_k = (x_k+1 - u) / h_k`` and ``w_k+1 = (u - x_k) / h_k`` are nonzero
    (every other term is an exact zero), which is the interpolation formula
    of :func:`numpy.interp` up to rounding.  The cost is linear in the number
    of points.

    Parameters
    ----------
    u
        Where to interpolate (any shape; a CasADi expression under
        :data:`~admittance.blocks.namespaces.casadi_xp`).
    x, y
        The breakpoints, strictly increasing, and the values (one each).
    extrapolation
        Outside ``[x_0, x_n]``: ``"clip"`` holds the end values (as
        :func:`numpy.interp`), ``"linear"`` extends the first and last
        segments.
    xp
        The array namespace.

    Examples
    --------
    >>> import numpy as np
    >>> interpolate(np.array([-1.0, 0.5, 3.0]), [0.0, 1.0, 2.0], [0.0, 2.0, 0.0])
    array([0., 1., 0.])
    >>> interpolate(np.array([-1.0, 3.0]), [0.0, 1.0, 2.0], [0.0, 2.0, 0.0], "linear")
    array([-2., -2.])
    """
    n = x.shape[0] if hasattr(x, "shape") else len(x)  # a column of symbols has no len()
    total = 0.0
    for i in range(n):
        if i == 0:
            w = xp.clip((x[1] - u) / (x[1] - x[0]), 0.0, 1.0)
        elif i == n - 1:
            w = xp.clip((u - x[i - 1]) / (x[i] - x[i - 1]), 0.0, 1.0)
        else:
            w = xp.maximum(xp.minimum((u - x[i - 1]) / (x[i] - x[i - 1]),
                                      (x[i + 1] - u) / (x[i + 1] - x[i])), 0.0)
        total = total + y[i] * w
    if extrapolation == "linear":
        first = (y[1] - y[0]) / (x[1] - x[0])
        last = (y[n - 1] - y[n - 2]) / (x[n - 1] - x[n - 2])
        total = total + first * xp.minimum(u - x[0], 0.0) + last * xp.maximum(u - x[n - 1], 0.0)
    return total


def _table(x_points: Any, y_points: Any, block: str) -> tuple[np.ndarray, np.ndarray]:
    x = finite_parameter(x_points, "x_points", block, "a vector of real breakpoints")
    y = finite_parameter(y_points, "y_points", block, "a vector of real values")
    if x.ndim != 1 or x.size < 2:
        raise BlockError(f"parameter 'x_points' must be a vector of at least 2 breakpoints, got "
                         f"shape {x.shape}", block=block)
    with np.errstate(over="ignore"):  # differences beyond the largest float: refused below
        steps = np.diff(x)
    if not np.all(steps > 0):
        k = int(np.argmax(steps <= 0))
        raise BlockError(f"parameter 'x_points' must be strictly increasing; x_points[{k}] = "
                         f"{x[k]:g} and x_points[{k + 1}] = {x[k + 1]:g}", block=block)
    if not np.all(np.isfinite(steps)):
        raise BlockError("parameter 'x_points' has breakpoints whose differences overflow",
                         block=block)
    if y.shape != x.shape:
        raise BlockError(f"parameter 'y_points' has shape {y.shape}; one value per breakpoint "
                         f"is {x.shape}", block=block)
    return x, y


class LookupTable1D(Function):
    """``y = table(u)``: piecewise linear interpolation, elementwise, traceable.

    Parameters
    ----------
    x_points
        Breakpoints, strictly increasing, at least two, finite.
    y_points
        The table's values at the breakpoints (as many).
    extrapolation
        ``"clip"`` (hold the end values, as :func:`numpy.interp`) or
        ``"linear"`` (extend the first and last segments).
    shape
        Shape of ``u`` and ``y`` (the table applies to every entry).
    unit_in, unit_out, name
        Port units and block name.

    Notes
    -----
    The interpolation is :func:`interpolate`, one formula for the numeric and
    the compiled backend; its cost grows with the number of breakpoints, so
    it suits tables of tens of points.  ``x_points`` and ``y_points`` are
    parameters: ``simulate(params={"table.y_points": ...})`` changes the
    values (same number of points, increasing breakpoints).

    Examples
    --------
    >>> from admittance.blocks import LookupTable1D, evaluate_block
    >>> table = LookupTable1D([0.0, 1.0, 3.0], [0.0, 10.0, 30.0], shape=3)
    >>> evaluate_block(table, inputs={"u": [0.5, 2.0, 5.0]})["y"]
    array([ 5., 20., 30.])
    """

    def __init__(self, x_points: Any, y_points: Any, extrapolation: str = "clip",
                 shape: Any = (), *, unit_in: str | None = None, unit_out: str | None = None,
                 name: str | None = None):
        super().__init__(name)
        if extrapolation not in EXTRAPOLATIONS:
            raise BlockError(f"parameter 'extrapolation' must be 'clip' or 'linear', got "
                             f"{extrapolation!r}", block=self.name)
        self.extrapolation = extrapolation
        x, y = _table(x_points, y_points, self.name)
        port = self.add_input("u", shape, unit=unit_in)
        self.add_output("y", port.shape, unit=unit_out, description="interpolated value")
        self.add_parameter("x_points", x)
        self.add_parameter("y_points", y)

    def check_parameter(self, name: str, value: Any) -> Any:
        """Overrides keep the number of points; breakpoints stay strictly increasing."""
        value = super().check_parameter(name, value)
        if name == "x_points":
            _table(value, self.params["y_points"], self.name)
        return value

    def output(self, t, u, p, xp):
        return interpolate(u[0], p.x_points, p.y_points, self.extrapolation, xp)
