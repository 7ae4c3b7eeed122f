"""One exception family for the whole toolbox.

Every error carries the context a user needs to fix it: the block, the port,
and at run time the simulation time and the offending values.  All derive
from :class:`AdmittanceError`, so ``except AdmittanceError`` catches any of
them, and from the built-in exception a Python user would expect
(``ValueError`` for bad definitions, ``RuntimeError`` for run-time failures).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = [
    "AdmittanceError",
    "AlgebraicLoopError",
    "BlockDefinitionError",
    "BlockError",
    "NotStabilizingError",
    "SimulationError",
    "SimulationInterrupted",
    "StopSimulation",
    "WiringError",
    "as_block_error",
]


class AdmittanceError(Exception):
    """Base class of every error raised by :mod:`admittance`."""


class BlockDefinitionError(AdmittanceError, TypeError):
    """A block class defines a method its category forbids, or misses one it needs.

    Raised when the class statement runs, not when the simulation does.
    """


class BlockError(AdmittanceError, ValueError):
    """A block was declared or parametrised wrongly (bad shape, bad parameter, ...).

    Parameters
    ----------
    message
        What is wrong and how to fix it.
    block
        Name of the block, if known.
    port
        Name of the port, if the error concerns one.
    """

    def __init__(self, message: str, *, block: str | None = None, port: str | None = None):
        self.block = block
        self.port = port
        where = ""
        if block is not None:
            where = f"block '{block}'" + (f", port '{port}'" if port else "") + ": "
        super().__init__(where + message)


class WiringError(AdmittanceError, ValueError):
    """A connection or a diagram's wiring is invalid (unknown port, shape or unit
    mismatch, two drivers, an unconnected input, a duplicate name)."""


class AlgebraicLoopError(WiringError):
    """The diagram contains a loop of direct-feedthrough ports.

    Attributes
    ----------
    chain : list of str
        The ports around the loop, e.g. ``["a.y", "b.u", "b.y", "a.u"]``.
    """

    def __init__(self, message: str, chain: list[str]):
        self.chain = chain
        super().__init__(message)


class SimulationError(AdmittanceError, RuntimeError):
    """A simulation could not continue (non-finite value, failed solver step).

    Attributes
    ----------
    time : float
        Simulation time at which the problem was found.
    block, port : str or None
        Where it was found (``port`` may be a state name such as ``"state"``).
    result : SimulationResult or None
        The partial result up to the last good time, so nothing is lost.
    """

    def __init__(
        self,
        message: str,
        *,
        time: float,
        block: str | None = None,
        port: str | None = None,
        result: Any = None,
    ):
        self.time = time
        self.block = block
        self.port = port
        self.result = result
        super().__init__(message)


class SimulationInterrupted(KeyboardInterrupt):
    """A simulation stopped by Ctrl-C (``KeyboardInterrupt``), with what it had computed.

    It is a :class:`KeyboardInterrupt`, so code that lets Ctrl-C through
    (``except Exception``) still does; catch it to keep the partial result.

    Attributes
    ----------
    time : float
        The last simulation time logged.
    result : SimulationResult
        The result up to that time (``result.meta["status"] == "interrupted"``).
    """

    def __init__(self, message: str, *, time: float, result: Any = None):
        self.time = time
        self.result = result
        super().__init__(message)


class StopSimulation(Exception):
    """Raised by a block's ``on_crossing`` to end the run at the located crossing.

    The simulation returns normally with ``result.meta["status"] ==
    "stopped"`` and ``result.meta["stopped_by"]`` naming the block.
    """


class NotStabilizingError(AdmittanceError, ValueError):
    """A policy ``u = -K x`` does not stabilize ``x' = A x + B u``: its cost is infinite."""


@contextmanager
def as_block_error(block: str | None) -> Iterator[None]:
    """Re-raise a :class:`ValueError` of a shared check as a :class:`BlockError` naming ``block``.

    Examples
    --------
    >>> from admittance.blocks.validation import policy_gain
    >>> try:
    ...     with as_block_error("admittance"):
    ...         policy_gain([[1.0, 2.0, 3.0]])
    ... except BlockError as exc:
    ...     exc.block
    'admittance'
    """
    try:
        yield
    except BlockError:
        raise
    except ValueError as exc:
        raise BlockError(str(exc), block=block) from None
