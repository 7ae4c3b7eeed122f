"""The scheduler: run a diagram through time.

Step semantics
--------------
Let ``T = {t_1 < t_2 < ...}`` be the union of every sampled block's update
times in ``[t_start, t_final]`` (``offset + k * period``, and explicit event
times; times closer than ``1e-9 * max(1, |t|)`` are merged).  With ``x`` the
continuous state of all blocks and ``xd`` the discrete states::

    t = t_start; x = x0; xd = xd0
    loop:
        if t in T:                          # discrete update / scheduled event
            y = outputs(t, x, xd)           # every block sees the values just before
            for every block b due at t:     # all read the same y ...
                new[b] = b.update(t, ..., y)
            commit all new[b] at once       # ... and are committed together
                                            # (a Hybrid block may reset its x too)
        log(t, outputs(t, x, xd))           # the log shows values just after
        if t == t_final: stop
        t_next = min(next time in T, t_final)
        integrate x from t to t_next with xd held constant (zero-order hold)
        t = t_next

``outputs`` evaluates the output groups in the order found when the diagram
was built (every direct-feedthrough input before the output that needs it);
``dx/dt`` is then each continuous block's ``derivative`` at those values.
Between two times of ``T`` the continuous solver sees a smooth right-hand
side: a discrete output changes only at its update times, exactly.

Solvers
-------
``"rk4"``
    classical fixed-step Runge-Kutta.  Each interval between update times is
    cut into ``ceil(length / dt)`` equal steps, so steps land exactly on the
    update times; with ``dt`` dividing the sample periods every step is ``dt``.
    The log has a row at every ``log_every``-th step, at every update time
    and at ``t_final``.
``"adaptive"``
    :func:`scipy.integrate.solve_ivp` (``method`` RK45 by default; ``DOP853``,
    ``Radau``, ``BDF``, ``LSODA`` for stiff loops), restarted at every update
    time, with ``rtol``, ``atol`` and ``max_step``.  The log has a row at
    every multiple of ``log_dt`` (or at the solver's own steps when
    ``log_dt`` is None), at every update time and at ``t_final``.

Non-finite values
-----------------
After each step (RK4) or each solver segment (adaptive) the state is
checked; if any entry is NaN or Inf, the step is re-run with every block's
outputs and derivatives checked, which finds the first block and port that
produced it.  The :class:`~admittance.blocks.errors.SimulationError` names
them, the time and the last finite values, and carries the partial result
up to the last good time (``err.result``).
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Mapping
from typing import Any

from admittance.blocks import __version__
from admittance.blocks.errors import BlockError, SimulationError

from .build import BuiltDiagram
from .diagram import Diagram
from .engine import Engine
from .result import SimulationResult
from .runners import (
    _event_times,
    _Log,
    _run_adaptive,
    _run_cvodes,
    _run_rk4,
    _run_rk4_compiled,
)

__all__ = ["simulate"]


def simulate(
    diagram: Diagram | BuiltDiagram,
    t_final: float,
    *,
    t_start: float = 0.0,
    solver: str = "rk4",
    dt: float = 1e-3,
    log_every: int = 1,
    method: str = "RK45",
    rtol: float = 1e-6,
    atol: float = 1e-8,
    max_step: float = math.inf,
    log_dt: float | None = None,
    params: Mapping[str, Any] | None = None,
    initial_state: Mapping[str, Any] | None = None,
    initial_discrete: Mapping[str, Any] | None = None,
    backend: str = "numeric",
    jit: bool = False,
    graph: str = "SX",
) -> SimulationResult:
    """Simulate a diagram from ``t_start`` to ``t_final``.

    The step semantics, solvers and error handling are described in the
    module documentation (:mod:`admittance.diagrams.simulator`).

    Parameters
    ----------
    diagram
        A :class:`Diagram` (built here) or a :class:`BuiltDiagram`.
    t_final, t_start
        Time span (s).
    solver
        ``"rk4"`` (fixed step ``dt``, the default for control loops) or
        ``"adaptive"`` (scipy ``solve_ivp`` with ``method``, ``rtol``,
        ``atol``, ``max_step``).
    dt, log_every
        RK4 step, and log every ``log_every``-th step.
    log_dt
        Adaptive solver: log on this grid (default: at the solver's steps).
    params
        Parameter overrides, ``{"block.param": value}``.
    initial_state, initial_discrete
        ``{block name: value}`` overrides of the blocks' initial states.
    backend
        ``"numeric"`` (blocks called with numpy) or ``"compiled"``: the whole
        continuous part traced into one CasADi function and integrated in
        compiled segments between discrete updates (RK4 only; see
        :mod:`admittance.diagrams.compiled`).  A diagram with a block that
        cannot be traced warns and runs numerically.
    jit
        With the compiled backend, compile the RK4 step and its loops to C
        with the system compiler; the library is cached on disk (see
        :mod:`admittance.diagrams.codegen`), so only the first run on a
        machine pays the compile time.  ``meta["compile_time"]`` is the time
        spent tracing and compiling (or loading) in this call,
        ``meta["library_cached"]`` says whether the library came from the
        cache.  Without a C compiler it warns and runs in CasADi's virtual
        machine.
    graph
        With the compiled backend, trace into CasADi's scalar graph ``"SX"``
        (the default; best for the reference loop and Fig. 2, and the only
        one that drops unread discrete states and merges common
        subexpressions) or its matrix graph ``"MX"`` (matrix operations kept
        whole: faster in the virtual machine for large RBF networks, 1.6x
        the numeric backend at 1024 centres; see :doc:`/performance`).  Blocks written with
        numpy functions on object arrays may trace only into ``"SX"``.

    Returns
    -------
    SimulationResult

    Raises
    ------
    WiringError, AlgebraicLoopError
        When the diagram does not build.
    SimulationError
        On a non-finite value or a failed solver step (``err.result`` holds
        the partial result).

    Examples
    --------
    >>> from admittance.blocks import Constant, Integrator
    >>> from admittance.diagrams import Diagram, simulate
    >>> d = Diagram("ramp")
    >>> c, i = d.add(Constant(2.0, name="c"), Integrator(name="i"))
    >>> d.connect(c.outputs.y, i.inputs.u)
    >>> float(simulate(d, 1.5, dt=0.25)["i.y"][-1])
    3.0
    """
    built = diagram if isinstance(diagram, BuiltDiagram) else diagram.build()
    if not (math.isfinite(t_start) and math.isfinite(t_final) and t_final > t_start):
        raise ValueError(f"need finite t_final > t_start, got t_start={t_start}, "
                         f"t_final={t_final}")
    if solver not in ("rk4", "adaptive", "cvodes"):
        raise ValueError(f"solver must be 'rk4', 'adaptive' or 'cvodes', got {solver!r}")
    if solver == "cvodes" and backend != "compiled":
        raise ValueError("solver='cvodes' integrates the traced diagram: use backend='compiled'")
    if solver == "rk4" and not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be positive and finite, got {dt!r}")
    if int(log_every) < 1:
        raise ValueError(f"log_every must be a positive integer, got {log_every!r}")
    if log_dt is not None and not (math.isfinite(log_dt) and log_dt > 0):
        raise ValueError(f"log_dt must be positive and finite, got {log_dt!r}")
    if backend not in ("numeric", "compiled"):
        raise ValueError(f"backend must be 'numeric' or 'compiled', got {backend!r}")
    if graph not in ("SX", "MX"):
        raise ValueError(f"graph must be 'SX' or 'MX', got {graph!r}")
    if backend == "compiled" and solver == "adaptive":
        raise ValueError("the compiled backend integrates with solver='rk4' or 'cvodes'")

    compiled = None
    if backend == "compiled":
        from .backend import compile_or_warn

        compile_start = _time.perf_counter()
        compiled = compile_or_warn(built, params, jit, graph, t_start=t_start,
                                   initial_state=initial_state,
                                   initial_discrete=initial_discrete)
        compile_time = _time.perf_counter() - compile_start
    if compiled is not None:
        engine = compiled.engine  # its discrete states already set and checked
    else:
        engine = Engine(built, params)
        engine.set_discrete(initial_discrete)
    x = engine.initial_state(initial_state)
    if solver == "cvodes" and engine.nx == 0:
        raise ValueError(f"diagram '{built.name}' has no continuous state: there is nothing "
                         "for CVODES to integrate; use solver='rk4'")
    events = _event_times(engine, t_start, t_final)
    log = _Log(engine)
    meta: dict[str, Any] = {
        "diagram": built.name, "solver": solver, "t_start": t_start, "t_final": t_final,
        "version": __version__, "blocks": [leaf.name for leaf in built.leaves],
        "n_states": engine.nx,
    }
    meta["backend"] = "compiled" if compiled is not None else "numeric"
    if backend == "compiled":
        # what ran: a failed compile falls back to CasADi's virtual machine
        meta.update(jit=getattr(compiled, "compile_info", None) is not None, graph=graph,
                    compile_time=compile_time)
        info = getattr(compiled, "compile_info", None)
        if info is not None:  # the C library: its path and whether the disk cache had it
            meta.update(library=str(info.library), library_cached=info.cached,
                        library_seconds=info.seconds)
    if solver == "rk4":
        meta.update(dt=dt, log_every=int(log_every))
    elif solver == "cvodes":
        meta.update(rtol=rtol, atol=atol, log_dt=log_dt)
    else:
        meta.update(method=method, rtol=rtol, atol=atol, max_step=max_step, log_dt=log_dt)

    start = _time.perf_counter()
    # First evaluation fully checked: shapes, counts and finiteness of every value.
    engine.checked_rhs(t_start, x)
    run = _run_rk4 if solver == "rk4" else _run_adaptive
    if compiled is not None:
        run = _run_rk4_compiled if solver == "rk4" else _run_cvodes
    elif solver == "cvodes":  # could not trace: scipy's BDF is the numeric stiff solver
        run, method = _run_adaptive, "BDF"
    try:
        nfev = run(engine, log, x, t_start, t_final, events, dt=dt, log_every=int(log_every),
                   method=method, rtol=rtol, atol=atol, max_step=max_step, log_dt=log_dt,
                   compiled=compiled)
    except (SimulationError, BlockError) as err:
        meta.update(status="failed", error=str(err), wall_time=_time.perf_counter() - start)
        partial = log.result(meta)
        if isinstance(err, SimulationError):
            err.result = partial
            raise
        raise SimulationError(str(err), time=log.t[-1] if log.t else t_start,
                              block=err.block, port=err.port, result=partial) from err
    meta.update(status="ok", n_evaluations=nfev, wall_time=_time.perf_counter() - start)
    return log.result(meta)

