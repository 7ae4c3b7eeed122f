"""Diagrams and the scheduler of :mod:`admittance`.

Compose blocks into a :class:`Diagram`, wire ports with
:meth:`Diagram.connect`, and run it with :func:`simulate`, which returns a
:class:`SimulationResult`.  The step semantics are in
:mod:`admittance.diagrams.simulator`.
"""

from .batch import simulate_batch
from .build import BuiltDiagram, build_diagram
from .diagram import Diagram
from .drawing import draw_diagram, to_dot
from .engine import Engine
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
    "build_diagram",
    "draw_diagram",
    "load_result",
    "plot_signals",
    "simulate",
    "simulate_batch",
    "to_dot",
]
