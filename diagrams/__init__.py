"""Diagrams and the scheduler of :mod:`admittance`.

Compose blocks into a :class:`Diagram`, wire ports with
:meth:`Diagram.connect`, and run it with :func:`simulate`, which returns a
:class:`SimulationResult`.  The step semantics are in
:mod:`admittance.diagrams.simulator`.  :func:`linearize` gives a named
python-control ``StateSpace`` of a diagram, :func:`find_operating_point` its
equilibria, :func:`to_casadi` the diagram as a CasADi function and
:func:`as_iosystem` a python-control ``NonlinearIOSystem``; python-control
systems are added to a diagram as blocks.
"""

from .batch import simulate_batch
from .build import BuiltDiagram, build_diagram
from .casadi_export import initial_state, state_names, to_casadi
from .diagram import Diagram
from .drawing import draw_diagram, to_dot
from .engine import Engine
from .interop import as_iosystem
from .linearize import find_operating_point, linearize
from .plotting import plot_signals
from .result import ResultFileError, SimulationResult, load_result
from .simulator import simulate
from .solvers import CVODES, RK4, Adaptive, Compiled, Numeric

__all__ = [
    "CVODES",
    "RK4",
    "Adaptive",
    "BuiltDiagram",
    "Compiled",
    "Diagram",
    "Engine",
    "Numeric",
    "ResultFileError",
    "SimulationResult",
    "as_iosystem",
    "build_diagram",
    "draw_diagram",
    "find_operating_point",
    "initial_state",
    "linearize",
    "load_result",
    "plot_signals",
    "simulate",
    "simulate_batch",
    "state_names",
    "to_casadi",
    "to_dot",
]
