"""python-control both ways: its systems as blocks, and a diagram as its ``NonlinearIOSystem``.

* ``Diagram.add(sys)`` takes a python-control ``StateSpace``,
  ``TransferFunction`` or ``NonlinearIOSystem`` and adds the block
  :func:`~admittance.blocks.state_space.control_block` makes of it (its
  signal names as port names, its name as the block's name; discrete
  systems become sampled blocks with their ``dt``).
* :func:`as_iosystem` wraps a diagram as a ``control.NonlinearIOSystem``
  for python-control's own tools (``input_output_response``,
  ``interconnect``, ``find_operating_point``, ``linearize``).  Its inputs
  are input points of the diagram (a value added to a named signal, see
  :mod:`admittance.diagrams.casadi_export`), its outputs named signals, its
  states the diagram's continuous state, named as by :func:`linearize
  <admittance.diagrams.linearize>`.  It evaluates the diagram's CasADi
  function (:func:`~admittance.diagrams.to_casadi`), or the numeric engine
  if the diagram cannot be traced.  The discrete states of sampled blocks
  are held (python-control runs no sample updates).

Examples
--------
>>> import control as ct
>>> import numpy as np
>>> from admittance.blocks import Constant
>>> from admittance.diagrams import Diagram, as_iosystem
>>> d = Diagram("lag")
>>> _ = d.add(Constant(0.0, name="u"), ct.tf([1.0], [1.0, 1.0], inputs="e", outputs="v",
...                                          name="g"))
>>> d.connect("u.y", "g.e")
>>> sys = as_iosystem(d, "u.y", "g.v")
>>> sys.input_labels, sys.output_labels, sys.state_labels
(['u:y'], ['g:v'], ['g.x[0]'])
>>> T = np.linspace(0.0, 5.0, 501)
>>> out = ct.input_output_response(sys, T, np.ones_like(T), solve_ivp_kwargs={"rtol": 1e-11,
...                                                                    "atol": 1e-12})
>>> bool(abs(out.outputs[-1] - (1 - np.exp(-5.0))) < 1e-8)
True
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import control as ct
import numpy as np

from admittance.blocks.state_space import control_block

from .build import BuiltDiagram
from .casadi_export import (
    NumericPoint,
    built_of,
    control_label,
    resolve_signals,
    state_names,
    to_casadi,
)
from .compiled import BackendWarning, UntraceableBlockError
from .diagram import Diagram

__all__ = ["as_iosystem", "control_block"]


def as_iosystem(diagram: Diagram | BuiltDiagram, inputs: str | Sequence[str] = (),
                outputs: str | Sequence[str] | None = None, *,
                params: Mapping[str, Any] | None = None, symbolic: Sequence[str] = (),
                xd: Mapping[str, Any] | None = None, name: str | None = None
                ) -> ct.NonlinearIOSystem:
    """The diagram as a python-control ``NonlinearIOSystem``.

    Parameters
    ----------
    diagram
        A :class:`Diagram` or a :class:`BuiltDiagram`.
    inputs
        Input points ``"block.port"`` (the system's inputs are added to them).
    outputs
        Output signals (default: every output port).
    params
        Parameter overrides.
    symbolic
        Numeric parameters ``"block.param"`` that python-control's ``params``
        may change (``input_output_response(sys, ..., params={"k.k": 2.0})``);
        their defaults are the diagram's values.
    xd
        Discrete states held (default the initial ones).
    name
        The system's name (default the diagram's).

    Returns
    -------
    control.NonlinearIOSystem
        Inputs and outputs named ``block:port`` (python-control forbids
        ``"."`` there), states ``block.entry``; the diagram's initial state is
        :func:`~admittance.diagrams.initial_state`.

    Warns
    -----
    BackendWarning
        The diagram cannot be traced: the numeric engine evaluates it.
    """
    built = built_of(diagram)
    ins = resolve_signals(built, inputs, "input")
    outs = resolve_signals(built, outputs if outputs is not None
                           else built.slot_names[: built.n_outputs], "output")
    point = NumericPoint(built, ins, params=params, xd=xd)
    defaults = {}
    for key in symbolic:
        block, _, pname = key.rpartition(".")
        defaults[key] = np.array(point.engine.params[built.leaf(block).index][pname],
                                 dtype=float)
    try:
        f = to_casadi(built, [p.name for p in ins], [p.name for p in outs], params=params,
                      symbolic=symbolic, xd=xd)
    except UntraceableBlockError as exc:
        if symbolic:
            raise
        warnings.warn(f"{exc}; the python-control system evaluates the numeric engine",
                      BackendWarning, stacklevel=2)
        f = None
    fdx = f.factory("xdot", ["t", "x", "u", "p"], ["xdot"]) if f is not None else None
    fy = f.factory("y", ["t", "x", "u", "p"], ["y"]) if f is not None else None

    def p_vector(params: Mapping[str, Any] | None) -> np.ndarray:
        if not symbolic:
            return np.zeros(0)
        values = dict(defaults)
        values.update({k: v for k, v in (params or {}).items() if k in values})
        return np.concatenate([np.ravel(np.asarray(values[k], dtype=float))
                               for k in symbolic])

    def updfcn(t: float, x: np.ndarray, u: np.ndarray, params: Any = None) -> np.ndarray:
        if fdx is not None:
            return np.asarray(fdx(t, x, u, p_vector(params)), dtype=float).ravel()
        return point.evaluate(t, x, u, outs)[0]

    def outfcn(t: float, x: np.ndarray, u: np.ndarray, params: Any = None) -> np.ndarray:
        if fy is not None:
            return np.asarray(fy(t, x, u, p_vector(params)), dtype=float).ravel()
        return point.evaluate(t, x, u, outs)[1]

    xnames = state_names(built)
    return ct.nlsys(updfcn, outfcn,
                    inputs=[control_label(n) for p in ins for n in p.entries],
                    outputs=[control_label(n) for p in outs for n in p.entries],
                    states=xnames if xnames else 0, name=name or built.name,
                    params=dict(defaults))

