"""Integrator, optionally reset by a zero crossing of an input (as Simulink's)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .block import CROSSING_DIRECTIONS, Continuous
from .errors import BlockError

__all__ = ["Integrator"]


class Integrator(Continuous):
    """``x' = u``, ``y = x`` (no feedthrough, so it breaks algebraic loops).

    Parameters
    ----------
    shape
        Shape of input, state and output.
    initial
        Initial state, and the value a reset returns to unless ``external_initial``.
    reset
        ``None`` (no reset), ``"rising"``, ``"falling"`` or ``"either"``: the
        block gets a scalar input ``reset`` whose zero crossing in that
        direction resets the state (located in time by the scheduler; see
        :mod:`admittance.diagrams.simulator`).
    external_initial
        With ``reset``: an input ``x0`` of the state's shape gives the value to
        reset to.  It is read just before the reset and does not feed
        through to ``y``, so ``x0 = -e * y`` of the same integrator (a
        bouncing ball) is no algebraic loop.
    unit_in, unit_out, name
        Port units and block name.

    Examples
    --------
    >>> from admittance.blocks import Integrator, evaluate_block
    >>> ev = evaluate_block(Integrator(2, initial=[1.0, 0.0]), inputs={"u": [0.5, 0.0]})
    >>> ev["y"], ev.derivative
    (array([1., 0.]), array([0.5, 0. ]))
    >>> list(Integrator(reset="falling", external_initial=True).inputs)
    ['u', 'reset', 'x0']
    """

    def __init__(self, shape: Any = (), initial: Any = 0.0, *, reset: str | None = None,
                 external_initial: bool = False, unit_in: str | None = None,
                 unit_out: str | None = None, name: str | None = None):
        super().__init__(name)
        self.add_input("u", shape, unit=unit_in)
        port = self.add_output("y", shape, unit=unit_out, feedthrough=())
        self.declare_state(port.shape, initial)
        if reset is None:
            if external_initial:
                raise BlockError("external_initial=True needs a reset direction (reset="
                                 "'rising', 'falling' or 'either')", block=self.name)
            return
        if reset not in CROSSING_DIRECTIONS:
            raise BlockError(f"reset must be None or one of {', '.join(CROSSING_DIRECTIONS)}, "
                             f"got {reset!r}", block=self.name)
        self.add_input("reset", (), description=f"resets the state when it crosses 0 "
                       f"({reset})")
        if external_initial:
            self.add_input("x0", port.shape, unit=unit_out,
                           description="value the state is reset to")
        self._external = bool(external_initial)
        self.declare_zero_crossings(reset)

    def output(self, t, x, u, p, xp):
        return x

    def derivative(self, t, x, u, p, xp):
        return u[0]

    def crossing(self, t, x, u, p, xp):
        return u[1]

    def on_crossing(self, t, x, u, p, xp, which):
        return np.array(u[2] if self._external else self.initial_state, dtype=float)
