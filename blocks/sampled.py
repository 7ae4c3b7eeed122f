"""Sampled blocks: a zero-order hold and a function evaluated at sample times."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from .block import Discrete
from .errors import BlockError

__all__ = ["SampledFunction", "ZeroOrderHold"]


class ZeroOrderHold(Discrete):
    """Sample ``u`` every ``period`` seconds and hold it: ``y(t) = u(t_k)`` on ``[t_k, t_k+1)``.

    Parameters
    ----------
    period, offset
        Sample times ``t_k = offset + k * period``.
    shape
        Signal shape.
    initial
        Output before the first sample (only visible when ``offset > 0``).
    unit, name
        Port unit and block name.

    Examples
    --------
    >>> from admittance.blocks import ZeroOrderHold, evaluate_block
    >>> evaluate_block(ZeroOrderHold(0.1), inputs={"u": 4.0}).update
    array(4.)
    """

    def __init__(self, period: float, shape: Any = (), *, offset: float = 0.0,
                 initial: Any = 0.0, unit: str | None = None, name: str | None = None):
        super().__init__(name)
        self.add_input("u", shape, unit=unit)
        port = self.add_output("y", shape, unit=unit, feedthrough=())
        self.declare_discrete_state(port.shape, initial)
        self.declare_sampling(period, offset)

    def output(self, t, xd, u, p, xp):
        return xd

    def update(self, t, xd, u, p, xp):
        return u[0]


class SampledFunction(Discrete):
    """Evaluate ``function(t, *inputs)`` at sample times and hold the result.

    The output changes only at sample instants (it has no feedthrough), which
    is how a digital controller behaves: it reads its inputs at ``t_k`` and its
    output is held until ``t_k+1``.

    Parameters
    ----------
    function
        ``function(t, u0, u1, ...) -> array`` of shape ``shape``, pure.
    inputs
        ``{name: shape}`` of the input ports, in argument order.
    shape
        Output shape.
    period, offset
        Sample times ``t_k = offset + k * period``.
    initial
        Output before the first sample.
    name
        Block name.

    Examples
    --------
    >>> from admittance.blocks import SampledFunction, evaluate_block
    >>> f = SampledFunction(lambda t, e: 2.0 * e, {"e": ()}, (), period=0.01)
    >>> evaluate_block(f, inputs={"e": 1.5}).update
    array(3.)
    """

    def __init__(self, function: Callable[..., Any], inputs: Mapping[str, Any], shape: Any,
                 period: float, *, offset: float = 0.0, initial: Any = 0.0,
                 name: str | None = None):
        super().__init__(name)
        if not callable(function):
            raise BlockError("function must be callable", block=self.name)
        for key, sh in inputs.items():
            self.add_input(key, sh)
        port = self.add_output("y", shape, feedthrough=())
        self.declare_discrete_state(port.shape, initial)
        self.declare_sampling(period, offset)
        self.add_parameter("function", function)

    def output(self, t, xd, u, p, xp):
        return xd

    def update(self, t, xd, u, p, xp):
        return xp.asarray(p.function(t, *u), dtype=float).reshape(np.shape(xd))
