"""Elementwise product and quotient of inputs."""

from __future__ import annotations

from typing import Any

from .block import Function
from .errors import BlockError

__all__ = ["Product"]


class Product(Function):
    """``y = u0 * u1 / u2 ...`` elementwise, one operator per input.

    Parameters
    ----------
    ops
        ``"*"`` multiplies, ``"/"`` divides; the first input is the starting value
        when ``ops[0] == "*"`` and its reciprocal when ``"/"``.
    shape
        Shape of every input and of the output.
    name
        Block name.

    Examples
    --------
    >>> from admittance.blocks import Product, evaluate_block
    >>> float(evaluate_block(Product("*/"), inputs={"u0": 6.0, "u1": 3.0})["y"])
    2.0
    """

    def __init__(self, ops: str = "**", shape: Any = (), *, name: str | None = None):
        super().__init__(name)
        if not ops or any(c not in "*/" for c in ops):
            raise BlockError(f"ops must be a non-empty string of '*' and '/', got {ops!r}",
                             block=self.name)
        for i, c in enumerate(ops):
            self.add_input(f"u{i}", shape, description="factor" if c == "*" else "divisor")
        self.add_output("y", shape)
        self.ops = ops  # structure, fixed at construction

    def output(self, t, u, p, xp):
        y = u[0] if self.ops[0] == "*" else 1.0 / u[0]
        for c, v in zip(self.ops[1:], u[1:]):
            y = y * v if c == "*" else y / v
        return y
