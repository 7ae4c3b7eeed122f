"""Logger: a sink whose inputs the simulator records."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .block import Sink

__all__ = ["Logger"]


class Logger(Sink):
    """Record signals under this block's name: ``result["<logger>.<input>"]``.

    Every output port is recorded anyway; a logger gives chosen signals a
    name of their own (a scope), and is the natural end of a signal that
    nothing else reads.  ``plot_signals(result, logger_name)`` draws them.

    Parameters
    ----------
    inputs
        ``{name: shape}`` for several inputs, or one shape for a single input ``u``.
    units
        Optional ``{name: unit}``.
    name
        Block name.

    Examples
    --------
    >>> from admittance.blocks import Logger
    >>> Logger({"q": 2, "tau": 2}, name="scope")
    <Logger 'scope': (q[2], tau[2]) -> ()>
    """

    def __init__(self, inputs: Mapping[str, Any] | Any = (), *,
                 units: Mapping[str, str] | None = None, name: str | None = None):
        super().__init__(name)
        if not isinstance(inputs, Mapping):
            inputs = {"u": inputs}
        units = dict(units or {})
        for key, shape in inputs.items():
            self.add_input(key, shape, unit=units.get(key), description="recorded signal")
