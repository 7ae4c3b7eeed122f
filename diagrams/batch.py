"""Batch simulation: B copies of one diagram that differ in parameters or initial states.

With the compiled backend and a diagram without discrete states, the copies
run in one CasADi call per step chunk: the RK4 segment is ``map``-ped over
the copies, with the varying parameters as symbolic inputs.  Otherwise each
copy is simulated in turn (the numeric or compiled backend, as asked); the
results are the same either way.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from admittance.blocks import __version__
from admittance.blocks.errors import SimulationError

from .backend import traced
from .build import BuiltDiagram
from .diagram import Diagram
from .result import SimulationResult
from .runners import RunLog
from .simulator import simulate

__all__ = ["simulate_batch"]


def simulate_batch(
    diagram: Diagram | BuiltDiagram,
    t_final: float,
    *,
    params: Sequence[Mapping[str, Any]] | None = None,
    initial_states: Sequence[Mapping[str, Any]] | None = None,
    dt: float = 1e-3,
    log_every: int = 1,
    backend: str = "compiled",
    jit: bool = False,
) -> list[SimulationResult]:
    """Simulate copies of a diagram with RK4; one result per copy.

    Parameters
    ----------
    diagram
        The diagram.
    t_final
        End time (all copies start at 0).
    params
        One mapping of parameter overrides per copy (``{"env.stiffness": 2.0}``);
        every copy must override the same keys.
    initial_states
        One mapping ``{block: initial state}`` per copy.
    dt, log_every
        RK4 step and logging as in :func:`simulate`.
    backend
        ``"compiled"`` (one vectorized call when the diagram has no discrete
        state) or ``"numeric"`` (copies one after the other).
    jit
        Compiled backend: run the step loops compiled to C (see
        :func:`simulate`).  In the vectorized call the overridden parameters
        are inputs of the C code, not constants, so one library serves every
        batch of the same diagram and keys, whatever the values.  A diagram
        with discrete states runs copy by copy through :func:`simulate`,
        which also keeps numeric overrides symbolic: one library again.

    Examples
    --------
    >>> from admittance.blocks import Gain, Integrator
    >>> from admittance.diagrams import Diagram, simulate_batch
    >>> d = Diagram("decay")
    >>> _ = d.add(Integrator(initial=1.0, name="x"), Gain(-1.0, name="k"))
    >>> d.connect("x.y", "k.u"); d.connect("k.y", "x.u")
    >>> runs = simulate_batch(d, 1.0, params=[{"k.k": -1.0}, {"k.k": -2.0}])
    >>> [round(float(r["x.y"][-1]), 6) for r in runs]
    [0.367879, 0.135335]
    """
    built = diagram if isinstance(diagram, BuiltDiagram) else diagram.build()
    n_copies = max(len(params or ()), len(initial_states or ()))
    if n_copies == 0:
        raise ValueError("give params and/or initial_states: one entry per copy")
    params = list(params) if params else [{}] * n_copies
    initial_states = list(initial_states) if initial_states else [{}] * n_copies
    if len(params) != n_copies or len(initial_states) != n_copies:
        raise ValueError(f"params has {len(params)} entries and initial_states "
                         f"{len(initial_states)}: give one of each per copy")
    keys = tuple(params[0])
    if any(tuple(p) != keys for p in params):
        raise ValueError("every copy must override the same parameters (in the same order), "
                         f"the first overrides {list(keys)}")
    if backend not in ("compiled", "numeric"):
        raise ValueError(f"backend must be 'compiled' or 'numeric', got {backend!r}")
    has_discrete = any(leaf.block.category in ("discrete", "hybrid") for leaf in built.leaves)
    if backend == "numeric" or has_discrete:
        return [simulate(built, t_final, dt=dt, log_every=log_every, params=p,
                         initial_state=x0, backend=backend, jit=jit and backend == "compiled")
                for p, x0 in zip(params, initial_states)]
    return _vectorized(built, t_final, keys, params, initial_states, dt, int(log_every), jit)


def _vectorized(built: BuiltDiagram, t_final: float, keys: tuple[str, ...], params: list,
                initial_states: list, dt: float, log_every: int, jit: bool
                ) -> list[SimulationResult]:
    start = _time.perf_counter()
    cd = traced(built, jit, "SX", keys).bound()  # this run's buffers; functions shared
    compile_time = _time.perf_counter() - start
    B = len(params)
    P, X0 = [], []
    for p, x0 in zip(params, initial_states):
        eng = cd.engine
        values = []
        for key in keys:  # each copy's values, validated by its block
            block, _, name = key.rpartition(".")
            leaf = built.leaf(block)
            values.append(np.ravel(leaf.block.check_parameter(name, p[key])))
        P.append(np.concatenate(values) if values else np.zeros(0))
        X0.append(eng.initial_state(x0))
    P = np.array(P).T.reshape(len(cd.p_value), B)
    x = np.array(X0).T.reshape(cd.engine.nx, B)
    n = max(1, math.ceil(t_final / dt - 1e-9))
    h = t_final / n
    times = h * np.arange(n)
    xs_parts, ys_parts = [], []
    done = 0
    nx = cd.engine.nx
    P_flat = P.ravel(order="F")
    for size in cd.CHUNKS:
        if n - done < size:
            continue
        fn = cd.batch_segment(size, B)
        while n - done >= size:
            t_chunk = np.tile(times[done:done + size], B)
            xs, ys = fn(x.ravel(order="F"), t_chunk, h, np.zeros(0), P_flat)
            # column-major (rows, size * B) buffers: copy b's steps are columns b*size...
            xs = xs.reshape(B, size, nx).transpose(2, 0, 1).copy()
            xs_parts.append(xs)
            ys_parts.append(ys.reshape(B, size, -1).transpose(2, 0, 1).copy())
            x = xs[:, :, -1]
            done += size
    XS = np.concatenate(xs_parts, axis=2)  # (nx, B, n): state after each step
    YS = np.concatenate(ys_parts, axis=2)  # (ny, B, n): outputs at each step's start
    wall = _time.perf_counter() - start
    results = []
    for b in range(B):
        states = np.concatenate([X0[b].reshape(-1, 1), XS[:, b, :-1]], axis=1).T
        x_end = XS[:, b, -1]
        if not (np.isfinite(x_end).all() and np.isfinite(YS[:, b]).all()):
            raise SimulationError(f"copy {b} of the batch produced a non-finite value; run it "
                                  "alone with simulate() to find the block and port",
                                  time=float(times[-1]))
        log = RunLog(cd.engine)
        keep = np.arange(n) % log_every == 0
        log.add_chunk(times[keep], states[keep], YS[:, b, :].T[keep])
        log.add_chunk(np.array([t_final]), x_end.reshape(1, -1),
                      cd.output_row(t_final, x_end, P[:, b]).reshape(1, -1))
        meta = {"diagram": built.name, "solver": "rk4", "backend": "compiled-batch",
                "dt": h, "log_every": log_every, "t_start": 0.0, "t_final": t_final,
                "version": __version__, "batch_size": B, "copy": b,
                "params": {k: params[b][k] for k in keys}, "compile_time": compile_time,
                "wall_time": wall, "status": "ok", "n_states": cd.engine.nx,
                "blocks": [leaf.name for leaf in built.leaves], "n_evaluations": 4 * n + 1,
                "jit": cd.compile_info is not None}
        if cd.compile_info is not None:
            meta.update(library=str(cd.compile_info.library),
                        library_cached=cd.compile_info.cached)
        results.append(log.result(meta))
    return results
