"""Relay with hysteresis, switching at located zero crossings."""

from __future__ import annotations

import numpy as np

from .block import Discrete
from .errors import BlockError
from .validation import finite_scalar

__all__ = ["Relay"]


class Relay(Discrete):
    """A relay with hysteresis: ``y = on_value`` once ``u`` rises through ``on``, ``off_value``
    once it falls through ``off`` (``off <= on``), and held in between.

    The switching instants are zero crossings of ``u - on`` (rising) and ``u - off``
    (falling), located in time by the scheduler (see
    :mod:`admittance.diagrams.simulator`), so a fixed step switches exactly there;
    they are recorded in ``result.events[<relay>]``.  The mode (on or off) is the
    block's discrete state; it has no sample times.

    Parameters
    ----------
    on, off
        Switch-on and switch-off thresholds for ``u`` (``off <= on``).
    on_value, off_value
        The output in each mode.
    initially_on
        The mode at the start.
    name
        Block name.

    Examples
    --------
    >>> from admittance.blocks import Relay, evaluate_block
    >>> relay = Relay(0.5, -0.5, on_value=1.0, off_value=-1.0)
    >>> float(evaluate_block(relay, inputs={"u": 0.0}, discrete_state=[1.0])["y"])
    1.0
    """

    def __init__(self, on: float = 0.0, off: float = 0.0, *, on_value: float = 1.0,
                 off_value: float = 0.0, initially_on: bool = False,
                 name: str | None = None):
        super().__init__(name)
        on = finite_scalar(on, "on", self.name)
        off = finite_scalar(off, "off", self.name)
        if off > on:
            raise BlockError(f"the switch-off threshold off = {off:g} is above the switch-on "
                             f"threshold on = {on:g}: hysteresis needs off <= on",
                             block=self.name)
        self.add_input("u", (), description="switching signal")
        self.add_output("y", (), feedthrough=(), description="relay output")
        self.add_parameter("on", np.array(on))
        self.add_parameter("off", np.array(off))
        self.add_parameter("on_value", np.array(finite_scalar(on_value, "on_value", self.name)))
        self.add_parameter("off_value",
                           np.array(finite_scalar(off_value, "off_value", self.name)))
        self.declare_discrete_state(1, [1.0 if initially_on else 0.0])
        self.declare_zero_crossings("rising", "falling")

    def output(self, t, xd, u, p, xp):
        return xp.where(xd[0] > 0.5, p.on_value, p.off_value)

    def update(self, t, xd, u, p, xp):  # no sample times: the mode changes at crossings
        return xd

    def crossing(self, t, xd, u, p, xp):
        return np.array([u[0] - p.on, u[0] - p.off])

    def on_crossing(self, t, xd, u, p, xp, which):
        if 0 in which and xd[0] < 0.5:
            return np.array([1.0])
        if 1 in which and xd[0] > 0.5:
            return np.array([0.0])
        return xd
