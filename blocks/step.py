"""Step source."""

from __future__ import annotations

from typing import Any

from .block import Source
from .validation import broadcast_parameters, real_array

__all__ = ["Step"]


class Step(Source):
    """A step: ``y = before`` for ``t < time``, ``after`` from ``time`` on.

    Parameters
    ----------
    time
        Step time (s).
    after, before
        Values after and before the step (broadcast to a common shape).
    unit, name
        Output unit and block name.

    Notes
    -----
    The step time is declared as a jump (:meth:`~admittance.blocks.block.Block.jump_times`):
    every solver ends a step exactly at ``time`` and sees ``before`` up to it,
    so a fixed-step RK4 keeps its fourth order across the step.

    Examples
    --------
    >>> from admittance.blocks import Step, evaluate_block
    >>> float(evaluate_block(Step(1.0, after=2.0), t=0.5)["y"])
    0.0
    >>> float(evaluate_block(Step(1.0, after=2.0), t=1.0)["y"])
    2.0
    """

    def __init__(self, time: float = 0.0, after: Any = 1.0, before: Any = 0.0, *,
                 unit: str | None = None, name: str | None = None):
        super().__init__(name)
        after, before = broadcast_parameters({"after": real_array(after, "after", self.name),
                                              "before": real_array(before, "before",
                                                                   self.name)}, self.name)
        self.add_output("y", after.shape, unit=unit, description="step signal")
        self.add_parameter("time", float(time))
        self.add_parameter("after", after.copy())
        self.add_parameter("before", before.copy())

    def output(self, t, p, xp):
        return xp.where(t >= p.time, p.after, p.before)

    def jump_times(self, p):
        return (p.time,)
