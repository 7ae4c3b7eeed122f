"""Time-signal sources: a sine wave, and a signal from any callable of time."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .block import Source
from .errors import BlockError
from .validation import broadcast_parameters, finite_parameter, real_array

__all__ = ["Signal", "Sine"]


class Sine(Source):
    """``y = bias + amplitude * sin(frequency * t + phase)``, elementwise.

    Parameters
    ----------
    amplitude, frequency, phase, bias
        Frequency in rad/s, phase in rad; all broadcast to a common shape.
    unit, name
        Output unit and block name.

    Examples
    --------
    >>> import numpy as np
    >>> from admittance.blocks import Sine, evaluate_block
    >>> y = evaluate_block(Sine(2.0, frequency=np.pi), t=0.5)["y"]
    >>> float(np.round(y, 12))
    2.0
    """

    def __init__(self, amplitude: Any = 1.0, frequency: Any = 1.0, phase: Any = 0.0,
                 bias: Any = 0.0, *, unit: str | None = None, name: str | None = None):
        super().__init__(name)
        given = {"amplitude": amplitude, "frequency": frequency, "phase": phase, "bias": bias}
        a, w, ph, b = broadcast_parameters(
            {k: real_array(v, k, self.name) for k, v in given.items()}, self.name)
        self.add_output("y", a.shape, unit=unit, description="sine wave")
        for key, value in zip(("amplitude", "frequency", "phase", "bias"), (a, w, ph, b)):
            self.add_parameter(key, value.copy())

    def output(self, t, p, xp):
        return p.bias + p.amplitude * xp.sin(p.frequency * t + p.phase)


class Signal(Source):
    """A signal from a callable of time, ``y = function(t)``.

    Parameters
    ----------
    function
        ``function(t) -> array``.  It should be a pure function of ``t``.
        Written with numpy, it is evaluated by calling it; a later compiled
        backend can trace it only if it uses operations that accept symbols.
    shape
        Output shape; by default the shape of ``function(0.0)``.
    jumps
        Times at which ``function`` jumps (``t > 2`` in it means a jump at 2):
        the solvers end a step there and use the value just before it, so a
        fixed step keeps its order (:meth:`~admittance.blocks.block.Block.jump_times`).
    unit, name
        Output unit and block name.

    Examples
    --------
    >>> import numpy as np
    >>> from admittance.blocks import Signal, evaluate_block
    >>> qd = Signal(lambda t: np.array([0.3 + 0.2 * np.exp(-t), 0.3 * np.exp(-t)]))
    >>> evaluate_block(qd, t=0.0)["y"]
    array([0.5, 0.3])
    """

    def __init__(self, function: Callable[[float], Any], shape: Any = None, *,
                 jumps: Any = (), unit: str | None = None, name: str | None = None):
        super().__init__(name)
        if not callable(function):
            raise BlockError(f"function must be callable, got {type(function).__name__}",
                             block=self.name)
        if shape is None:
            shape = np.shape(function(0.0))
        self.add_output("y", shape, unit=unit, description="signal from a callable")
        self.add_parameter("function", function)
        self._jumps = tuple(float(v) for v in np.ravel(finite_parameter(jumps, "jumps",
                                                                          self.name)))

    def output(self, t, p, xp):
        return xp.asarray(p.function(t), dtype=float)

    def jump_times(self, p):
        return self._jumps
