"""The integration loops behind :func:`~admittance.diagrams.simulate`.

``simulate`` validates its arguments, builds the engine (or the compiled
diagram) and the log, then hands over to one of the runners here:

* :func:`_run_rk4`: fixed-step RK4 on the numeric engine;
* :func:`_run_rk4_compiled`: RK4 in compiled CasADi segments between
  update times (:mod:`admittance.diagrams.compiled`);
* :func:`_run_cvodes`: CVODES segments of the compiled diagram;
* :func:`_run_adaptive`: scipy ``solve_ivp`` between update times.

Every runner cuts ``[t0, t1]`` at the discrete update times
(:class:`_Schedule`), runs the due updates in Python at each cut, and logs
into a :class:`_Log`.  The step semantics they share are documented in
:mod:`admittance.diagrams.simulator`.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from admittance.blocks.errors import SimulationError

from .engine import Engine
from .result import SimulationResult


def _event_times(engine: Engine, t0: float, t1: float) -> list[tuple[float, list[int]]]:
    pairs: list[tuple[float, int]] = []
    tol = 1e-9 * max(1.0, abs(t0), abs(t1))
    for k, leaf in enumerate(engine.discrete_leaves):
        smp = leaf.block.sampling
        if smp.period is not None:
            first = max(0, math.ceil((t0 - smp.offset) / smp.period - 1e-9))
            last = math.floor((t1 - smp.offset) / smp.period + 1e-9)
            for i in range(first, last + 1):
                pairs.append((smp.offset + i * smp.period, k))
        for te in smp.times:
            if t0 - tol <= te <= t1 + tol:
                pairs.append((te, k))
    pairs.sort()
    merged: list[tuple[float, list[int]]] = []
    for te, k in pairs:
        te = min(max(te, t0), t1)
        if merged and te - merged[-1][0] <= 1e-9 * max(1.0, abs(te)):
            if k not in merged[-1][1]:
                merged[-1][1].append(k)
        else:
            merged.append((te, [k]))
    return merged


class _Log:
    """Rows of signal references; stacked into arrays once, at the end."""

    def __init__(self, engine: Engine):
        self.engine = engine
        self.t: list[float] = []
        self.rows: list[list] = []
        self.x: list[np.ndarray] = []
        self.xd: list[list] = []
        self.events: dict[str, list[float]] = {}
        # compiled backend: blocks of rows (times, states, flat outputs, discrete states)
        self.chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray, list]] = []

    def add(self, t: float, x: np.ndarray) -> None:
        self.t.append(t)
        self.rows.append(self.engine.signals[: self.engine.n_out])
        self.x.append(x)
        self.xd.append(list(self.engine.xd))

    def add_chunk(self, t: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
        self.chunks.append((t, x, y, [v.copy() for v in self.engine.xd]))

    def _columns(self) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], list[list]]:
        """Times, states, one array per output slot, and discrete states of all rows."""
        eng = self.engine
        shapes = eng.built.slot_shapes[: eng.n_out]
        n = len(self.t)
        if not self.chunks:  # numeric backend: rows of references, stacked once here
            columns = list(zip(*self.rows)) if n else [()] * eng.n_out
            return (np.array(self.t), np.array(self.x).reshape(n, eng.nx),
                    [_stack(c, sh, n) for c, sh in zip(columns, shapes)], self.xd)
        # compiled backend: blocks of flat output rows (numeric rows, from a
        # diagnosis after the last block, are flattened and appended)
        ts = [c[0] for c in self.chunks]
        xs = [c[1] for c in self.chunks]
        ys = [c[2] for c in self.chunks]
        xds = [xd for c in self.chunks for xd in [c[3]] * len(c[0])]
        if n:
            ts.append(np.array(self.t))
            xs.append(np.array(self.x).reshape(n, eng.nx))
            ys.append(np.array([np.concatenate([np.ravel(v) for v in row]) for row in self.rows]))
            xds += self.xd
        Y = np.concatenate(ys)
        offsets = np.cumsum([0] + [int(np.prod(sh)) for sh in shapes])
        cols = [Y[:, offsets[j]:offsets[j + 1]].reshape(len(Y), *shapes[j])
                for j in range(eng.n_out)]
        return np.concatenate(ts), np.concatenate(xs), cols, xds

    def result(self, meta: dict) -> SimulationResult:
        eng = self.engine
        built = eng.built
        t, X, cols, xds = self._columns()
        n = len(t)
        signals: dict[str, np.ndarray] = {built.slot_names[j]: cols[j] for j in range(eng.n_out)}
        for alias, slot in built.aliases.items():
            if slot < eng.n_out:
                signals[alias] = signals[built.slot_names[slot]]
            else:
                const = built.constants[slot - eng.n_out]
                signals[alias] = np.broadcast_to(const, (n, *const.shape)).copy()
        states = {}
        for leaf in built.leaves:
            if leaf.name in eng.state_slices:
                states[leaf.name] = X[:, eng.state_slices[leaf.name]].reshape(
                    n, *leaf.block.state_shape)
        for k, leaf in enumerate(eng.discrete_leaves):
            states[leaf.name + ":discrete"] = _stack([r[k] for r in xds],
                                                     leaf.block.discrete_shape, n)
        events = {name: np.array(ts) for name, ts in self.events.items()}
        return SimulationResult(t, signals, states, events, meta)


def _stack(values: Any, shape: tuple[int, ...], n: int) -> np.ndarray:
    if n == 0:
        return np.zeros((0, *shape))
    return np.array(values, dtype=float).reshape(n, *shape)


class _Schedule:
    """The intervals between update times, and the updates due at a time."""

    def __init__(self, events: list[tuple[float, list[int]]], t0: float, t1: float):
        self.due = dict(events)
        bounds = sorted({t0, t1, *[t for t in self.due if t0 < t < t1]})
        self.intervals = list(itertools.pairwise(bounds))

    def update(self, engine: Engine, log: _Log, t: float, x: np.ndarray) -> np.ndarray:
        """Run the updates due at ``t`` (reading the outputs just before); the new ``x``."""
        due = self.due.get(t)
        if not due:
            return x
        engine.outputs(t, x)
        x = engine.update(t, x, due)
        for k in due:
            log.events.setdefault(engine.discrete_leaves[k].name, []).append(t)
        return x


def _run_rk4(engine: Engine, log: _Log, x: np.ndarray, t0: float, t1: float,
             events: list, *, dt: float, log_every: int, **_: Any) -> int:
    rhs = engine.rhs
    sched = _Schedule(events, t0, t1)
    step = 0
    nfev = 0
    t = t0
    for ta, tb in sched.intervals:
        x = sched.update(engine, log, ta, x)
        n = max(1, math.ceil((tb - ta) / dt - 1e-9))
        h = (tb - ta) / n
        for i in range(n):
            t = ta + i * h
            k1 = rhs(t, x)
            if i == 0 or step % log_every == 0:
                log.add(t, x)
            k2 = rhs(t + 0.5 * h, x + (0.5 * h) * k1)
            k3 = rhs(t + 0.5 * h, x + (0.5 * h) * k2)
            k4 = rhs(t + h, x + h * k3)
            x_new = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            nfev += 4
            step += 1
            if not np.isfinite(x_new).all():
                _diagnose_rk4(engine, log, t, x, h, x_new)
            x = x_new
    x = sched.update(engine, log, t1, x)
    engine.checked_outputs(t1, x, *_last(log))
    log.add(t1, x)
    return nfev + 1


def _run_rk4_compiled(engine: Engine, log: _Log, x: np.ndarray, t0: float, t1: float,
                      events: list, *, dt: float, log_every: int, compiled: Any,
                      **_: Any) -> int:
    """RK4 in compiled segments between update times; updates run in Python."""
    sched = _Schedule(events, t0, t1)
    step = 0
    nfev = 0
    for ta, tb in sched.intervals:
        x = sched.update(engine, log, ta, x)
        n = max(1, math.ceil((tb - ta) / dt - 1e-9))
        h = (tb - ta) / n
        times, states, ys, x_new = compiled.run_segment(x, ta, h, n)
        if not (np.isfinite(x_new).all() and np.isfinite(ys).all()):
            # rerun the segment numerically: its checks name the block and port
            _run_rk4(engine, log, x, ta, tb, [], dt=dt, log_every=log_every)
            raise SimulationError(f"the compiled backend produced a non-finite value between "
                                  f"t = {ta:.9g} and {tb:.9g} s that the numeric backend "
                                  "does not reproduce", time=ta)
        keep = ((step + np.arange(n)) % log_every == 0)
        keep[0] = True
        log.add_chunk(times[keep], states[keep], ys[keep])
        step += n
        nfev += 4 * n
        x = x_new
    x = sched.update(engine, log, t1, x)
    engine.checked_outputs(t1, x, *_last(log))
    log.add_chunk(np.array([t1]), x.reshape(1, -1), compiled.output_row(t1, x).reshape(1, -1))
    return nfev + 1


def _run_cvodes(engine: Engine, log: _Log, x: np.ndarray, t0: float, t1: float,
                events: list, *, rtol: float, atol: float, log_dt: float | None,
                compiled: Any, **_: Any) -> int:
    """CVODES (BDF with the exact Jacobian) between update times; updates in Python."""
    sched = _Schedule(events, t0, t1)
    step = log_dt if log_dt is not None else (t1 - t0) / 1000
    grid = t0 + step * np.arange(math.floor((t1 - t0) / step + 1e-9) + 1)
    for ta, tb in sched.intervals:
        x = sched.update(engine, log, ta, x)
        inside = grid[(grid > ta + 1e-12 * max(1.0, abs(ta)))
                      & (grid < tb - 1e-12 * max(1.0, abs(tb)))]
        t_eval = np.concatenate([[ta], inside, [tb]])
        try:
            states, ys, x_new = compiled.run_cvodes(x, ta, tb, t_eval, rtol, atol)
        except RuntimeError as exc:  # CVODES gave up (e.g. a non-finite derivative)
            engine.checked_rhs(ta, x)
            raise SimulationError(f"CVODES failed between t = {ta:.9g} and {tb:.9g} s: {exc}",
                                  time=ta) from exc
        if not (np.isfinite(states).all() and np.isfinite(ys).all()):
            engine.checked_rhs(ta, x)
            raise SimulationError(f"CVODES produced non-finite values between t = {ta:.9g} "
                                  f"and {tb:.9g} s", time=ta)
        log.add_chunk(t_eval[:-1], states[:-1], ys[:-1])
        x = x_new
    x = sched.update(engine, log, t1, x)
    engine.checked_outputs(t1, x, *_last(log))
    log.add_chunk(np.array([t1]), x.reshape(1, -1), compiled.output_row(t1, x).reshape(1, -1))
    return 0


def _last(log: _Log) -> tuple[list | None, float | None]:
    return (log.rows[-1], log.t[-1]) if log.rows else (None, None)


def _diagnose_rk4(engine: Engine, log: _Log, t: float, x: np.ndarray, h: float,
                  x_new: np.ndarray) -> None:
    # The row logged at the start of this step may already hold the first
    # non-finite output: drop it, so the partial result is finite throughout.
    if log.t and log.t[-1] == t and not all(np.all(np.isfinite(v)) for v in log.rows[-1]):
        for column in (log.t, log.rows, log.x, log.xd):
            column.pop()
    last, last_t = _last(log)
    k1 = engine.checked_rhs(t, x, last, last_t)
    k2 = engine.checked_rhs(t + 0.5 * h, x + 0.5 * h * k1, last, last_t)
    k3 = engine.checked_rhs(t + 0.5 * h, x + 0.5 * h * k2, last, last_t)
    engine.checked_rhs(t + h, x + h * k3, last, last_t)
    _raise_state(engine, t + h, x, x_new, t)


def _raise_state(engine: Engine, t: float, x_good: np.ndarray, x_bad: np.ndarray,
                 t_good: float) -> None:
    bad = [i for i in range(len(x_bad)) if not np.isfinite(x_bad[i])]
    names = ", ".join(engine.locate_state(i) for i in bad[:6])
    block = engine.locate_state(bad[0]).split("[")[0] if bad else None
    raise SimulationError(
        f"the state became non-finite at t = {t:.9g} s ({names}) although every output and "
        f"derivative was finite: the integration diverged (last finite state at "
        f"t = {t_good:.9g} s: {np.array2string(x_good, precision=6)}). Reduce the step "
        "size or use solver='adaptive' with a stiff method", time=t, block=block, port="state")


def _run_adaptive(engine: Engine, log: _Log, x: np.ndarray, t0: float, t1: float,
                  events: list, *, method: str, rtol: float, atol: float, max_step: float,
                  log_dt: float | None, **_: Any) -> int:
    sched = _Schedule(events, t0, t1)
    grid = None
    if log_dt is not None:
        n = math.floor((t1 - t0) / log_dt + 1e-9)
        grid = t0 + log_dt * np.arange(n + 1)
    nfev = 0
    for ta, tb in sched.intervals:
        x = sched.update(engine, log, ta, x)
        t_eval = None
        if grid is not None:
            inside = grid[(grid >= ta) & (grid < tb - 1e-12 * max(1.0, abs(tb)))]
            t_eval = np.concatenate([inside if len(inside) and inside[0] == ta
                                     else np.r_[ta, inside], [tb]])
        sol = solve_ivp(engine.rhs, (ta, tb), x, method=method, t_eval=t_eval, rtol=rtol,
                        atol=atol, max_step=max_step)
        nfev += sol.nfev
        ys = sol.y.T
        finite = np.isfinite(ys).all(axis=1)
        n_good = len(finite) if finite.all() else int(np.argmin(finite))
        for ti, yi in zip(sol.t[: min(n_good, len(sol.t) - 1)], ys[: n_good]):
            engine.outputs(ti, yi)
            log.add(float(ti), yi)
        if not sol.success or n_good < len(finite):
            t_bad = float(sol.t[-1]) if sol.t.size else ta
            last, last_t = _last(log)
            if log.x:
                engine.checked_rhs(last_t, log.x[-1], last, last_t)
            raise SimulationError(
                f"solve_ivp ({method}) failed between t = {ta:.9g} and {tb:.9g} s near "
                f"t = {t_bad:.9g} s: {sol.message}; every block's outputs and derivatives "
                f"were finite at the last logged time t = {last_t}. A stiff loop needs "
                "method='BDF' or 'Radau' or 'LSODA'; a diverging one needs other gains",
                time=t_bad, result=None)
        x = ys[-1]
    x = sched.update(engine, log, t1, x)
    engine.checked_outputs(t1, x, *_last(log))
    log.add(t1, x)
    return nfev
