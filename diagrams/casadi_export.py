"""A diagram as a function of time, state, inputs and parameters: in CasADi and in numbers.

:func:`to_casadi` traces a diagram (the same walk as the compiled backend,
:meth:`Engine.trace <admittance.diagrams.Engine.trace>`) into one
:class:`casadi.Function`

``diagram(t, x, u, p) -> (xdot, y)``

for :class:`casadi.Opti`, ``casadi.integrator``, MPC or code generation.

Input points
------------
A diagram run by the scheduler has no free inputs: every input port is
wired, fixed or defaulted.  The inputs ``u`` of the function are *input
points*, as Simulink's linear analysis points: each named signal
``"block.port"`` gets a value added to it right where it is computed, so
every block that reads the signal sees ``y + u``.  An input port with a
fixed value (:meth:`Diagram.fix_input <admittance.diagrams.Diagram.fix_input>`)
or a default can be named too (``"block.input"``): ``u`` is added to that
value.  With ``u = 0`` the function is the diagram itself; to drive a
signal from outside, make it a ``Constant(0)`` (or a fixed zero input) and
name it.

Layout
------
``x`` is the diagram's continuous state (blocks in the order they were
added; :func:`state_names`), ``u`` the input points stacked in the order
given (each flattened row-major), ``p`` the parameters named in
``symbolic`` (``"block.param"``, flattened, stacked in order), ``y`` the
named output signals (default: every output port of every block, in slot
order, as the compiled backend's ``outputs``).  The discrete states of
sampled blocks are held at their current values (the blocks' initial
discrete states, or ``xd=``): they are constants of the function.

Examples
--------
>>> import casadi as ca
>>> from admittance.blocks import Constant, Integrator
>>> from admittance.diagrams import Diagram, to_casadi
>>> d = Diagram("push")
>>> force, mass = d.add(Constant(0.0, name="force"), Integrator(initial=1.0, name="v"))
>>> d.connect("force.y", "v.u")
>>> f = to_casadi(d, ["force.y"], ["v.y"])
>>> f.name_in(), f.name_out()
(['t', 'x', 'u', 'p'], ['xdot', 'y'])
>>> [float(v) for v in f(0.0, 1.0, 2.0, ca.DM.zeros(0, 1))]
[2.0, 1.0]
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from admittance.blocks.errors import BlockError
from admittance.blocks.namespaces import casadi_xp

from .build import BuiltDiagram
from .compiled import UntraceableBlockError, flat_column, port_view
from .diagram import Diagram
from .engine import Engine, Plan, TracedDerivative

__all__ = [
    "DiagramTrace",
    "NumericPoint",
    "SignalPoint",
    "control_label",
    "entry_names",
    "initial_state",
    "resolve_signals",
    "state_names",
    "to_casadi",
]


def built_of(diagram: Diagram | BuiltDiagram) -> BuiltDiagram:
    """The built diagram (building a :class:`Diagram` here)."""
    if isinstance(diagram, BuiltDiagram):
        return diagram
    if isinstance(diagram, Diagram):
        return diagram.build()
    raise TypeError(f"expected a Diagram or a BuiltDiagram, got {type(diagram).__name__}")


def _names(names: str | Sequence[str] | None) -> list[str]:
    if names is None:
        return []
    if isinstance(names, str):
        return [names]
    return [str(n) for n in names]


@dataclass(frozen=True)
class SignalPoint:
    """One named signal of a built diagram: where it lives and what it holds.

    Attributes
    ----------
    name : str
        ``"block.port"`` as given.
    slot : int
        Its signal slot.
    shape : tuple of int
        The port's shape.
    constant : bool
        A fixed value or a default (a constant slot), not a computed output.
    """

    name: str
    slot: int
    shape: tuple[int, ...]
    constant: bool

    @property
    def size(self) -> int:
        """Number of entries (1 for a scalar)."""
        return int(np.prod(self.shape)) if self.shape else 1

    @property
    def entries(self) -> list[str]:
        """The names of the entries: ``name``, ``name[i]`` or ``name[i,j]``."""
        return entry_names(self.name, self.shape)


def entry_names(name: str, shape: tuple[int, ...]) -> list[str]:
    """``name`` for a scalar, ``name[i]`` for a vector, ``name[i,j]`` (row-major) for a matrix.

    Examples
    --------
    >>> entry_names("robot.q", (2,)), entry_names("ref.y", ())
    (['robot.q[0]', 'robot.q[1]'], ['ref.y'])
    """
    if not shape:
        return [name]
    return [name + "[" + ",".join(str(i) for i in idx) + "]"
            for idx in np.ndindex(*shape)]


def control_label(name: str) -> str:
    """A signal name as python-control allows it: ``"."`` becomes ``":"``.

    python-control refuses ``"."`` in input and output names (it separates
    system and signal in ``interconnect``), so ``"ref.y"`` is ``"ref:y"``
    there; state names keep their dots.

    Examples
    --------
    >>> control_label("robot.q[0]")
    'robot:q[0]'
    """
    return name.replace(".", ":")


def resolve_signals(built: BuiltDiagram, names: str | Sequence[str] | None,
                    what: str = "signal") -> list[SignalPoint]:
    """The :class:`SignalPoint` of each name: an output ``"block.port"`` (or an exported
    output or a sink input), or an input port that has a fixed value or a default."""
    points = []
    for name in _names(names):
        key = name.replace(":", ".")
        slot = None
        try:
            slot = built.signal_slot(key)
        except KeyError:
            block, _, port = key.rpartition(".")
            leaf = next((lf for lf in built.leaves if lf.name == block), None)
            if leaf is not None and port in leaf.block.inputs:
                k = list(leaf.block.inputs).index(port)
                slot = leaf.input_slots[k]
                if slot < built.n_outputs:
                    raise BlockError(
                        f"{what} '{name}' is an input port wired to "
                        f"'{built.slot_names[slot]}': name that signal instead") from None
        if slot is None:
            outputs = ", ".join(built.slot_names[: built.n_outputs])
            raise BlockError(f"no {what} '{name}' in diagram '{built.name}': name an "
                             f"output 'block.port' (outputs: {outputs}) or an input port "
                             "with a fixed value") from None
        points.append(SignalPoint(name, slot, tuple(built.slot_shapes[slot]),
                                  slot >= built.n_outputs))
    seen = [p.slot for p in points]
    if len(set(seen)) != len(seen):
        raise BlockError(f"the {what}s {[p.name for p in points]} name one signal twice")
    return points


def state_names(diagram: Diagram | BuiltDiagram) -> list[str]:
    """The names of the entries of the diagram's continuous state, in order.

    ``"<block>.<name>"`` with the names the block declared
    (:meth:`~admittance.blocks.block.Block.declare_state`), ``"<block>.x[i]"``
    for unnamed entries.

    Examples
    --------
    >>> from admittance.blocks import Integrator, Robot
    >>> from admittance.diagrams import Diagram
    >>> d = Diagram()
    >>> _ = d.add(Robot(name="robot"), Integrator(2, name="integ"))
    >>> d.fix_input("robot.tau", [0.0, 0.0]); d.fix_input("robot.tau_ext", [0.0, 0.0])
    >>> d.fix_input("integ.u", [0.0, 0.0])
    >>> state_names(d)
    ['robot.q[0]', 'robot.q[1]', 'robot.qd[0]', 'robot.qd[1]', 'integ.x[0]', 'integ.x[1]']
    """
    built = built_of(diagram)
    return [f"{leaf.name}.{n}" for leaf in built.leaves
            if leaf.block.category in ("continuous", "hybrid")
            for n in leaf.block.state_names]


def initial_state(diagram: Diagram | BuiltDiagram, x: Any = None,
                  params: Mapping[str, Any] | None = None) -> np.ndarray:
    """The diagram's continuous state as one vector: the blocks' initial states, with
    ``x`` overriding them (a dict by block name, or the whole vector).

    Examples
    --------
    >>> from admittance.blocks import Integrator
    >>> from admittance.diagrams import Diagram
    >>> d = Diagram()
    >>> _ = d.add(Integrator(2, initial=[1.0, 2.0], name="i"))
    >>> d.fix_input("i.u", [0.0, 0.0])
    >>> initial_state(d), initial_state(d, {"i": [0.0, 5.0]})
    (array([1., 2.]), array([0., 5.]))
    """
    return _state(Engine(built_of(diagram), params), x)


def _state(engine: Engine, x: Any) -> np.ndarray:
    if x is None or isinstance(x, Mapping):
        return engine.initial_state(x)
    value = np.asarray(x, dtype=float).reshape(-1)
    if value.shape != (engine.nx,):
        raise BlockError(f"the state has {engine.nx} entries ({', '.join(_names_of(engine))}), "
                         f"got {value.size}")
    return value


def _names_of(engine: Engine) -> list[str]:
    return state_names(engine.built)


def _stack(values: list[Any], S: Any) -> Any:
    return ca.vertcat(*values) if values else S.zeros(0, 1)


class DiagramTrace:
    """A built diagram traced on CasADi symbols, with input points (see the module docs).

    Parameters
    ----------
    built
        The built diagram.
    inputs
        Input points (:func:`resolve_signals`).
    params
        Parameter overrides (constants of the trace).
    symbolic
        Numeric parameters ``"block.param"`` traced as the symbols ``p``.
    graph
        ``"SX"`` or ``"MX"``.

    Attributes
    ----------
    t, x, xd, u, p
        The symbols: time, continuous state, stacked discrete states, input
        points, symbolic parameters.
    dx
        ``dx/dt`` as an expression of the symbols.
    signals
        Every slot's value as a flat column.
    engine
        The numeric engine (parameters, initial and discrete states).

    Raises
    ------
    UntraceableBlockError
        A block cannot be evaluated on CasADi symbols.
    """

    def __init__(self, built: BuiltDiagram, inputs: Sequence[SignalPoint] = (), *,
                 params: Mapping[str, Any] | None = None, symbolic: Sequence[str] = (),
                 graph: str = "SX"):
        if graph not in ("SX", "MX"):
            raise ValueError(f"graph must be 'SX' or 'MX', got {graph!r}")
        S = self.S = ca.SX if graph == "SX" else ca.MX
        self.built = built
        self.inputs = list(inputs)
        self.engine = eng = Engine(built, params)
        self.symbolic = tuple(symbolic)
        leaf_params = list(eng.params)
        syms = []
        for key in self.symbolic:
            block, _, pname = key.rpartition(".")
            try:
                leaf = built.leaf(block)
            except KeyError:
                raise BlockError(f"symbolic parameter '{key}': no block '{block}'") from None
            values = leaf_params[leaf.index].as_dict()
            value = values.get(pname)
            if not isinstance(value, np.ndarray):
                raise BlockError(f"parameter '{pname}' is not a numeric array and cannot be "
                                 "a symbol", block=block)
            sym = S.sym(key.replace(".", "_"), value.size)
            syms.append(sym)
            values[pname] = port_view(sym, value.shape)
            leaf_params[leaf.index] = type(leaf_params[leaf.index])(values)
        self.p = _stack(syms, S)
        self.t = S.sym("t")
        self.x = S.sym("x", eng.nx)
        xd_syms = [S.sym(f"xd{k}", int(np.prod(leaf.block.discrete_shape)))
                   for k, leaf in enumerate(eng.discrete_leaves)]
        self.xd = _stack(xd_syms, S)
        u_syms = [S.sym(f"u{k}", pt.size) for k, pt in enumerate(self.inputs)]
        self.u = _stack(u_syms, S)
        shapes = built.slot_shapes
        signals: list[Any] = [port_view(S.zeros(int(np.prod(sh)), 1), sh)
                              for sh in shapes[: built.n_outputs]]
        signals += [port_view(flat_column(c, np.shape(c), "constant", "<diagram>"),
                              np.shape(c)) for c in built.constants]
        perturb = {}
        for pt, sym in zip(self.inputs, u_syms):
            if pt.constant:
                column = flat_column(built.constants[pt.slot - built.n_outputs], pt.shape,
                                     "constant", "<diagram>")
                signals[pt.slot] = port_view(column + sym, pt.shape)
            else:
                perturb[pt.slot] = sym
        xd = [port_view(s, leaf.block.discrete_shape)
              for s, leaf in zip(xd_syms, eng.discrete_leaves)]
        # numpy parameters meeting CasADi symbols make casadi note, once, that it keeps
        # its legacy numpy behaviour; that behaviour is what tracing uses
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")
            dx = eng.trace(self.t, self.x, xd, leaf_params, casadi_xp, signals,
                           TracedDerivative(eng.nx), port_view, perturb).column(S)
        self.dx = ca.densify(dx)
        self.signals = [flat_column(signals[j], shapes[j], "output", "<diagram>")
                        for j in range(len(signals))]

    def outputs(self, points: Sequence[SignalPoint] | None = None) -> Any:
        """The stacked flat values of ``points`` (default: every output slot)."""
        if points is None:
            cols = self.signals[: self.built.n_outputs]
        else:
            cols = [self.signals[pt.slot] for pt in points]
        return ca.densify(_stack(list(cols), self.S))

    def discrete_values(self) -> np.ndarray:
        """The engine's discrete states, stacked as ``xd``."""
        xd = self.engine.xd
        return np.concatenate([np.reshape(v, -1) for v in xd]) if xd else np.zeros(0)

    def parameter_values(self) -> np.ndarray:
        """The values of the symbolic parameters in the engine, stacked as ``p``."""
        if not self.symbolic:
            return np.zeros(0)
        return np.concatenate([
            np.ravel(self.engine.params[self.built.leaf(k.rpartition(".")[0]).index]
                     [k.rpartition(".")[2]]) for k in self.symbolic])


class NumericPoint:
    """The diagram evaluated in numbers with input points: the numeric twin of
    :class:`DiagramTrace` (finite differences, checks of a trace, untraceable diagrams).

    Parameters
    ----------
    built
        The built diagram.
    inputs
        Input points (:func:`resolve_signals`).
    params, xd
        Parameter overrides; discrete states ``{block: value}`` (default initial).

    Examples
    --------
    >>> from admittance.blocks import Constant, Integrator
    >>> from admittance.diagrams import Diagram
    >>> d = Diagram()
    >>> _ = d.add(Constant(1.0, name="c"), Integrator(name="i"))
    >>> d.connect("c.y", "i.u")
    >>> built = d.build()
    >>> point = NumericPoint(built, resolve_signals(built, ["c.y"]))
    >>> dx, y = point.evaluate(0.0, [0.0], [0.5], resolve_signals(built, ["c.y"]))
    >>> dx, y
    (array([1.5]), array([1.5]))
    """

    def __init__(self, built: BuiltDiagram, inputs: Sequence[SignalPoint] = (), *,
                 params: Mapping[str, Any] | None = None,
                 xd: Mapping[str, Any] | None = None):
        self.built = built
        self.inputs = list(inputs)
        self.engine = eng = Engine(built, params)
        eng.reset_discrete(xd)
        self._delta: dict[int, Any] = {}
        self._base = {pt.slot: eng.signals[pt.slot] for pt in self.inputs if pt.constant}
        targets = {pt.slot for pt in self.inputs if not pt.constant}
        outputs = []
        for entry in eng.plan.outputs:
            store = entry[6]
            if isinstance(store, int):
                hits = [(None, store)] if store in targets else []
            elif isinstance(store, slice):
                hits = [(s - store.start, s) for s in range(store.start, store.stop)
                        if s in targets]
            else:
                hits = [(k, s) for k, s in store if s in targets]
            if hits:
                entry = (*entry[:7], self._adder(hits, entry[7]), entry[8])
            outputs.append(entry)
        self.plan = Plan(outputs, eng.plan.derivatives, eng.plan.fail)

    def _adder(self, hits: list[tuple[int | None, int]], post: Any) -> Any:
        delta = self._delta

        def add(t: Any, u: Any, out: Any) -> Any:
            if post is not None:
                out = post(t, u, out)
            for k, slot in hits:
                if k is None:
                    out = out + delta[slot]
                else:
                    out = list(out)
                    out[k] = out[k] + delta[slot]
                    out = tuple(out)
            return out
        return add

    def evaluate(self, t: float, x: Any, u: Any,
                 outputs: Sequence[SignalPoint] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(dx/dt, y)`` at ``(t, x)`` with the input points at ``u`` (stacked); ``y``
        stacks ``outputs`` (default every output slot), flattened."""
        eng = self.engine
        u = np.asarray(u, dtype=float).reshape(-1)
        offset = 0
        for pt in self.inputs:
            value = u[offset:offset + pt.size].reshape(pt.shape)
            offset += pt.size
            if pt.constant:
                eng.signals[pt.slot] = self._base[pt.slot] + value
            else:
                self._delta[pt.slot] = value
        x = np.asarray(x, dtype=float).reshape(-1)
        dx = eng.walk(self.plan, t, x, eng.xd, eng.signals, eng.xp, np.empty(eng.nx))
        slots = range(self.built.n_outputs) if outputs is None else [p.slot for p in outputs]
        y = [np.ravel(np.asarray(eng.signals[s], dtype=float)) for s in slots]
        return np.array(dx, dtype=float), (np.concatenate(y) if y else np.zeros(0))


def _check_trace(f: ca.Function, point: NumericPoint, t: float, x: np.ndarray,
                 xd: np.ndarray, u: np.ndarray, p: np.ndarray,
                 outputs: Sequence[SignalPoint] | None) -> None:
    """Raise :class:`UntraceableBlockError` if the traced ``(dx, y)`` differ from the
    numeric ones (Python math on a symbol traces silently into NaN)."""
    point.engine.checked_rhs(t, x)  # validates every block's values, names a fault
    dx_num, y_num = point.evaluate(t, x, u, outputs)
    dx, y = (np.asarray(v, dtype=float).ravel() for v in f(t, x, xd, u, p))
    for what, a, b in (("derivative", dx, dx_num), ("outputs", y, y_num)):
        if not np.allclose(a, b, rtol=1e-9, atol=1e-12, equal_nan=False):
            i = int(np.argmax(np.nan_to_num(np.abs(a - b), nan=np.inf))) if a.size else 0
            raise UntraceableBlockError(point.built.name, (
                f"its traced {what} differ from the numeric ones at t = {t:g} (entry {i}: "
                f"{a[i]:.12g} traced, {b[i]:.12g} numeric; Python math or float() on a "
                "signal?)"))


def to_casadi(diagram: Diagram | BuiltDiagram, inputs: str | Sequence[str] = (),
              outputs: str | Sequence[str] | None = None, *,
              params: Mapping[str, Any] | None = None, symbolic: Sequence[str] = (),
              xd: Mapping[str, Any] | None = None, graph: str = "SX",
              name: str | None = None) -> ca.Function:
    """The diagram as a CasADi function ``(t, x, u, p) -> (xdot, y)``.

    Parameters
    ----------
    diagram
        A :class:`Diagram` or a :class:`BuiltDiagram`.
    inputs
        Input points: signals ``"block.port"`` (or fixed input ports) to
        which ``u`` is added (see the module documentation).
    outputs
        Signals stacked in ``y``; default every output port, in slot order.
    params
        Parameter overrides, constants of the function.
    symbolic
        Numeric parameters ``"block.param"`` that are the input ``p`` (flat,
        stacked in order) instead of constants.
    xd
        Discrete states ``{block: value}`` to hold (default the initial ones).
    graph
        ``"SX"`` (default) or ``"MX"``.
    name
        The function's name (default the diagram's).

    Returns
    -------
    casadi.Function
        Inputs ``t`` (1), ``x`` (:func:`state_names`), ``u``, ``p``; outputs
        ``xdot`` and ``y``.  It is checked against the numeric engine at
        the initial state.

    Raises
    ------
    UntraceableBlockError
        A block cannot be traced, or its trace differs from the numeric one.

    Examples
    --------
    >>> import numpy as np
    >>> from admittance.blocks import Gain, Integrator
    >>> from admittance.diagrams import Diagram
    >>> d = Diagram("decay")
    >>> _ = d.add(Integrator(initial=1.0, name="x"), Gain(-2.0, name="k"))
    >>> d.connect("x.y", "k.u"); d.connect("k.y", "x.u")
    >>> f = to_casadi(d, symbolic=["k.k"])
    >>> f.size_in(3), float(f(0.0, 1.5, [], -3.0)[0])
    ((1, 1), -4.5)
    """
    built = built_of(diagram)
    ins = resolve_signals(built, inputs, "input")
    outs = None if outputs is None else resolve_signals(built, outputs, "output")
    trace = DiagramTrace(built, ins, params=params, symbolic=symbolic, graph=graph)
    trace.engine.reset_discrete(xd)
    y = trace.outputs(outs)
    full = ca.Function("traced", [trace.t, trace.x, trace.xd, trace.u, trace.p],
                       [trace.dx, y])
    point = NumericPoint(built, ins, params=params, xd=xd)
    xd_value = trace.discrete_values()
    x0 = trace.engine.initial_state()
    _check_trace(full, point, 0.0, x0, xd_value, np.zeros(trace.u.numel()),
                 trace.parameter_values(), outs)
    S = trace.S
    t, x, u, p = S.sym("t"), S.sym("x", trace.x.numel()), S.sym("u", trace.u.numel()), \
        S.sym("p", trace.p.numel())
    dx_out, y_out = full(t, x, ca.DM(xd_value), u, p)
    opts = {"cse": True} if S is ca.SX else {}
    return ca.Function(name or built.name, [t, x, u, p], [dx_out, y_out],
                       ["t", "x", "u", "p"], ["xdot", "y"], opts)
