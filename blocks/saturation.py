"""Saturation."""

from __future__ import annotations

from typing import Any

import numpy as np

from .block import Function
from .errors import BlockError
from .validation import broadcast_parameters, real_array

__all__ = ["Saturation"]


class Saturation(Function):
    """``y = min(max(u, lower), upper)`` elementwise.

    Parameters
    ----------
    lower, upper
        Limits (``lower <= upper``), broadcast to ``shape``.
    shape, unit, name
        Port shape and unit, block name.

    Examples
    --------
    >>> from admittance.blocks import Saturation, evaluate_block
    >>> evaluate_block(Saturation(-1.0, 1.0, shape=3), inputs={"u": [-5, 0.5, 5]})["y"]
    array([-1. ,  0.5,  1. ])
    """

    def __init__(self, lower: Any = -1.0, upper: Any = 1.0, shape: Any = (), *,
                 unit: str | None = None, name: str | None = None):
        super().__init__(name)
        self.add_input("u", shape, unit=unit)
        port = self.add_output("y", shape, unit=unit)
        limits = {"lower": real_array(lower, "lower", self.name, finite=False),
                  "upper": real_array(upper, "upper", self.name, finite=False),
                  "shape": np.zeros(port.shape)}
        lower, upper, _ = broadcast_parameters(limits, self.name)
        if lower.shape != port.shape:
            raise BlockError(f"limits of shape {lower.shape} do not fit the signal's shape "
                             f"{port.shape}", block=self.name)
        if np.any(lower > upper):
            raise BlockError(f"lower limit {lower} exceeds upper limit {upper}", block=self.name)
        self.add_parameter("lower", lower)
        self.add_parameter("upper", upper)

    def output(self, t, u, p, xp):
        return xp.clip(u[0], p.lower, p.upper)
