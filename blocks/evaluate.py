"""Evaluate one block alone, with fixed inputs: the unit-test helper for block authors."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .block import Block, Parameters
from .errors import BlockError

__all__ = ["BlockEvaluation", "call_output", "evaluate_block"]


@dataclass
class BlockEvaluation:
    """What :func:`evaluate_block` computed.

    Attributes
    ----------
    outputs : dict
        ``port name -> value`` (arrays of the declared shapes).
    derivative : numpy.ndarray or None
        The continuous state's derivative (continuous and hybrid blocks).
    update : numpy.ndarray or tuple or None
        The new discrete state (discrete blocks) or ``(x, xd)`` (hybrid blocks).
    """

    outputs: dict[str, np.ndarray]
    derivative: np.ndarray | None = None
    update: Any = None

    def __getitem__(self, port: str) -> np.ndarray:
        return self.outputs[port]


def block_parameters(block: Block, overrides: Mapping[str, Any] | None = None) -> Parameters:
    """The :class:`Parameters` a block's methods receive, with ``overrides`` applied."""
    values = dict(block.params)
    for key, value in (overrides or {}).items():
        if key not in values:
            raise BlockError(
                f"has no parameter '{key}' (its parameters: {', '.join(values) or 'none'})",
                block=block.name,
            )
        values[key] = block.check_parameter(key, value)
    return Parameters(values)


def call_output(block: Block, t: float, x: Any, xd: Any, u: tuple, p: Parameters, xp: Any) -> Any:
    """Call ``block.output`` with the arguments of its category (raw return value)."""
    cat = block.category
    if cat == "source":
        return block.output(t, p, xp)
    if cat == "function":
        return block.output(t, u, p, xp)
    if cat == "continuous":
        return block.output(t, x, u, p, xp)
    if cat == "discrete":
        return block.output(t, xd, u, p, xp)
    if cat == "hybrid":
        return block.output(t, x, xd, u, p, xp)
    return ()


def output_tuple(block: Block, value: Any) -> tuple:
    """Normalise an ``output`` return value to a tuple with one entry per output port."""
    n = len(block.outputs)
    if n == 1:
        return (value,)
    if not isinstance(value, (tuple, list)) or len(value) != n:
        got = f"a {type(value).__name__}"
        if isinstance(value, (tuple, list)):
            got += f" of length {len(value)}"
        raise BlockError(
            f"output() must return a tuple of {n} values (ports "
            f"{', '.join(block.outputs)}), got {got}",
            block=block.name,
        )
    return tuple(value)


def evaluate_block(
    block: Block,
    t: float = 0.0,
    inputs: Mapping[str, Any] | None = None,
    state: Any = None,
    discrete_state: Any = None,
    params: Mapping[str, Any] | None = None,
    xp: Any = np,
) -> BlockEvaluation:
    """Evaluate a block's methods once, outside any diagram.

    Parameters
    ----------
    block
        The block.
    t
        Time.
    inputs
        ``port name -> value``; unconnected ports with a declared default may be omitted.
    state, discrete_state
        Continuous / discrete state; default: the block's initial values.
    params
        Parameter overrides.
    xp
        Array namespace.

    Returns
    -------
    BlockEvaluation
        Outputs by port name (shape-checked), and the derivative / update.

    Examples
    --------
    >>> from admittance.blocks import Gain, evaluate_block
    >>> evaluate_block(Gain(3.0), inputs={"u": 2.0})["y"]
    array(6.)
    """
    inputs = dict(inputs or {})
    u = []
    for port in block.inputs.values():
        if port.name in inputs:
            value = np.asarray(inputs.pop(port.name), dtype=float)
        elif port.default is not None:
            value = port.default
        else:
            raise BlockError("input not given and it has no default", block=block.name,
                             port=port.name)
        if value.shape != port.shape:
            raise BlockError(f"input has shape {value.shape}, the port expects {port.shape}",
                             block=block.name, port=port.name)
        u.append(value)
    if inputs:
        raise BlockError(f"has no input ports {sorted(inputs)} (its inputs: "
                         f"{', '.join(block.inputs) or 'none'})", block=block.name)
    u = tuple(u)
    p = block_parameters(block, params)
    x = block.initial_state if state is None else np.asarray(state, dtype=float)
    xd = block.initial_discrete if discrete_state is None else np.asarray(discrete_state,
                                                                         dtype=float)
    outputs = {}
    if len(block.outputs):
        values = output_tuple(block, call_output(block, t, x, xd, u, p, xp))
        for port, value in zip(block.outputs.values(), values):
            value = np.asarray(value, dtype=float)
            if value.shape != port.shape:
                raise BlockError(f"output() returned shape {value.shape}, the port declares "
                                 f"{port.shape}", block=block.name, port=port.name)
            outputs[port.name] = value
    result = BlockEvaluation(outputs)
    cat = block.category
    if cat == "continuous":
        result.derivative = np.asarray(block.derivative(t, x, u, p, xp), dtype=float)
    elif cat == "hybrid":
        result.derivative = np.asarray(block.derivative(t, x, xd, u, p, xp), dtype=float)
        result.update = block.update(t, x, xd, u, p, xp)
    elif cat == "discrete":
        result.update = np.asarray(block.update(t, xd, u, p, xp), dtype=float)
    return result
