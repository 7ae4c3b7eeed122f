"""Compiled backend: trace a whole diagram into one CasADi function and integrate it.

:class:`CompiledDiagram` evaluates every output group and every derivative
of a built diagram once, with CasADi symbols for time, the continuous state
and the discrete states, and the :data:`~admittance.blocks.namespaces.casadi_xp`
namespace handed to the blocks.  The result is two CasADi functions,

``rhs(t, x, xd) -> dx/dt``  and  ``outputs(t, x, xd) -> y``

(``y`` stacks every output port, row-major, in slot order), and from them a
fixed-step RK4 segment ``x_k -> x_k+1`` repeated ``N`` times with
``mapaccum``: one call integrates a whole interval between discrete updates
and returns the state and outputs at every step.  When the log keeps every
``log_every``-th step only, :meth:`CompiledDiagram.run_logged` calls the
step at the kept rows and, between them, loops that return the last state
only.  Discrete updates and
scheduled events keep running in Python between segments (the numeric
:class:`~admittance.diagrams.Engine` does them), so the step semantics are
the numeric backend's exactly.

A block that cannot be traced (a Python callable of time that numpy-only
code implements, a branch on a signal value) raises
:class:`UntraceableBlockError` naming the block and the reason; ``simulate(...,
backend="compiled")`` then warns and runs the numeric backend instead.
"""

from __future__ import annotations

import itertools
import threading
import warnings
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from admittance.blocks.errors import AdmittanceError
from admittance.blocks.namespaces import BufferedFunction, casadi_xp, to_casadi

from .build import BuiltDiagram
from .codegen import CompileInfo, generate_source, load_library
from .engine import Engine, TracedDerivative
from .native_rk4 import (
    SOURCE_KEY,
    native_wrappers_known,
    quiet_run_source,
    row_source,
    static_name,
)
from .runners import rk4_step

__all__ = ["BackendWarning", "CompiledDiagram", "UntraceableBlockError", "flat_column",
           "port_view"]


class UntraceableBlockError(AdmittanceError, TypeError):
    """A block's math could not be evaluated on CasADi symbols."""

    def __init__(self, block: str, reason: str):
        self.block = block
        super().__init__(f"block '{block}' cannot be traced into CasADi: {reason}. Write its "
                         "math with the xp namespace (see admittance.blocks.namespaces), or "
                         "use backend='numeric'")


class BackendWarning(UserWarning):
    """The compiled backend fell back to the numeric one (the message says why)."""


def port_view(sym: Any, shape: tuple[int, ...]) -> Any:
    """A flat column of symbols seen with a port/state shape (numpy's row-major order)."""
    if len(shape) <= 1:
        return sym
    r, c = shape
    return ca.reshape(sym, c, r).T


def flat_column(value: Any, shape: tuple[int, ...], what: str, block: str) -> Any:
    """A traced value as a flat column, checked against the declared shape."""
    v = to_casadi(value)
    size = int(np.prod(shape)) if shape else 1
    if len(shape) <= 1 and v.shape == (1, size) and size > 1:
        v = v.T  # a row vector for a vector port
    if v.numel() != size:
        raise UntraceableBlockError(block, f"{what} traced to shape {v.shape}, the port "
                                    f"declares {shape}")
    if len(shape) == 2:
        return ca.reshape(v.T, -1, 1)
    return ca.reshape(v, -1, 1)


class CompiledDiagram:
    """A diagram traced into CasADi functions (see the module documentation).

    Parameters
    ----------
    built
        The built diagram.
    params
        Parameter overrides (as for :func:`simulate`); they are baked into
        the traced functions as constants.
    jit
        Compile the RK4 step and its step loops to C with the system
        compiler (:func:`~admittance.diagrams.codegen.load_library`); the
        library is cached on disk under a hash of the traced ``rhs`` and
        ``outputs``, so the compile time (reported in ``compile_info``) is
        paid once per machine.
        Raises :class:`~admittance.diagrams.codegen.CompilerError` without a
        compiler.
    jit_flags
        The compiler's flags, or ``"auto"`` (the default): ``-O1``, and ``-O0``
        for a source larger than
        :data:`~admittance.diagrams.codegen.LARGE_SOURCE` (4 MB).  On the
        Fig. 2 diagram (a 730 kB C file) gcc takes 1.6 / 11 / 16 s at -O0 /
        -O1 / -O2 and the step runs in 29 / 15 / 14 us; on the Panda's Fig. 2
        diagram (9.4 MB) -O0 takes 48 s and -O1 more than 14 minutes.
        With ``graph="MX"`` ``"auto"`` is ``-O3`` (up to
        :data:`~admittance.diagrams.codegen.O3_SOURCE`, 2 MB): that code is loops over
        vectors (the networks' weights), which -O3 vectorizes, not
        straight-line scalars; on the Panda's Fig. 2 diagram (550 kB of C)
        gcc takes 5.3 s at -O1 and 8.0 s at -O3, and a simulated second
        1.7 s at -O1 and 1.0 s at -O3.  On Linux it also compiles for this
        CPU (:data:`~admittance.diagrams.codegen.NATIVE_FLAGS`, the library
        keyed by the CPU, so a shared cache never hands it to another one):
        the Panda's step 22 % faster, measured interleaved in one process.
    graph
        ``"SX"`` (scalar expression graph, the default: fastest for small
        blocks) or ``"MX"`` (matrix graph: keeps CasADi functions such as the
        arm model as calls, smaller for large models).
    symbolic
        Numeric parameters (``"block.param"``) kept as symbols instead of
        constants: they become the last input ``p`` of ``rhs``, ``outputs``
        and ``step`` (stacked row-major, in the order given), which is how a
        batch of copies with different parameters runs in one call.

    Notes
    -----
    The segment functions evaluate on buffers owned by this object, so one
    object runs one simulation at a time; :meth:`bound` makes a copy for a
    run that shares every traced and compiled function and has its own
    engine and buffers, which is what ``simulate`` runs, so two threads may
    simulate the same built diagram at once.  ``simulate(params=...)``
    traces numeric-array overrides as symbols (:func:`compile_or_warn`), so
    other values of the same keys reuse
    the traced functions and the C library; overrides of other kinds
    (layers, callables) are constants of the code, and each distinct one
    compiles its own library with ``jit``.
    """

    def __init__(self, built: BuiltDiagram, params: Any = None, *, jit: bool = False,
                 symbolic: tuple[str, ...] = (), graph: str = "SX",
                 jit_flags: tuple[str, ...] | str = "auto"):
        if graph not in ("SX", "MX"):
            raise ValueError(f"graph must be 'SX' or 'MX', got {graph!r}")
        self.graph = graph
        self.S = ca.SX if graph == "SX" else ca.MX
        # numpy parameters meeting CasADi symbols make casadi note, once, that
        # it keeps its legacy numpy behaviour; that behaviour is what tracing uses
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")
            self._trace(built, params, jit, symbolic,
                        jit_flags if isinstance(jit_flags, str) else tuple(jit_flags))

    def _trace(self, built: BuiltDiagram, params: Any, jit: bool,
               symbolic: tuple[str, ...], jit_flags: tuple[str, ...] | str) -> None:
        self.built = built
        self.engine = Engine(built, params)
        eng = self.engine
        self.symbolic = tuple(symbolic)
        leaf_params = list(eng.params)
        syms = []
        for key in self.symbolic:
            block, _, name = key.rpartition(".")
            leaf = built.leaf(block)
            value = leaf_params[leaf.index].as_dict().get(name)
            if not isinstance(value, np.ndarray):
                raise UntraceableBlockError(block, f"parameter '{name}' is not a numeric array "
                                            "and cannot be a batch parameter")
            sym = self.S.sym(key.replace(".", "_"), value.size)
            syms.append(sym)
            values = leaf_params[leaf.index].as_dict()
            values[name] = port_view(sym, value.shape)
            leaf_params[leaf.index] = type(leaf_params[leaf.index])(values)
        self.p = ca.vertcat(*syms) if syms else self.S.zeros(0, 1)
        self.t = self.S.sym("t")
        self.x = self.S.sym("x", eng.nx)
        self.xd = [self.S.sym(f"xd{k}", int(np.prod(leaf.block.discrete_shape)))
                   for k, leaf in enumerate(eng.discrete_leaves)]
        # zeros until computed, like the numeric engine: a split output group may
        # be handed inputs that this pass has not evaluated yet
        shapes = built.slot_shapes
        signals: list[Any] = [port_view(self.S.zeros(int(np.prod(sh)), 1), sh)
                              for sh in shapes[: built.n_outputs]]
        signals += [port_view(flat_column(c, np.shape(c), "constant", "<diagram>"),
                              np.shape(c)) for c in built.constants]
        xd = [port_view(self.xd[k], leaf.block.discrete_shape)
              for k, leaf in enumerate(eng.discrete_leaves)]
        dx = eng.trace(self.t, self.x, xd, leaf_params, casadi_xp, signals,
                       TracedDerivative(eng.nx), port_view).column(self.S)
        dx = ca.densify(dx)
        y = ca.densify(ca.vertcat(*[flat_column(signals[j], shapes[j], "output", "<diagram>")
                                    for j in range(built.n_outputs)])) \
            if built.n_outputs else self.S.zeros(0, 1)
        g = ca.densify(self._trace_crossings(eng, signals, xd, leaf_params))
        ny = y.numel()
        dx, yg = self._used_discrete(dx, ca.vertcat(y, g))
        y, g = yg[:ny], yg[ny:]
        args = [self.t, self.x, self.xdu, self.p]
        # cse merges what blocks compute twice (a basis evaluated for two
        # outputs, the outputs and the first RK4 stage): ~20 % fewer instructions
        self._opts = {"cse": True} if self.S is ca.SX else {}
        self.rhs = ca.Function("rhs", args, [dx], self._opts)
        self.outputs = ca.Function("outputs", args, [y], self._opts)
        # the zero-crossing blocks' event values, stacked (None without such blocks)
        self.crossings = ca.Function("crossings", args, [g], self._opts) \
            if eng.crossing_leaves else None
        self._crossing_maps: dict[int, ca.Function] = {}
        self.offsets = np.cumsum([0] + [int(np.prod(s)) if s else 1
                                        for s in built.slot_shapes[: built.n_outputs]])
        # shared by every copy (bound()): CasADi functions, built once under the lock
        self._lock = threading.RLock()  # re-entrant: a mapped loop builds the loop first
        self._loops: dict[int, ca.Function] = {}
        self._integrators: dict[tuple, ca.Function] = {}
        self._output_map_functions: dict[int, ca.Function] = {}
        self._mapped: dict[tuple[int, int], ca.Function] = {}
        self._new_run_state()
        self.compile_info: CompileInfo | None = None
        self._chunk_functions: dict[int, ca.Function] = {}
        self._quiet_functions: dict[int, ca.Function] = {}
        self._row_function: ca.Function | None = None
        self._advance: ca.Function | None = None
        if jit:
            self._load_library(jit_flags)
        else:
            self.step = self._rk4_step()
        self.p_value = self._parameter_values(eng)

    def _trace_crossings(self, eng: Engine, signals: list, xd: list, leaf_params: list) -> Any:
        """The event values of every zero-crossing block on the traced signals (a column)."""
        columns = []
        for leaf in eng.crossing_leaves:
            b = leaf.block
            u = tuple(signals[i] for i in leaf.input_slots)
            p = leaf_params[leaf.index]
            try:
                if b.category == "function":
                    value = b.crossing(self.t, u, p, casadi_xp)
                elif b.category == "discrete":
                    value = b.crossing(self.t, xd[eng.discrete_index(leaf)], u, p, casadi_xp)
                else:
                    sl = eng.state_slices[leaf.name]
                    xs = port_view(self.x[sl.start:sl.stop], b.state_shape)
                    value = b.crossing(self.t, xs, u, p, casadi_xp) \
                        if b.category == "continuous" else \
                        b.crossing(self.t, xs, xd[eng.discrete_index(leaf)], u, p, casadi_xp)
            except UntraceableBlockError:
                raise
            except Exception as exc:
                raise UntraceableBlockError(leaf.name, f"crossing() raised "
                                            f"{type(exc).__name__}: {exc}") from exc
            columns.append(flat_column(value, (len(b.crossing_directions),), "crossing",
                                       leaf.name))
        return ca.vertcat(*columns) if columns else self.S.zeros(0, 1)

    def crossing_rows(self, times: np.ndarray, states: np.ndarray) -> list[list[np.ndarray]]:
        """The event values at each ``(times[j], states[j])``, per crossing block (the
        layout of :meth:`Engine.crossings <admittance.diagrams.Engine.crossings>`)."""
        n = len(times)
        with self._lock:
            if n not in self._crossing_maps:
                self._crossing_maps[n] = self.crossings.map(n)
        G = np.asarray(self._crossing_maps[n](np.reshape(times, (1, -1)), states.T,
                                              self.discrete_values(), self.p_value),
                       dtype=float).reshape(-1, n)
        sizes = [len(leaf.block.crossing_directions) for leaf in self.engine.crossing_leaves]
        offsets = np.cumsum([0, *sizes])
        return [[G[offsets[k]:offsets[k + 1], j].copy() for k in range(len(sizes))]
                for j in range(n)]

    def _new_run_state(self) -> None:
        """The buffers one run evaluates on (not shared between copies)."""
        self._segments: dict[int, BufferedFunction] = {}
        self._output_maps: dict[int, BufferedFunction] = {}
        self._integrator_calls: dict[tuple, BufferedFunction] = {}
        self._batch_calls: dict[tuple[int, int], BufferedFunction] = {}
        self._quiet_calls: dict[int, BufferedFunction] = {}
        self._step_call: BufferedFunction | None = None
        self._row_call: BufferedFunction | None = None

    def bound(self, params: Any = None) -> CompiledDiagram:
        """A copy for one run, with other values of the symbolic parameters
        (``params``, validated by the blocks) if given.

        It shares the traced and compiled functions and has its own engine
        (discrete states, signals) and evaluation buffers, so copies may run
        at the same time in different threads; one copy runs one simulation
        at a time.
        """
        copy = object.__new__(type(self))
        copy.__dict__.update(self.__dict__)
        copy.engine = Engine(self.built, params)
        copy.p_value = self._parameter_values(copy.engine)
        copy._new_run_state()
        return copy

    def _parameter_values(self, engine: Engine) -> np.ndarray:
        """The symbolic parameters' values in ``engine``, stacked as ``p``."""
        if not self.symbolic:
            return np.zeros(0)
        return np.concatenate([
            np.ravel(engine.params[self.built.leaf(k.rpartition(".")[0]).index]
                     [k.rpartition(".")[2]]) for k in self.symbolic])

    def _rk4_step(self) -> ca.Function:
        """One RK4 step from ``(t_k, x_k)``, with the outputs at the step's start."""
        h = self.S.sym("h")
        xdu, pp = self.xdu, self.p
        x_next = rk4_step(lambda t, x: self.rhs(t, x, xdu, pp), self.t, self.x, h)
        return ca.Function("rk4_step", [self.x, self.t, h, xdu, pp],
                           [x_next, self.outputs(self.t, self.x, xdu, pp)], self._opts)

    def _rk4_advance(self) -> ca.Function:
        """One RK4 step from ``(t_k, x_k)`` to ``x_k+1``, without the outputs."""
        h = self.S.sym("h")
        xdu, pp = self.xdu, self.p
        x_next = rk4_step(lambda t, x: self.rhs(t, x, xdu, pp), self.t, self.x, h)
        return ca.Function("rk4_advance", [self.x, self.t, h, xdu, pp], [x_next], self._opts)

    def _quiet_function(self, k: int) -> ca.Function:
        """``k`` steps that log nothing: ``(x0, t[1 x k], h, xd, p) -> x_k``.

        Each length is built from four of the next shorter one, and the
        shortest from the step itself, as plain calls: ``mapaccum`` would copy
        ``xd`` and ``p`` once per step, and return every state, which the run
        between two logged rows does not need.  Nothing else is computed: the
        state they end in is the next kept row's, whose finiteness
        :meth:`run_logged` checks (a count of non-finite entries returned at
        every level cost five passes over the state per step, 6,972 numbers
        on the 7-joint loop).
        """
        x0, times, h = ca.MX.sym("x0", self.engine.nx), ca.MX.sym("t", 1, k), ca.MX.sym("h")
        xdu, p = ca.MX.sym("xd", self.xdu.numel()), ca.MX.sym("p", self.p.numel())
        smaller = [m for m in self.QUIET if m < k]
        x = x0
        if smaller:
            inner, m = self._quiet(smaller[0]), smaller[0]
            for j in range(k // m):
                x = inner(x, times[:, j * m:(j + 1) * m], h, xdu, p)
        else:
            advance = self._advance
            for j in range(k):
                x = advance(x, times[:, j], h, xdu, p)
        return ca.Function(f"rk4_quiet_{k}", [x0, times, h, xdu, p], [x])

    def _quiet(self, k: int) -> ca.Function:
        """:meth:`_quiet_function` of ``k``, from the C library when there is one."""
        fn = self._quiet_functions.get(k)
        if fn is None:
            with self._lock:
                fn = self._quiet_functions.get(k)
                if fn is None:
                    if self._advance is None:
                        self._advance = self._rk4_advance()
                    fn = self._quiet_functions[k] = self._quiet_function(k)
        return fn

    def _load_library(self, flags: tuple[str, ...] | str) -> None:
        """The step and one loop per chunk length from one C library (cached on disk).

        The cache key is the traced ``rhs`` and ``outputs`` (serialized), from
        which the step and the loops are generated deterministically: a hit
        skips building them, which costs more than the tracing itself.
        """
        # On a matrix graph the quiet runs and the logged rows are plain C loops
        # around the generated rhs and outputs (native_rk4: one pass over the
        # state per stage instead of CasADi's thirteen per step, one call per
        # logged row); a scalar graph's RK4 step is straight-line code with
        # common subexpressions merged across the stages.
        native = self.S is ca.MX and native_wrappers_known()
        key = "\0".join(["rk4-segments-4", f"native-{SOURCE_KEY}" if native else "",
                          repr(self.CHUNKS), repr(self.QUIET),
                          self.rhs.serialize(), self.outputs.serialize()])

        def source() -> str:
            self.step = self._rk4_step()
            loops = [self.step, *(self._loop(n) for n in self.CHUNKS if n > 1)]
            if not native:
                return generate_source([*loops, *(self._quiet(k) for k in self.QUIET)],
                                       "admittance_rk4")
            rhs, outputs = self.rhs, self.outputs
            text = generate_source([*loops, rhs, outputs], "admittance_rk4")
            work = [(f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w()) for f in (rhs, outputs)]
            inner = static_name(text, rhs.name())
            return (text + quiet_run_source(inner, self.engine.nx, self.xdu.numel(),
                                            self.p.numel(), work[0], self.QUIET)
                    + row_source(inner, static_name(text, outputs.name()), self.engine.nx,
                                 int(self.offsets[-1]), work[0], work[1], self.ROW_STEPS))

        if flags == "auto" and self.S is ca.MX:  # loops over vectors: see jit_flags
            flags = "auto-O3"
        names = ["rk4_step", *(f"rk4_{n}" for n in self.CHUNKS if n > 1),
                 *(f"rk4_quiet_{k}" for k in self.QUIET), *(["rk4_row"] if native else [])]
        loaded, self.compile_info = load_library(key, source, "admittance_rk4", names,
                                                 flags=flags)
        self.step = loaded["rk4_step"]
        self._chunk_functions = {n: loaded[f"rk4_{n}"] for n in self.CHUNKS if n > 1}
        self._row_function = loaded.get("rk4_row")
        self._quiet_functions = {k: loaded[f"rk4_quiet_{k}"] for k in self.QUIET}

    def _used_discrete(self, dx: Any, y: Any) -> tuple[Any, Any]:
        """Replace the discrete-state inputs by the entries the functions read.

        A hybrid block may keep thousands of discrete numbers (the ADP
        learner's data sums) of which the continuous part reads a few (the
        policy gain); passing only those keeps every segment call cheap.
        Sets ``xd_used`` (indices into the stacked discrete states) and ``xdu``.
        """
        xd_all = ca.vertcat(*self.xd) if self.xd else self.S.zeros(0, 1)
        n = xd_all.numel()
        if self.S is not ca.SX or n == 0:
            self.xd_used = np.arange(n)
            self.xdu = xd_all if n else self.S.sym("xd", 0)
            return dx, y
        both = ca.vertcat(dx, y)
        used = np.flatnonzero(ca.which_depends(both, xd_all, 1, False)) if both.numel() \
            else np.zeros(0, dtype=int)
        self.xd_used = used
        self.xdu = ca.SX.sym("xd", len(used))
        full = ca.SX.zeros(n, 1)
        for k, i in enumerate(used):
            full[int(i)] = self.xdu[k]
        dx, y = ca.substitute([dx, y], [xd_all], [full])
        return dx, y

    # Segments are built for these lengths only, and longer runs are cut into
    # them: building one mapaccum per distinct segment length would cost more
    # than the integration, and building grows faster than the length (the
    # Fig. 2 step: 0.02 s for 64 steps, 0.18 s for 256, 2.0 s for 1024), while
    # a call costs a few microseconds, negligible against 256 steps.
    CHUNKS = (256, 64, 16, 4, 1)
    #: The lengths of the runs that log nothing (:meth:`run_logged`), each four
    #: of the next: the steps between two logged rows take a few calls.
    QUIET = (256, 64, 16, 4, 1)
    #: The most steps one call of the C library's logged row (``rk4_row``) takes: the
    #: row's outputs and the steps to the next row, the rest in quiet runs.
    ROW_STEPS = 256

    def verify(self, t: float, x: np.ndarray) -> None:
        """Compare the traced functions with the numeric engine at ``(t, x)``.

        Python's :mod:`math` on a CasADi symbol silently gives NaN, so a block
        that uses it traces "successfully" into a wrong function; this check
        finds the first output that differs and names its block.
        """
        eng = self.engine
        dx_num = eng.checked_rhs(t, x)
        y_num = np.concatenate([np.ravel(eng.signals[j]) for j in range(eng.n_out)])
        y = self.output_row(t, x)
        for j in range(eng.n_out):
            a, b = y[self.offsets[j]:self.offsets[j + 1]], y_num[self.offsets[j]:
                                                                self.offsets[j + 1]]
            if not np.allclose(a, b, rtol=1e-9, atol=1e-12):
                name = self.built.slot_names[j]
                raise UntraceableBlockError(name.rpartition(".")[0], (
                    f"its traced output '{name}' is {a} at t = {t:g}, the numeric one {b} "
                    "(Python math or float() on a signal?)"))
        if self.crossings is not None:
            eng.outputs(t, x)
            g_num = np.concatenate(eng.crossings(t, x))
            g = np.asarray(self.crossings(t, x, self.discrete_values(), self.p_value),
                           dtype=float).ravel()
            if not np.allclose(g, g_num, rtol=1e-9, atol=1e-12):
                raise UntraceableBlockError(
                    eng.crossing_leaves[0].name if len(eng.crossing_leaves) == 1 else
                    "<crossings>", f"its traced crossing values {g} differ from the numeric "
                    f"ones {g_num} at t = {t:g}")
        dx = np.asarray(self.rhs(t, x, self.discrete_values(), self.p_value),
                        dtype=float).ravel()
        if not np.allclose(dx, dx_num, rtol=1e-9, atol=1e-12):
            i = int(np.argmax(np.abs(dx - dx_num)))
            raise UntraceableBlockError(eng.locate_state(i).split("[")[0], (
                f"its traced derivative differs from the numeric one at t = {t:g}"))

    def segment(self, n: int) -> BufferedFunction:
        """:meth:`segment_function` evaluated on buffers (see :meth:`run_segment`)."""
        if n not in self._segments:
            self._segments[n] = BufferedFunction(self.segment_function(n))
        return self._segments[n]

    def segment_function(self, n: int) -> ca.Function:
        """``n`` RK4 steps: ``(x0, t[1 x n], h, xd, p) -> (x_1..x_n, y_0..y_n-1)``.

        The compiled C loop when ``jit`` was given and ``n`` is a chunk length,
        else a ``mapaccum`` of the step in CasADi's virtual machine.
        """
        fn = self._chunk_functions.get(n)
        if fn is not None:
            return fn
        with self._lock:
            if n not in self._loops:
                self._loops[n] = self._loop(n)
            return self._loops[n]

    def batch_segment(self, n: int, copies: int) -> BufferedFunction:
        """:meth:`segment_function` mapped over ``copies`` copies, on buffers: inputs
        ``x0`` ``(nx, copies)``, ``t`` ``(1, n * copies)``, ``h``, ``xd``, ``p``
        ``(np, copies)``, flattened column-major (as CasADi stores matrices)."""
        key = (n, copies)
        if key not in self._batch_calls:
            with self._lock:
                if key not in self._mapped:
                    self._mapped[key] = self.segment_function(n).map(copies)
            self._batch_calls[key] = BufferedFunction(self._mapped[key])
        return self._batch_calls[key]

    def _loop(self, n: int) -> ca.Function:
        """The step repeated ``n`` times (``mapaccum``), with ``h``, ``xd`` and ``p``
        given once instead of once per step."""
        x0, times, h = ca.MX.sym("x0", self.engine.nx), ca.MX.sym("t", 1, n), ca.MX.sym("h")
        xdu, p = ca.MX.sym("xd", self.xdu.numel()), ca.MX.sym("p", self.p.numel())
        xs, ys = self.step.mapaccum(f"rk4_loop_{n}", n)(x0, times, h, xdu, p)
        return ca.Function(f"rk4_{n}", [x0, times, h, xdu, p], [xs, ys])

    def cvodes(self, tau: tuple[float, ...], rtol: float, atol: float) -> ca.Function:
        """A CVODES integrator (BDF, exact Jacobian by CasADi's AD) over one segment.

        Time is scaled to ``tau`` in [0, 1] with ``t = ta + tau * length``, so
        every segment with the same relative output grid shares one integrator.
        """
        key = (tau, rtol, atol)
        with self._lock:
            return self._cvodes(key)

    def _cvodes(self, key: tuple) -> ca.Function:
        tau, rtol, atol = key
        if key not in self._integrators:
            ta, length, s = self.S.sym("ta"), self.S.sym("length"), self.S.sym("tau")
            # p is an input, not p_value baked in: copies from bound() share this cache
            ode = length * self.rhs(ta + s * length, self.x, self.xdu, self.p)
            dae = {"x": self.x, "p": ca.vertcat(ta, length, self.xdu, self.p), "t": s,
                   "ode": ode}
            self._integrators[key] = ca.integrator(
                "cvodes_segment", "cvodes", dae, 0.0, list(tau[1:]),
                {"reltol": rtol, "abstol": atol, "max_num_steps": 100000,
                 # a failure is reported once, by the runner, with the block and time;
                 # CasADi would otherwise print a warning per rejected evaluation
                 "show_eval_warnings": False, "disable_internal_warnings": True})
        return self._integrators[key]

    def run_cvodes(self, x0: np.ndarray, ta: float, tb: float, t_eval: np.ndarray,
                   rtol: float, atol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """States and outputs at ``t_eval`` (which starts at ``ta`` and ends at ``tb``)."""
        length = tb - ta
        tau = tuple(np.round((t_eval - ta) / length, 14).tolist())
        xdu = self.discrete_values()
        key = (tau, rtol, atol)
        if key not in self._integrator_calls:
            self._integrator_calls[key] = BufferedFunction(self.cvodes(tau, rtol, atol))
        call = self._integrator_calls[key]
        names = call.fn.name_in()
        values = [np.zeros(a.size) for a in call.args]
        values[names.index("x0")] = x0
        values[names.index("p")] = np.concatenate([[ta, length], xdu, self.p_value])
        try:
            xf = call(*values)[call.fn.name_out().index("xf")]
        except RuntimeError:
            del self._integrator_calls[key]  # a failed solver may leave its memory unusable
            raise
        n = len(t_eval)
        xs = np.concatenate([x0.reshape(1, -1), xf.reshape(n - 1, self.engine.nx)])
        if n not in self._output_maps:
            with self._lock:
                if n not in self._output_map_functions:
                    self._output_map_functions[n] = self._output_map(n)
            self._output_maps[n] = BufferedFunction(self._output_map_functions[n])
        ys = self._output_maps[n](t_eval, xs, xdu, self.p_value)[0].reshape(n, -1).copy()
        return xs, ys, xs[-1].copy()

    def _output_map(self, n: int) -> ca.Function:
        """The outputs at ``n`` (time, state) columns, with ``xd`` and ``p`` given once."""
        times, xs = ca.MX.sym("t", 1, n), ca.MX.sym("x", self.engine.nx, n)
        xdu, p = ca.MX.sym("xd", self.xdu.numel()), ca.MX.sym("p", self.p.numel())
        return ca.Function(f"outputs_{n}", [times, xs, xdu, p],
                           [self.outputs.map(n)(times, xs, xdu, p)])

    def discrete_values(self) -> np.ndarray:
        """The entries of the engine's discrete states that the traced functions read."""
        xd = self.engine.xd
        if not len(self.xd_used):
            return np.zeros(0)
        return np.concatenate([np.reshape(v, -1) for v in xd])[self.xd_used]

    def run_segment(self, x0: np.ndarray, ta: float, h: float, n: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Integrate ``n`` steps from ``(ta, x0)``; returns the step-start times, the
        states ``(n, nx)`` and flat outputs ``(n, ny)`` at the step starts, and the
        final state."""
        times = ta + h * np.arange(n)
        xdu = self.discrete_values()
        nx = self.engine.nx
        xs_parts, ys_parts = [], []
        x, done = x0, 0
        for size in self.CHUNKS:
            while n - done >= size:
                xs, ys = self.segment(size)(x, times[done:done + size], h, xdu, self.p_value)
                # column-major (nx, size) buffers: row k of the reshape is step k
                xs_parts.append(xs.reshape(size, nx).copy())
                ys_parts.append(ys.reshape(size, -1).copy())
                x = xs_parts[-1][-1]
                done += size
        xs = np.concatenate(xs_parts)
        states = np.concatenate([x0.reshape(1, -1), xs[:-1]])
        return times, states, np.concatenate(ys_parts), xs[-1].copy()

    def quiet_segment(self, k: int) -> BufferedFunction:
        """:meth:`_quiet_function` of length ``k`` evaluated on buffers."""
        if k not in self._quiet_calls:
            self._quiet_calls[k] = BufferedFunction(self._quiet(k))
        return self._quiet_calls[k]

    def run_logged(self, x0: np.ndarray, times: np.ndarray, h: float, first_step: int,
                   log_every: int, rows: Callable[[int], np.ndarray] | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
        """Integrate ``len(times)`` steps from ``x0`` and keep only the rows a log
        keeps: the first, and those whose global step number (``first_step`` +
        row) is a multiple of ``log_every``.

        ``times`` are the steps' start times, evenly spaced by ``h``.
        Returns the kept rows' indices, their states ``(k, nx)`` and outputs
        ``(k, ny)``, the final state, and whether everything computed stayed
        finite: the kept rows' outputs and the state after every run of
        steps between them (a non-finite value anywhere in a step reaches
        the state it ends in; only an output that feeds no state and is
        non-finite between two kept rows and not at them goes unseen, where
        the numeric backend, evaluating every output at every stage, would
        stop).  With ``log_every == 1`` it is
        :meth:`run_segment`; else each kept row is one call of the step (with
        a matrix graph's C library, of ``rk4_row``: the row's outputs and up
        to :attr:`ROW_STEPS` steps), and the rest of the steps up to the next
        kept row run in the :attr:`QUIET`
        lengths, which return the final state only, so nothing is copied
        for the rows the log drops (on the 7-joint Fig. 2 loop, 6,972
        states, that copying took a fifth of the compiled run).  ``rows(k)``,
        when given, is where the ``k`` kept states are written (the run log's
        reserved rows, :meth:`~admittance.diagrams.runners.RunLog.state_rows`);
        with ``log_every == 1`` the segment's own array is returned.
        """
        n = len(times)
        if n == 0:
            return (np.zeros(0, dtype=int), np.zeros((0, self.engine.nx)),
                    np.zeros((0, self.offsets[-1])), np.array(x0, dtype=float), True)
        if log_every == 1:  # every row is kept: the segments return them all
            _, states, ys, x_end = self.run_segment(x0, float(times[0]), h, n)
            ok = bool(np.isfinite(x_end).all() and np.isfinite(ys).all())
            return np.arange(n), states, ys, x_end, ok
        first = (-first_step) % log_every
        kept = np.unique(np.concatenate([[0], np.arange(first, n, log_every)]))
        bounds = np.append(kept, n)
        if self._step_call is None and self._row_function is None:  # no mapaccum of one
            self._step_call = BufferedFunction(self.step)
        # h, xd and p are the same for every call of this run: written into each
        # function's buffers once, so a call copies only the state and its times
        # (copying xd too was a tenth of a one-step call on the 7-joint loop)
        fixed = (np.array([h], dtype=float), self.discrete_values(), self.p_value)
        prepared: dict[int, BufferedFunction] = {}

        def call(fn: BufferedFunction, x: np.ndarray, t: np.ndarray) -> list[np.ndarray]:
            if id(fn) not in prepared:
                for buffer, value in zip(fn.args[2:5], fixed, strict=True):
                    buffer[:] = value
                prepared[id(fn)] = fn
            fn.args[0][:] = x
            fn.args[1][:len(t)] = t
            if len(fn.args) > 5:  # the logged row's step count
                fn.args[5][0] = len(t)
            fn.evaluate()
            return fn.res

        # the C library's logged row (outputs and the steps to the next row in one
        # call), or the step and quiet runs
        if self._row_call is None and self._row_function is not None:
            self._row_call = BufferedFunction(self._row_function)
        row, most = self._row_call, self.ROW_STEPS
        states = rows(len(kept)) if rows is not None else np.empty((len(kept), self.engine.nx))
        ys = np.empty((len(kept), self.offsets[-1]))
        x = np.asarray(x0, dtype=float)
        for r, (a, b) in enumerate(itertools.pairwise(bounds)):
            states[r] = x
            if row is not None:
                done = min(b, a + most)
                y, x = call(row, x, times[a:done])
            else:
                x, y = call(self._step_call, x, times[a:a + 1])
                done = a + 1
            ys[r] = y
            for k in self.QUIET:
                while b - done >= k:
                    x = call(self.quiet_segment(k), x, times[done:done + k])[0]
                    done += k
        x = np.array(x, dtype=float)  # a copy: the buffers are overwritten by the next call
        # every quiet run ends in the next kept row's state (or the final one)
        ok = bool(np.isfinite(states).all() and np.isfinite(x).all()
                  and np.isfinite(ys).all())
        return kept, states, ys, x, ok

    def output_row(self, t: float, x: np.ndarray, p_value: np.ndarray | None = None
                   ) -> np.ndarray:
        """The flat outputs at ``(t, x)`` (symbolic parameters ``p_value``, default this
        diagram's)."""
        p = self.p_value if p_value is None else p_value
        return np.asarray(self.outputs(t, x, self.discrete_values(), p), dtype=float).ravel()
