"""Integrator."""

from __future__ import annotations

from typing import Any

from .block import Continuous

__all__ = ["Integrator"]


class Integrator(Continuous):
    """``x' = u``, ``y = x`` (no feedthrough, so it breaks algebraic loops).

    Parameters
    ----------
    shape
        Shape of input, state and output.
    initial
        Initial state.
    unit_in, unit_out, name
        Port units and block name.

    Examples
    --------
    >>> from admittance.blocks import Integrator, evaluate_block
    >>> ev = evaluate_block(Integrator(2, initial=[1.0, 0.0]), inputs={"u": [0.5, 0.0]})
    >>> ev["y"], ev.derivative
    (array([1., 0.]), array([0.5, 0. ]))
    """

    def __init__(self, shape: Any = (), initial: Any = 0.0, *, unit_in: str | None = None,
                 unit_out: str | None = None, name: str | None = None):
        super().__init__(name)
        self.add_input("u", shape, unit=unit_in)
        port = self.add_output("y", shape, unit=unit_out, feedthrough=())
        self.declare_state(port.shape, initial)

    def output(self, t, x, u, p, xp):
        return x

    def derivative(self, t, x, u, p, xp):
        return u[0]
