"""Sum of inputs with signs."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from .block import Function
from .errors import BlockError

__all__ = ["Sum"]


class Sum(Function):
    """``y = s0 u0 + s1 u1 + ...`` with signs ``+`` or ``-``.

    Parameters
    ----------
    signs
        One character per input, e.g. ``"+-"`` for ``y = u0 - u1``.
    shape
        Shape of every input and of the output.
    names
        Input port names (default ``u0, u1, ...``).
    unit, name
        Unit of all ports, block name.

    Examples
    --------
    >>> from admittance.blocks import Sum, evaluate_block
    >>> float(evaluate_block(Sum("+-"), inputs={"u0": 3.0, "u1": 1.0})["y"])
    2.0
    """

    def __init__(self, signs: str = "++", shape: Any = (), *,
                 names: Sequence[str] | None = None, unit: str | None = None,
                 name: str | None = None):
        super().__init__(name)
        if not signs or any(c not in "+-" for c in signs):
            raise BlockError(f"signs must be a non-empty string of '+' and '-', got {signs!r}",
                             block=self.name)
        names = [f"u{i}" for i in range(len(signs))] if names is None else list(names)
        if len(names) != len(signs):
            raise BlockError(f"{len(signs)} signs but {len(names)} input names", block=self.name)
        for n, s in zip(names, signs):
            self.add_input(n, shape, unit=unit, description=f"summed with sign {s}")
        self.add_output("y", shape, unit=unit)
        self.add_parameter("signs", tuple(1.0 if c == "+" else -1.0 for c in signs))

    def output(self, t, u, p, xp):
        y = p.signs[0] * u[0]
        for s, v in zip(p.signs[1:], u[1:]):
            y = y + s * v
        return y
