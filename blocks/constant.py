"""Constant source."""

from __future__ import annotations

from typing import Any

from .block import Source
from .validation import real_array

__all__ = ["Constant"]


class Constant(Source):
    """Output a constant value ``y = value`` (its shape is the port's shape).

    Parameters
    ----------
    value
        Scalar, vector or matrix.
    unit
        Optional unit string of the output.
    name
        Block name.

    Examples
    --------
    >>> from admittance.blocks import Constant, evaluate_block
    >>> evaluate_block(Constant([1.0, 2.0]))["y"]
    array([1., 2.])
    """

    def __init__(self, value: Any, *, unit: str | None = None, name: str | None = None):
        super().__init__(name)
        value = real_array(value, "value", self.name)
        self.add_output("y", value.shape, unit=unit, description="the constant")
        self.add_parameter("value", value)

    def output(self, t, p, xp):
        return p.value
