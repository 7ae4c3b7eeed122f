"""The integration loops behind :func:`~admittance.diagrams.simulate`.

``simulate`` validates its arguments, builds the engine (or the compiled
diagram) and the log, then hands over to one of the runners here:

* :func:`run_rk4`: fixed-step RK4 on the numeric engine;
* :func:`run_rk4_compiled`: RK4 in compiled CasADi segments between
  update times (:mod:`admittance.diagrams.compiled`);
* :func:`run_cvodes`: CVODES segments of the compiled diagram;
* :func:`run_adaptive`: scipy ``solve_ivp`` between update times.

Every runner cuts ``[t0, t1]`` at the discrete update times
(:class:`_Schedule`), runs the due updates in Python at each cut, and logs
into a :class:`RunLog`.  The step semantics they share are documented in
:mod:`admittance.diagrams.simulator`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.integrate

from admittance.blocks.errors import SimulationError
from admittance.blocks.errors import StopSimulation as StopSimulationSignal

from .engine import Engine
from .result import SimulationResult, port_units

__all__ = ["ADAPTIVE_METHODS", "CROSSING_TOLERANCE", "RunLog", "RunStopped", "rk4_step",
           "run_adaptive", "run_cvodes", "run_rk4", "run_rk4_compiled",
           "run_rk4_compiled_events", "run_rk4_events",
           "update_times"]


def rk4_step(f: Any, t: Any, x: Any, h: Any, k1: Any = None, t_end: Any = None) -> Any:
    """One classical Runge-Kutta step of ``x' = f(t, x)`` from ``(t, x)``.

    The one RK4 of the toolbox: the numeric runner calls it with the engine's
    right-hand side, the diagnosis with the checked one, and the compiled
    backend with CasADi symbols (it is written with ``+ - *`` only).  ``k1``,
    when given, is ``f(t, x)`` already evaluated (the runner logs the outputs
    it leaves behind before the other stages overwrite them).  ``t_end``,
    when given, is the time of the last stage instead of ``t + h``: a step
    that ends where a source jumps evaluates it just before the jump.

    Examples
    --------
    >>> round(float(rk4_step(lambda t, x: -x, 0.0, 1.0, 0.1)), 10)  # exp(-0.1) to h^5
    0.9048375
    """
    if k1 is None:
        k1 = f(t, x)
    k2 = f(t + 0.5 * h, x + (0.5 * h) * k1)
    k3 = f(t + 0.5 * h, x + (0.5 * h) * k2)
    k4 = f(t + h if t_end is None else t_end, x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def update_times(engine: Engine, t0: float, t1: float) -> list[tuple[float, list[int]]]:
    """The discrete update times in ``[t0, t1]``, each with the indices (into
    ``engine.discrete_leaves``) of the blocks due then; times closer than
    ``1e-9 * max(1, |t|)`` are merged."""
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


class RunLog:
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
        # compiled backend: one array for the whole run's logged states (reserve), of
        # which the chunks' states are consecutive rows, so the result is a view of it
        self._arena: np.ndarray | None = None
        self._arena_used = 0
        self._arena_pending: np.ndarray | None = None
        # called with the time reached as the run goes on (diagrams.progress.Reporter)
        self.progress: Callable[[float], None] | None = None

    def add(self, t: float, x: np.ndarray) -> None:
        self.t.append(t)
        self.rows.append(self.engine.signals[: self.engine.n_out])
        self.x.append(x)
        self.xd.append(list(self.engine.xd))

    def drop_from(self, t: float) -> None:
        """Forget the numeric rows at times ``>= t`` (the partial result stays finite)."""
        k = len(self.t)
        while k and self.t[k - 1] >= t:
            k -= 1
        for column in (self.t, self.rows, self.x, self.xd):
            del column[k:]

    def trim(self) -> None:
        """Make the row lists equally long (an interrupt may stop :meth:`add` midway)."""
        n = min(len(self.t), len(self.rows), len(self.x), len(self.xd))
        for column in (self.t, self.rows, self.x, self.xd):
            del column[n:]

    def rows_to_chunk(self) -> None:
        """Move the numeric rows into a chunk (the compiled backend logs in chunks, which
        must stay in time order when a step in between ran numerically)."""
        n = len(self.t)
        if not n:
            return
        ys = np.array([np.concatenate([np.ravel(v) for v in row]) for row in self.rows])
        xs = np.array(self.x).reshape(n, self.engine.nx)
        self._arena = None  # these rows are not in it: the chunks are stacked at the end
        for i in range(n):  # each row with its own discrete state
            self.chunks.append((np.array(self.t[i:i + 1]), xs[i:i + 1], ys[i:i + 1],
                                [np.array(v, copy=True) for v in self.xd[i]]))
        self.t, self.rows, self.x, self.xd = [], [], [], []

    def reserve(self, rows: int) -> None:
        """Room for ``rows`` logged states (an upper bound) in one array.

        The compiled runner writes each chunk's states straight into it
        (:meth:`state_rows`), and :meth:`result` takes the rows used as they
        are: otherwise the chunks' states are written once by the run and
        once more when they are stacked, 22 MB per simulated second twice on
        the 7-joint Fig. 2 loop (6,972 states, 400 rows), where touching the
        fresh memory is most of the cost.  Unused rows are never touched.
        """
        self._arena = np.empty((max(0, int(rows)), self.engine.nx))
        self._arena_used = 0

    def state_rows(self, k: int) -> np.ndarray:
        """Where to write the next chunk's ``k`` states: the reserved rows, or a new array
        when none were reserved or they ran out."""
        a, u = self._arena, self._arena_used
        if a is None or u + k > len(a):
            self._arena_pending = None
            return np.empty((k, self.engine.nx))
        self._arena_pending = view = a[u:u + k]
        return view

    def add_chunk(self, t: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
        a, u, k = self._arena, self._arena_used, len(x)
        if a is not None:
            if x is self._arena_pending:  # written in place by the run
                self._arena_used = u + k
            elif u + k <= len(a):  # a chunk made elsewhere (the last row): copied in
                a[u:u + k] = x
                x = a[u:u + k]
                self._arena_used = u + k
            else:  # out of room: the chunks are stacked at the end instead
                self._arena = None
        self._arena_pending = None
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
        # every chunk's states are consecutive rows of the reserved array: no stacking
        X = self._arena[: self._arena_used] if self._arena is not None and not n else \
            np.concatenate(xs)
        return np.concatenate(ts), X, cols, xds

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
        # the ports' declared units, for the signals this run logged
        units = {k: u for k, u in port_units(built).items() if k in signals}
        return SimulationResult(t, signals, states, events, meta, units=units)


def _stack(values: Any, shape: tuple[int, ...], n: int) -> np.ndarray:
    if n == 0:
        return np.zeros((0, *shape))
    return np.array(values, dtype=float).reshape(n, *shape)


class _Watch:
    """Every step's outputs, checked for non-finite values a block of rows at a time.

    The integration loop only keeps references (one list slice per step); the
    check runs vectorized per signal every :attr:`EVERY` rows and whenever the
    discrete states are about to change, so a NaN that reaches no state (a
    Logger's input, say) is still reported at the step where it appeared,
    without a per-stage cost on the hot path.
    """

    EVERY = 256

    def __init__(self, engine: Engine, log: RunLog):
        self.engine = engine
        self.log = log
        self.t: list[float] = []
        self.x: list[np.ndarray] = []
        self.rows: list[list] = []

    def push(self, t: float, x: np.ndarray) -> None:
        """Keep the outputs just evaluated at ``(t, x)``."""
        self.t.append(t)
        self.x.append(x)
        self.rows.append(self.engine.signals[: self.engine.n_out])
        if len(self.t) >= self.EVERY:
            self.check()

    def check(self) -> None:
        """Raise a :class:`SimulationError` at the first kept row with a non-finite output."""
        rows = self.rows
        first: tuple[int, int] | None = None
        for j, column in enumerate(zip(*rows)):
            values = np.array(column, dtype=float).reshape(len(rows), -1)
            finite = np.isfinite(values).all(axis=1)
            if not finite.all():
                i = int(np.argmin(finite))
                if first is None or i < first[0]:
                    first = (i, j)
        if first is not None:
            self._raise(*first)
        self.t, self.x, self.rows = [], [], []

    def _raise(self, i: int, slot: int) -> None:
        t, x = self.t[i], self.x[i]
        self.log.drop_from(t)
        last, last_t = (self.rows[i - 1], self.t[i - 1]) if i else _last(self.log)
        self.engine.checked_outputs(t, x, last, last_t)  # names the block, port and inputs
        block, _, port = self.engine.built.slot_names[slot].rpartition(".")
        raise SimulationError(f"non-finite value in output '{port}' of block '{block}' at "
                              f"t = {t:.9g} s, not reproduced when the outputs were "
                              "re-evaluated (does a block keep hidden state?)",
                              time=t, block=block, port=port)


def _march_checked(engine: Engine, t: float, x: np.ndarray, t_end: float,
                   steps: int = 200) -> None:
    """Integrate ``[t, t_end]`` in small checked RK4 steps to find a non-finite value.

    Used after an adaptive solver gave up: a block whose output or derivative
    turns non-finite (or raises) on the way is named by the checked methods.
    Returns quietly if every value stayed finite.
    """
    h = (t_end - t) / steps
    checked = engine.checked_rhs
    for i in range(steps):
        x = rk4_step(checked, t + i * h, x, h)
        if not np.isfinite(x).all():
            return


def jump_times(engine: Engine, t0: float, t1: float) -> list[float]:
    """The times in ``(t0, t1]`` where a block declares a jump of its output
    (:meth:`~admittance.blocks.block.Block.jump_times`, with the run's parameters)."""
    times = set()
    for leaf in engine.built.leaves:
        for tj in leaf.block.jump_times(engine.params[leaf.index]):
            tj = float(tj)
            if t0 < tj <= t1 and math.isfinite(tj):
                times.add(tj)
    return sorted(times)


def left_of(t: float) -> float:
    """A time just before ``t`` where a source that jumps at ``t`` still has its left
    value: 16 units in the last place of ``max(|t|, 1)`` earlier."""
    return t - 16.0 * float(np.spacing(max(abs(t), 1.0)))


class _Schedule:
    """The intervals between update times and declared jumps, the updates due at a
    time, and which intervals end at a jump (there the solvers use the left limit)."""

    def __init__(self, engine: Engine, events: list[tuple[float, list[int]]], t0: float,
                 t1: float):
        self.due = dict(events)
        bounds = sorted({t0, t1, *[t for t in self.due if t0 < t < t1]})
        jumps = jump_times(engine, t0, t1)
        self.jumps: set[float] = set()
        for tj in jumps:  # a jump at (or within 1e-9 of) an update time ends that interval
            near = [b for b in bounds if abs(b - tj) <= 1e-9 * max(1.0, abs(tj))]
            if near:
                self.jumps.add(near[0])
            else:
                bounds.append(tj)
                self.jumps.add(tj)
        bounds.sort()
        self.intervals = list(itertools.pairwise(bounds))

    def finish(self, engine: Engine, log: RunLog, t1: float, x: np.ndarray,
               compiled: Any = None) -> None:
        """The end of a run: the updates due at ``t1``, the last outputs evaluated checked
        and logged (as a chunk on the compiled backend)."""
        x = self.update(engine, log, t1, x)
        engine.checked_outputs(t1, x, *_last(log))
        if compiled is None:
            log.add(t1, x)
        else:
            log.add_chunk(np.array([t1]), x.reshape(1, -1),
                          compiled.output_row(t1, x).reshape(1, -1))

    def steps(self, ta: float, tb: float, dt: float) -> tuple[int, float, float]:
        """RK4 on ``[ta, tb]``: ``n`` equal steps of ``h <= dt`` (they land on ``tb``), and
        the time of the last stage (:meth:`end`)."""
        n = max(1, math.ceil((tb - ta) / dt - 1e-9))
        return n, (tb - ta) / n, self.end(tb)

    def start_with_crossings(self, engine: Engine, log: RunLog, ta: float, tb: float,
                             x: np.ndarray, dt: float
                             ) -> tuple[np.ndarray, int, float, float, np.ndarray]:
        """The start of the interval ``[ta, tb]`` of an RK4 run with zero crossings: the
        updates due at ``ta``, the steps (:meth:`steps`) and the event values at ``ta``
        (the outputs evaluated there first); ``(x, n, h, t_end, g)``."""
        x = self.update(engine, log, ta, x)
        n, h, t_end = self.steps(ta, tb, dt)
        engine.outputs(ta, x)
        return x, n, h, t_end, engine.crossings(ta, x)

    def end(self, tb: float) -> float:
        """Where the interval ending at ``tb`` is integrated to: ``tb``, or just before it
        when a source jumps at ``tb`` (the left limit)."""
        return left_of(tb) if tb in self.jumps else tb

    def update(self, engine: Engine, log: RunLog, t: float, x: np.ndarray) -> np.ndarray:
        """Run the updates due at ``t`` (reading the outputs just before); the new ``x``."""
        due = self.due.get(t)
        if not due:
            return x
        engine.outputs(t, x)
        x = engine.update(t, x, due)
        for k in due:
            log.events.setdefault(engine.discrete_leaves[k].name, []).append(t)
        return x


def run_rk4(engine: Engine, log: RunLog, x: np.ndarray, t0: float, t1: float,
             events: list, dt: float, log_every: int) -> int:
    """Fixed-step RK4 on the numeric engine; steps land on every update time."""
    rhs = engine.rhs
    sched = _Schedule(engine, events, t0, t1)
    watch = _Watch(engine, log)
    tick = log.progress
    step = 0
    for ta, tb in sched.intervals:
        x = sched.update(engine, log, ta, x)
        n, h, t_end = sched.steps(ta, tb, dt)
        try:
            for i in range(n):
                t = ta + i * h
                k1 = rhs(t, x)
                watch.push(t, x)
                if i == 0 or step % log_every == 0:
                    log.add(t, x)
                if tick is not None:
                    tick(t)
                x_new = rk4_step(rhs, t, x, h, k1, t_end if i == n - 1 else None)
                step += 1
                if not np.isfinite(x_new).all():
                    _diagnose_rk4(engine, log, watch, t, x, h, x_new)
                x = x_new
        except SimulationError:
            watch.check()  # a non-finite output before it is the likelier cause
            raise
        watch.check()  # before the discrete states change
    sched.finish(engine, log, t1, x)
    return 4 * step + 1


class RunStopped(Exception):
    """A block's ``on_crossing`` raised StopSimulation at ``time``."""

    def __init__(self, time: float, block: str, message: str):
        self.time, self.block = time, block
        super().__init__(message)


#: Zero crossings are located to this absolute tolerance in time (s).
CROSSING_TOLERANCE = 1e-12


def _crossed(before: np.ndarray, after: np.ndarray, directions: tuple[str, ...]) -> list[int]:
    """The events whose value changed sign in their direction (a value that leaves
    zero is not a crossing; one that reaches zero is)."""
    hit = []
    for i, d in enumerate(directions):
        a, b = before[i], after[i]
        if (d != "falling" and a < 0.0 <= b) or (d != "rising" and a > 0.0 >= b):
            hit.append(i)
    return hit


def _locate_crossing(engine: Engine, t: float, t_next: float, state_at: Any,
                     g0: list[np.ndarray], g1: list[np.ndarray]
                     ) -> tuple[float, np.ndarray, dict] | None:
    """The first zero crossing in the step from ``t`` to ``t_next``, if any.

    ``state_at(s)`` is the state inside the step (RK4: the step of the shorter
    length, fourth order like the step; the adaptive solvers: their dense
    output); each crossing is found by Brent's method to
    :data:`CROSSING_TOLERANCE`.  Returns ``(time, state, {block: events})``.
    """
    from scipy.optimize import brentq

    candidates = [(k, i) for k, leaf in enumerate(engine.crossing_leaves)
                  for i in _crossed(g0[k], g1[k], leaf.block.crossing_directions)]
    if not candidates:
        return None

    def value(s: float, k: int, i: int) -> float:
        xs = state_at(s)
        engine.outputs(s, xs)
        return float(engine.crossings(s, xs)[k][i])

    roots = []
    for k, i in candidates:
        if g1[k][i] == 0.0:
            roots.append((t_next, k, i))
            continue
        a = g0[k][i]
        root = brentq(lambda s, k=k, i=i, a=a: value(s, k, i) if s > t else a, t, t_next,
                      xtol=CROSSING_TOLERANCE, rtol=4 * np.finfo(float).eps)
        roots.append((root, k, i))
    tau = min(r for r, _, _ in roots)
    hits: dict[int, tuple[int, ...]] = {}
    for r, k, i in roots:
        if r - tau <= 2 * CROSSING_TOLERANCE:
            hits[k] = (*hits.get(k, ()), i)
    return tau, state_at(tau), hits


def _reset_at_crossing(engine: Engine, log: RunLog, watch: _Watch | None, tau: float,
                       x_tau: np.ndarray, hits: dict) -> tuple[np.ndarray, list[np.ndarray]]:
    """Log the row just before the reset, run the blocks' ``on_crossing``, record the
    events; the new state and the event values after it."""
    engine.outputs(tau, x_tau)
    log.add(tau, x_tau)
    if watch is not None:
        watch.push(tau, x_tau)
    try:
        x = engine.apply_crossings(tau, x_tau, hits)
    except StopSimulationSignal as stop:
        name = engine.crossing_leaves[min(hits)].name
        log.events.setdefault(name, []).append(tau)
        raise RunStopped(tau, name, str(stop)) from None
    for k in hits:
        log.events.setdefault(engine.crossing_leaves[k].name, []).append(tau)
    engine.outputs(tau, x)
    g = engine.crossings(tau, x)
    for k, which in hits.items():  # the events that crossed start the next step at zero:
        g[k][list(which)] = 0.0     # leaving zero is no crossing, so none is found twice
    return x, g


def _event_step(engine: Engine, log: RunLog, watch: _Watch | None, t: float, x: np.ndarray,
                t_grid: float, g: list, last: float | None, log_start: bool
                ) -> tuple[np.ndarray, list, int]:
    """One RK4 grid step from ``(t, x)`` to ``t_grid`` with its zero crossings located and
    handled (any number of them); the state and event values at ``t_grid``, and the
    evaluations made.  ``last``: the last stage's time (a jump at ``t_grid``)."""
    rhs = engine.rhs
    nfev = 0
    while True:
        hs = t_grid - t
        k1 = rhs(t, x)
        if watch is not None:
            watch.push(t, x)
        if log_start:
            log.add(t, x)
            log_start = False
        x_new = rk4_step(rhs, t, x, hs, k1, last)
        nfev += 4
        if not np.isfinite(x_new).all():
            _diagnose_rk4(engine, log, watch, t, x, hs, x_new)
        engine.outputs(last if last is not None else t_grid, x_new)
        g_new = engine.crossings(t_grid, x_new)

        def state_at(s: float, t=t, x=x, k1=k1, x_new=x_new) -> Any:
            """Inside the step: the RK4 step of the shorter length."""
            return x_new if s >= t_grid else rk4_step(rhs, t, x, s - t, k1)

        found = _locate_crossing(engine, t, t_grid, state_at, g, g_new)
        if found is None:
            return x_new, g_new, nfev
        tau, x_tau, hits = found
        x, g = _reset_at_crossing(engine, log, watch, tau, x_tau, hits)
        t = tau
        if t >= t_grid:  # the crossing ended the step
            return x, g, nfev


def run_rk4_events(engine: Engine, log: RunLog, x: np.ndarray, t0: float, t1: float,
                   events: list, dt: float, log_every: int) -> int:
    """Fixed-step RK4 with zero-crossing events located inside the steps.

    After each step the crossing blocks' event values are compared with those
    at its start; a crossing is located (:func:`_locate_crossing`), the
    blocks' ``on_crossing`` reset the state there, a row is logged at the
    crossing, and the integration goes on to the same grid point.
    """
    sched = _Schedule(engine, events, t0, t1)
    watch = _Watch(engine, log)
    step = 0
    nfev = 0
    for ta, tb in sched.intervals:
        x, n, h, t_end, g = sched.start_with_crossings(engine, log, ta, tb, x, dt)
        try:
            for i in range(n):
                t_grid = ta + (i + 1) * h if i < n - 1 else tb
                x, g, ev = _event_step(engine, log, watch, ta + i * h, x, t_grid, g,
                                       t_end if i == n - 1 else None,
                                       i == 0 or step % log_every == 0)
                nfev += ev
                step += 1
                if log.progress is not None:
                    log.progress(t_grid)
        except SimulationError:
            watch.check()
            raise
        watch.check()
    sched.finish(engine, log, t1, x)
    return nfev + 1


def run_rk4_compiled_events(engine: Engine, log: RunLog, x: np.ndarray, t0: float,
                            t1: float, events: list, dt: float, log_every: int,
                            compiled: Any) -> int:
    """RK4 in compiled segments with zero crossings: the traced event values of every
    step are checked after each segment; the step where one crosses (and a last step
    before a jump) runs numerically with the crossing located (:func:`_event_step`),
    then the compiled segments go on from the next grid point."""
    sched = _Schedule(engine, events, t0, t1)
    step = 0
    nfev = 0
    for ta, tb in sched.intervals:
        x, n, h, t_end, g = sched.start_with_crossings(engine, log, ta, tb, x, dt)
        k = 0
        while k < n:
            if log.progress is not None:
                log.progress(ta + k * h)
            m = n - k - (1 if t_end != tb else 0)  # the left-limit last step: numeric
            if m > 0:
                times, states, ys, x_new = compiled.run_segment(x, ta + k * h, h, m)
                if not (np.isfinite(x_new).all() and np.isfinite(ys).all()):
                    run_rk4_events(engine, log, x, ta + k * h, tb, [], dt, log_every)
                    raise SimulationError(f"the compiled backend produced a non-finite value "
                                          f"after t = {ta + k * h:.9g} s that the numeric "
                                          "backend does not reproduce", time=ta + k * h)
                rows = compiled.crossing_rows(np.append(times, ta + (k + m) * h),
                                              np.vstack([states, x_new]))
                j = _first_crossing(engine, [g, *rows[1:]])
                done = m if j is None else j  # steps that need no event handling
                keep = ((step + np.arange(done)) % log_every == 0)
                if done:
                    keep[0] = True
                    log.add_chunk(times[:done][keep], states[:done][keep], ys[:done][keep])
                nfev += 4 * m
                step += done
                k += done
                if j is None:
                    x, g = x_new, rows[-1]
                    continue
                x = states[j]
                g = g if j == 0 else rows[j]
            # the step with a crossing (or the last one before a jump), numerically
            t_grid = ta + (k + 1) * h if k < n - 1 else tb
            x, g, ev = _event_step(engine, log, None, ta + k * h, x, t_grid, g,
                                   t_end if k == n - 1 else None, True)
            log.rows_to_chunk()
            nfev += ev
            step += 1
            k += 1
    sched.finish(engine, log, t1, x, compiled)
    return nfev + 1


def _first_crossing(engine: Engine, rows: list) -> int | None:
    """The first step ``j`` whose event values cross between ``rows[j]`` and ``rows[j+1]``."""
    for j in range(len(rows) - 1):
        for k, leaf in enumerate(engine.crossing_leaves):
            if _crossed(rows[j][k], rows[j + 1][k], leaf.block.crossing_directions):
                return j
    return None


def run_rk4_compiled(engine: Engine, log: RunLog, x: np.ndarray, t0: float, t1: float,
                      events: list, dt: float, log_every: int, compiled: Any) -> int:
    """RK4 in compiled segments between update times; updates run in Python."""
    sched = _Schedule(engine, events, t0, t1)
    step = 0
    nfev = 0
    # the logged rows, at most: per interval every log_every-th step, its first, the
    # step before a jump; and the last row
    log.reserve(1 + sum(sched.steps(ta, tb, dt)[0] // log_every + 2
                        for ta, tb in sched.intervals))
    for ta, tb in sched.intervals:
        x = sched.update(engine, log, ta, x)
        n, h, t_end = sched.steps(ta, tb, dt)
        shift = tb - t_end
        times = ta + h * np.arange(n)
        # only the rows the log keeps come back (the first, every log_every-th step)
        m = n - 1 if shift else n
        kept, states, ys, x_new, ok = compiled.run_logged(x, times[:m], h, step, log_every,
                                                          rows=log.state_rows)
        if shift:  # a source jumps at tb: the last step runs just before it (left limit)
            _, s1, y1, x_new, ok1 = compiled.run_logged(x_new, times[-1:] - shift, h,
                                                        step + n - 1, 1)
            ok = ok and ok1
            if n == 1 or (step + n - 1) % log_every == 0:
                kept, states, ys = (np.append(kept, n - 1), np.vstack([states, s1]),
                                    np.vstack([ys, y1]))
        if not ok:
            # rerun the segment numerically: its checks name the block and port
            run_rk4(engine, log, x, ta, tb, [], dt, log_every)
            raise SimulationError(f"the compiled backend produced a non-finite value between "
                                  f"t = {ta:.9g} and {tb:.9g} s that the numeric backend "
                                  "does not reproduce", time=ta)
        log.add_chunk(times[kept], states, ys)
        step += n
        nfev += 4 * n
        x = x_new
        if log.progress is not None:
            log.progress(tb)
    sched.finish(engine, log, t1, x, compiled)
    return nfev + 1


def run_cvodes(engine: Engine, log: RunLog, x: np.ndarray, t0: float, t1: float,
                events: list, rtol: float, atol: float, log_dt: float | None,
                compiled: Any) -> int:
    """CVODES (BDF with the exact Jacobian) between update times; updates in Python."""
    sched = _Schedule(engine, events, t0, t1)
    step = log_dt if log_dt is not None else (t1 - t0) / 1000
    grid = t0 + step * np.arange(math.floor((t1 - t0) / step + 1e-9) + 1)
    for ta, tb in sched.intervals:
        x = sched.update(engine, log, ta, x)
        inside = grid[(grid > ta + 1e-12 * max(1.0, abs(ta)))
                      & (grid < tb - 1e-12 * max(1.0, abs(tb)))]
        t_int = sched.end(tb)  # just before tb when a source jumps there
        t_eval = np.concatenate([[ta], inside, [t_int]])
        try:
            states, ys, x_new = compiled.run_cvodes(x, ta, t_int, t_eval, rtol, atol)
            failure = None
            if not (np.isfinite(states).all() and np.isfinite(ys).all()):
                failure = "it returned non-finite values"
        except RuntimeError as exc:  # CVODES gave up (e.g. a non-finite derivative)
            failure = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
        if failure is not None:
            _locate_cvodes_failure(engine, log, compiled, x, t_eval, rtol, atol, failure)
        log.add_chunk(t_eval[:-1], states[:-1], ys[:-1])
        x = x_new
        if log.progress is not None:
            log.progress(t_int)
    sched.finish(engine, log, t1, x, compiled)
    return 0


def _locate_cvodes_failure(engine: Engine, log: RunLog, compiled: Any, x: np.ndarray,
                           t_eval: np.ndarray, rtol: float, atol: float, failure: str) -> None:
    """Re-run a failed CVODES segment one log interval at a time, keeping every good row,
    then search the failed interval with checked steps to name the block."""
    for ta, tb in itertools.pairwise(t_eval):
        try:
            states, ys, x_new = compiled.run_cvodes(x, ta, tb, np.array([ta, tb]), rtol, atol)
            ok = np.isfinite(states).all() and np.isfinite(ys).all()
        except RuntimeError:
            ok = False
        if not ok:
            _march_checked(engine, ta, x, tb)
            raise SimulationError(
                f"CVODES failed between t = {ta:.9g} and {tb:.9g} s ({failure}); every "
                "block's outputs and derivatives stayed finite in a checked re-run of that "
                "interval, so the loop is probably too stiff or fast for the tolerances: "
                "loosen rtol/atol, or check the gains", time=ta)
        log.add_chunk(np.array([ta]), states[:1], ys[:1])
        x = x_new


def _last(log: RunLog) -> tuple[list | None, float | None]:
    return (log.rows[-1], log.t[-1]) if log.rows else (None, None)


def _diagnose_rk4(engine: Engine, log: RunLog, watch: _Watch | None, t: float,
                  x: np.ndarray, h: float, x_new: np.ndarray) -> None:
    try:
        _diagnose_step(engine, log, watch, t, x, h, x_new)
    except SimulationError as err:
        if err.port == "state" or not _diverged(log, x):
            raise
        # a block overflowed because the whole loop diverged: say how to hold it
        raise SimulationError(f"{err} The run had diverged before that: "
                              f"{_divergence_advice(engine, log, t, x, h)}", time=err.time,
                              block=err.block, port=err.port, result=err.result) from err


def _diagnose_step(engine: Engine, log: RunLog, watch: _Watch | None, t: float,
                   x: np.ndarray, h: float, x_new: np.ndarray) -> None:
    if watch is not None:
        watch.check()  # a non-finite output before this step is the first symptom
    # The row logged at the start of this step may already hold the first
    # non-finite output: drop it, so the partial result is finite throughout.
    if log.t and log.t[-1] == t and not all(np.all(np.isfinite(v)) for v in log.rows[-1]):
        log.drop_from(t)
    last, last_t = _last(log)
    rk4_step(lambda ti, xi: engine.checked_rhs(ti, xi, last, last_t), t, x, h)
    _raise_state(engine, t + h, x, x_new, t, log, h)


def _raise_state(engine: Engine, t: float, x_good: np.ndarray, x_bad: np.ndarray,
                 t_good: float, log: RunLog | None = None, h: float | None = None) -> None:
    bad = [i for i in range(len(x_bad)) if not np.isfinite(x_bad[i])]
    names = ", ".join(engine.locate_state(i) for i in bad[:6])
    block = engine.locate_state(bad[0]).split("[")[0] if bad else None
    raise SimulationError(
        f"the state became non-finite at t = {t:.9g} s ({names}) although every output and "
        f"derivative was finite: the integration diverged (last finite state at "
        f"t = {t_good:.9g} s: {np.array2string(x_good, precision=6, threshold=12)}). "
        f"{_divergence_advice(engine, log, t_good, x_good, h)}",
        time=t, block=block, port="state")


def _diverged(log: RunLog, x: np.ndarray) -> bool:
    """Whether the state grew a million times past the run's initial size."""
    start = log.x[0] if log.x else x
    return bool(np.max(np.abs(x)) > 1e6 * max(1.0, float(np.max(np.abs(start)))))


def _divergence_advice(engine: Engine, log: RunLog | None, t: float, x: np.ndarray,
                       h: float | None) -> str:
    """What to change when a run diverges: the fastest mode and the step it allows."""
    mode = _fastest_mode(engine, log, t, x)
    if mode is None:
        return "Reduce the step size or use solver='adaptive' with a stiff method"
    lam, where, t_mode = mode
    advice = (f"The fastest mode of the loop linearized at t = {t_mode:.6g} s is "
              f"{lam.real:.4g}{lam.imag:+.4g}j rad/s (mostly {where})")
    if h is None:
        return advice + ": reduce the step size or use a stiff solver"
    return advice + (f"; RK4 needs |lambda| h below about 2.8, here {abs(lam) * h:.3g} at "
                     f"h = {h:.3g} s: use dt <= {2.5 / abs(lam):.3g} s, or a stiff solver "
                     "(solver='adaptive', method='BDF' or 'Radau'; or solver='cvodes' with "
                     "backend='compiled')")


def _fastest_mode(engine: Engine, log: RunLog | None, t: float, x: np.ndarray
                  ) -> tuple[complex, str, float] | None:
    """The eigenvalue of largest modulus of the finite-difference Jacobian of the
    right-hand side, at the last logged state still of the run's own size (a
    diverged state says nothing about the loop), and the state it lives in most."""
    if engine.nx == 0 or engine.nx > 2000:
        return None
    if log is not None and log.x:
        scale = 100.0 * max(1.0, float(np.max(np.abs(log.x[0]))))
        for ti, xi in zip(reversed(log.t), reversed(log.x)):
            if np.isfinite(xi).all() and float(np.max(np.abs(xi))) <= scale:
                t, x = ti, xi
                break
    try:
        J = np.empty((engine.nx, engine.nx))
        for i in range(engine.nx):
            d = 1e-6 * max(1.0, abs(float(x[i])))
            e = np.zeros(engine.nx)
            e[i] = d
            J[:, i] = (engine.rhs(t, x + e) - engine.rhs(t, x - e)) / (2 * d)
        if not np.isfinite(J).all():
            return None
        lam, vec = np.linalg.eig(J)
    except Exception:  # the advice is a courtesy: never hide the real error behind it
        return None
    k = int(np.argmax(np.abs(lam)))
    i = int(np.argmax(np.abs(vec[:, k])))
    where = engine.locate_state(i)
    for leaf in engine.built.leaves:  # the block's own name for that entry, if it gave one
        sl = engine.state_slices.get(leaf.name)
        if sl is not None and sl.start <= i < sl.stop and leaf.block.state_names:
            where = f"{leaf.name}.{leaf.block.state_names[i - sl.start]}"
    return complex(lam[k]), where, float(t)


#: The integrators of :func:`scipy.integrate.solve_ivp`, by the names it accepts.
ADAPTIVE_METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")


def run_adaptive(engine: Engine, log: RunLog, x: np.ndarray, t0: float, t1: float,
                  events: list, method: str, rtol: float, atol: float, max_step: float,
                  log_dt: float | None) -> int:
    """scipy's integrators between update times, stepped here (as ``solve_ivp`` does) so
    that every accepted step is logged as it is taken and a failure keeps them."""
    solver_class = getattr(scipy.integrate, method)
    sched = _Schedule(engine, events, t0, t1)
    watch = _Watch(engine, log)
    grid = None
    if log_dt is not None:
        n = math.floor((t1 - t0) / log_dt + 1e-9)
        grid = t0 + log_dt * np.arange(n + 1)
    nfev = 0
    for ta, tb in sched.intervals:
        x = sched.update(engine, log, ta, x)
        engine.outputs(ta, x)
        log.add(ta, x)
        watch.push(ta, x)
        t_eval = None
        if grid is not None:
            t_eval = grid[(grid > ta) & (grid < tb - 1e-12 * max(1.0, abs(tb)))]
        k = 0
        solver = None
        crossing = bool(engine.crossing_leaves)
        g = engine.crossings(ta, x) if crossing else None  # outputs at ta just computed
        try:
            t_int = sched.end(tb)  # just before tb when a source jumps there
            t_s, x_s = ta, x
            while True:  # one solver per stretch between zero crossings
                solver = solver_class(engine.rhs, t_s, x_s, t_int, rtol=rtol, atol=atol,
                                      max_step=max_step)
                found = None
                while solver.status == "running":
                    message = solver.step()
                    if solver.status == "failed" or not np.isfinite(solver.y).all():
                        _adaptive_failed(engine, log, watch, method, ta, tb, solver, message)
                    if crossing:
                        engine.outputs(solver.t, solver.y)
                        g_new = engine.crossings(solver.t, solver.y)
                        found = _locate_crossing(engine, solver.t_old, solver.t,
                                                 solver.dense_output(), g, g_new)
                        g = g_new
                    t_hi = found[0] if found else solver.t
                    if t_eval is None:
                        new_t = [solver.t] if solver.t < t_int and not found else []
                        new_y = [solver.y]
                    else:
                        stop = int(np.searchsorted(t_eval, t_hi, side="left" if found
                                                   else "right"))
                        new_t = t_eval[k:stop]
                        new_y = solver.dense_output()(new_t).T if len(new_t) else []
                        k = stop
                    for ti, yi in zip(new_t, new_y):
                        engine.outputs(float(ti), yi)
                        log.add(float(ti), yi)
                        watch.push(float(ti), yi)
                    if log.progress is not None:
                        log.progress(t_hi)
                    if found:
                        break
                nfev += solver.nfev
                x_out = solver.y
                if not found:
                    break
                tau, x_tau, hits = found
                x_s, g = _reset_at_crossing(engine, log, watch, tau, x_tau, hits)
                t_s, x_out = tau, x_s
                if t_s >= t_int:  # the crossing ended the interval
                    break
        except (SimulationError, RunStopped):
            watch.check()  # a non-finite output before it is the likelier cause
            raise
        except Exception as exc:  # the solver itself choked (BDF's LU on a NaN Jacobian)
            _adaptive_failed(engine, log, watch, method, ta, tb, solver,
                             f"{type(exc).__name__}: {exc}")
        x = x_out
        watch.check()  # before the discrete states change
    sched.finish(engine, log, t1, x)
    return nfev


def _trial_span(solver: Any, tb: float) -> float:
    """How far past its last accepted time a scipy solver may have evaluated."""
    h = max(float(getattr(solver, "h_abs", 0.0) or 0.0), 2.0 * float(solver.step_size or 0.0),
            1e-9 * max(1.0, abs(solver.t)))
    return min(tb - solver.t, 2.0 * h)


def _adaptive_failed(engine: Engine, log: RunLog, watch: _Watch, method: str, ta: float,
                     tb: float, solver: Any, message: str | None) -> None:
    """The solver gave up or went non-finite after its last accepted step: find out why."""
    watch.check()
    if solver is None:  # failed while starting, at ta
        t_ok, x_ok, span = log.t[-1], log.x[-1], 1e-9 * max(1.0, abs(ta))
    else:
        t_ok, x_ok = solver.t, solver.y
        if not np.isfinite(x_ok).all():  # the step was accepted with a non-finite state
            t_ok, x_ok = log.t[-1], log.x[-1]
        span = min(tb - t_ok, _trial_span(solver, tb))
    _march_checked(engine, t_ok, x_ok, t_ok + span)
    raise SimulationError(
        f"solve_ivp ({method}) failed between t = {ta:.9g} and {tb:.9g} s after "
        f"t = {t_ok:.9g} s: {message or 'the state became non-finite'}; every block's "
        f"outputs and derivatives stayed finite in a checked re-run from t = {t_ok:.9g} "
        f"to {t_ok + span:.9g} s. A stiff loop needs method='BDF', 'Radau' or 'LSODA'; "
        "a diverging one needs other gains", time=t_ok)
