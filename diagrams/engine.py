"""The per-evaluation path of the scheduler: outputs in order, then derivatives.

:class:`Engine` binds a :class:`~admittance.diagrams.build.BuiltDiagram` to
parameter values.  Its evaluation plan (:class:`Plan`) holds one tuple per
output group and one per derivative, precomputed when the engine is made;
the one evaluator, :meth:`Engine.walk`, runs a plan over a flat list of
signal values and builds no dicts, looks up no names and copies no signals.
The same walk runs the hot numeric plan (:meth:`~Engine.outputs`,
:meth:`~Engine.rhs`), the checked plan that validates every value
(:meth:`~Engine.checked_outputs`, :meth:`~Engine.checked_rhs`: the first
evaluation, and diagnosis of a non-finite value) and the tracing plan on
CasADi symbols (:meth:`~Engine.trace`, used by the compiled backend).  A
block method that raises is named, with the time and its inputs, on every
plan.
"""

from __future__ import annotations

from collections.abc import Mapping
from operator import itemgetter
from typing import Any

import casadi as ca
import numpy as np

from admittance.blocks.block import Block
from admittance.blocks.errors import AdmittanceError, BlockError, SimulationError
from admittance.blocks.errors import StopSimulation as _Stop
from admittance.blocks.evaluate import block_parameters, output_tuple

from .build import BuiltDiagram, Leaf

__all__ = ["Engine", "Plan"]

_KIND = {"source": 0, "function": 1, "continuous": 2, "discrete": 3, "hybrid": 4}


def _gatherer(slots: tuple[int, ...]) -> Any:
    if not slots:
        return lambda s: ()
    if len(slots) == 1:
        (i,) = slots
        return lambda s: (s[i],)
    return itemgetter(*slots)


def _numpy_view(value: Any, shape: tuple[int, ...]) -> Any:
    return value.reshape(shape)


def _reshaping(method: Any, shape: tuple[int, ...], with_xd: bool, ravel: bool,
               view: Any = _numpy_view) -> Any:
    """Wrap a method of a block with a matrix-shaped state (rare) to see that shape."""
    if with_xd:
        def call(t, x, xd, u, p, xp):
            out = method(t, view(x, shape), xd, u, p, xp)
            return out.reshape(-1) if ravel else out
    else:
        def call(t, x, u, p, xp):
            out = method(t, view(x, shape), u, p, xp)
            return out.reshape(-1) if ravel else out
    return call


def _is_real(value: Any) -> bool:
    """Whether ``value`` is a real number or an array of them (bools and ints count)."""
    if isinstance(value, float):
        return True
    try:
        return np.asarray(value).dtype.kind in "biuf"
    except Exception:  # an object numpy cannot even look at
        return False


def _describe(value: Any) -> str:
    text = repr(value)
    text = text if len(text) <= 60 else text[:57] + "..."
    kind = type(value).__name__
    if isinstance(value, (np.ndarray, np.generic)):
        kind += f" of dtype {value.dtype}"
    return f"a {kind}: {text}"


def _values(u: tuple, block: Block) -> str:
    return ", ".join(f"{n}={np.array2string(np.asarray(v), precision=6)}"
                     for n, v in zip(block.inputs, u))


class Plan:
    """The evaluation plan of a built diagram in one mode: what :meth:`Engine.walk` runs.

    ``outputs`` has one tuple per output group, in evaluation order,
    ``(kind, method, gather, params, state index, discrete index, store, post,
    group)``; ``derivatives`` one per block with a continuous state, ``(kind,
    method, gather, params, state index, discrete index, target, post,
    leaf)``.  ``post`` is ``None`` on the hot path; the checked plan's
    validates every value, the tracing plan's flattens CasADi values to the
    declared shapes.  ``fail(where, method, t, u, exc)`` turns an exception
    raised by a block method into the error to raise.
    """

    __slots__ = ("derivatives", "fail", "outputs")

    def __init__(self, outputs: list, derivatives: list, fail: Any):
        self.outputs = outputs
        self.derivatives = derivatives
        self.fail = fail


class Engine:
    """Evaluate a built diagram at ``(t, x)`` with the discrete states ``xd``.

    One walker (:meth:`walk`) runs the diagram's evaluation plan in three
    modes: the hot numeric path (:meth:`outputs`, :meth:`rhs`), the checked
    path that validates every value (:meth:`checked_outputs`,
    :meth:`checked_rhs`; for the first evaluation and for diagnosis), and
    tracing into CasADi (:meth:`trace`, used by the compiled backend).

    Parameters
    ----------
    built
        The built diagram.
    params
        Overrides ``{"block.param": value}`` or ``{"block": {"param": value}}``.
    xp
        Array namespace handed to the blocks.
    """

    def __init__(self, built: BuiltDiagram, params: Mapping[str, Any] | None = None,
                 xp: Any = np):
        self.built = built
        self.xp = xp
        overrides = split_overrides(built, params or {})
        self.params = [block_parameters(leaf.block, overrides.get(leaf.name))
                       for leaf in built.leaves]
        _apply_links(built, self.params, overrides)
        # continuous state layout
        self.state_slices: dict[str, slice] = {}
        offset = 0
        index: list[Any] = []
        for leaf in built.leaves:
            b = leaf.block
            if b.category in ("continuous", "hybrid"):
                size = int(np.prod(b.state_shape))
                self.state_slices[leaf.name] = slice(offset, offset + size)
                index.append(offset if b.state_shape == () else slice(offset, offset + size))
                offset += size
            else:
                index.append(None)
        self.nx = offset
        self._index = index
        self.discrete_leaves = [leaf for leaf in built.leaves
                                if leaf.block.category in ("discrete", "hybrid")]
        self._dindex = {leaf.index: k for k, leaf in enumerate(self.discrete_leaves)}
        # Zeros until first computed: an output group split from its block
        # (mixed feedthrough) may be handed inputs not yet evaluated this pass.
        self.signals: list[Any] = [np.zeros(shape) for shape in
                                   built.slot_shapes[: built.n_outputs]] + list(built.constants)
        self.n_out = built.n_outputs
        self.plan = self._plan(self.params, "hot")
        # blocks with zero-crossing events: (leaf, kind, gather, params, state slice, xd index)
        self.crossing_leaves = [leaf for leaf in built.leaves
                                if leaf.block.crossing_directions]
        self._crossing_steps = [
            (leaf, _KIND[leaf.block.category], _gatherer(leaf.input_slots),
             self.params[leaf.index], self.state_slices.get(leaf.name),
             self._dindex.get(leaf.index)) for leaf in self.crossing_leaves]
        self._checked: Plan | None = None
        self._last: tuple[list | None, float | None] = (None, None)
        self.xd: list[np.ndarray] = []
        self.reset_discrete()

    # -- the plan -------------------------------------------------------------
    def _plan(self, params: list, mode: str, view: Any = _numpy_view,
              perturb: dict[int, Any] | None = None) -> Plan:
        """The plan of ``mode`` ("hot", "checked" or "trace") with ``params`` per leaf."""
        built = self.built
        outputs = []
        for g, (leaf, ports) in enumerate(built.groups):
            b = leaf.block
            kind = _KIND[b.category]
            fn = b.output
            names = list(b.outputs)
            # a group split from its block (mixed feedthrough) computes its ports alone
            # when the block has a function per port: no call with stale inputs
            per_port = [b.port_output(names[k]) for k in ports] \
                if len(ports) < len(names) else []
            partial = bool(per_port) and all(f is not None for f in per_port)
            if partial:
                fn = per_port[0] if len(ports) == 1 else _ports_together(per_port)
            if kind in (2, 4) and len(b.state_shape) > 1:
                fn = _reshaping(fn, b.state_shape, kind == 4, False, view)
            if partial and len(ports) == 1:
                store: Any = leaf.output_slots[ports[0]]
            elif partial:
                store = tuple((i, leaf.output_slots[k]) for i, k in enumerate(ports))
            elif len(b.outputs) == 1:
                store = leaf.output_slots[0]
            elif len(ports) == len(b.outputs):
                store = slice(leaf.output_slots[0], leaf.output_slots[-1] + 1)
            else:
                store = tuple((k, leaf.output_slots[k]) for k in ports)
            post = {"hot": None, "checked": self._checked_output,
                    "trace": _traced_output}[mode]
            if post is not None:
                post = _bind_output(post, self, leaf, ports, partial, perturb)
            outputs.append((kind, fn, _gatherer(leaf.input_slots), params[leaf.index],
                            self._index[leaf.index], self._dindex.get(leaf.index), store,
                            post, g))
        derivatives = []
        for leaf in built.leaves:
            b = leaf.block
            if b.category not in ("continuous", "hybrid"):
                continue
            kind = _KIND[b.category]
            fn = b.derivative
            if len(b.state_shape) > 1:
                fn = _reshaping(fn, b.state_shape, kind == 4, mode == "hot", view)
            sl = self._index[leaf.index]
            post = None
            target = sl
            if mode != "hot":
                target = self.state_slices[leaf.name]
                post = _bind_derivative(self._checked_derivative if mode == "checked"
                                        else _traced_derivative, self, leaf)
            derivatives.append((kind, fn, _gatherer(leaf.input_slots), params[leaf.index],
                                sl, self._dindex.get(leaf.index), target, post, leaf.index))
        fail = _traced_failure if mode == "trace" else self._run_failure
        return Plan(outputs, derivatives, fail)

    @property
    def checked_plan(self) -> Plan:
        if self._checked is None:
            self._checked = self._plan(self.params, "checked")
        return self._checked

    # -- the one evaluator ----------------------------------------------------
    def walk(self, plan: Plan, t: Any, x: Any, xd: list, s: list, xp: Any,
             dx: Any = None) -> Any:
        """Evaluate every output group of ``plan`` in order into the signal list ``s``;
        with ``dx`` (an array to fill), also every derivative, and return ``dx``."""
        for kind, fn, gather, p, sl, dk, store, post, g in plan.outputs:
            u = gather(s)
            try:
                if kind == 1:
                    out = fn(t, u, p, xp)
                elif kind == 2:
                    out = fn(t, x[sl], u, p, xp)
                elif kind == 0:
                    out = fn(t, p, xp)
                elif kind == 3:
                    out = fn(t, xd[dk], u, p, xp)
                else:
                    out = fn(t, x[sl], xd[dk], u, p, xp)
            except Exception as exc:
                err = plan.fail(self.built.groups[g][0], "output", t, x, u, exc)
                if err is exc:
                    raise
                raise err from exc
            if post is not None:
                out = post(t, u, out)
            if store.__class__ is tuple:
                for k, slot in store:
                    s[slot] = out[k]
            else:
                s[store] = out
        if dx is None:
            return None
        for kind, fn, gather, p, sl, dk, target, post, li in plan.derivatives:
            u = gather(s)
            try:
                if kind == 2:
                    d = fn(t, x[sl], u, p, xp)
                else:
                    d = fn(t, x[sl], xd[dk], u, p, xp)
            except Exception as exc:
                err = plan.fail(self.built.leaves[li], "derivative", t, x, u, exc)
                if err is exc:
                    raise
                raise err from exc
            if post is not None:
                d = post(t, x, u, d)
            dx[target] = d
        return dx

    # -- hot path -----------------------------------------------------------
    def outputs(self, t: float, x: np.ndarray) -> None:
        """Evaluate every output group in order into ``self.signals``."""
        self.walk(self.plan, t, x, self.xd, self.signals, self.xp)

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        """``dx/dt`` of all continuous states (outputs are evaluated first)."""
        return self.walk(self.plan, t, x, self.xd, self.signals, self.xp, np.empty(self.nx))

    # -- checked path -------------------------------------------------------
    def checked_outputs(self, t: float, x: np.ndarray, last: list | None = None,
                        last_t: float | None = None) -> None:
        """Like :meth:`outputs`, validating the shape and finiteness of every value."""
        self._last = (last, last_t)
        self.walk(self.checked_plan, t, x, self.xd, self.signals, self.xp)

    def checked_rhs(self, t: float, x: np.ndarray, last: list | None = None,
                    last_t: float | None = None) -> np.ndarray:
        """Like :meth:`rhs`, validating every output and derivative."""
        self._last = (last, last_t)
        return self.walk(self.checked_plan, t, x, self.xd, self.signals, self.xp,
                         np.empty(self.nx))

    def _run_failure(self, leaf: Leaf, method: str, t: float, x: Any, u: tuple,
                     exc: Exception) -> Exception:
        if isinstance(exc, AdmittanceError):
            return exc
        state = ""
        if method == "derivative" and leaf.name in self.state_slices:
            xc = np.asarray(x[self.state_slices[leaf.name]])
            state = f"state {np.array2string(xc, precision=8)}, "
        return SimulationError(
            f"block '{leaf.name}': {method}() raised {type(exc).__name__}: {exc} at "
            f"t = {t:.9g} s ({state}inputs: {_values(u, leaf.block) or 'none'})",
            time=t, block=leaf.name)

    def _checked_output(self, leaf: Leaf, ports: tuple[int, ...], partial: bool, t: float,
                        u: tuple, raw: Any) -> Any:
        b = leaf.block
        values = _port_values(b, ports, partial, raw)
        out_ports = list(b.outputs.values())
        last, last_t = self._last
        for k in ports:
            port = out_ports[k]
            value = values[k]
            if isinstance(value, (list, tuple)):
                raise BlockError("output() returned a Python list/tuple for one port; "
                                 "return an array (xp.asarray(...))",
                                 block=leaf.name, port=port.name)
            if not _is_real(value):
                raise BlockError(f"output() returned {_describe(value)} at t = {t:.9g} s; "
                                 "a port carries real numbers: return a float or a "
                                 "float array", block=leaf.name, port=port.name)
            if np.shape(value) != port.shape:
                raise BlockError(f"output() returned shape {np.shape(value)}, the port "
                                 f"declares {port.shape}", block=leaf.name, port=port.name)
            if not np.all(np.isfinite(value)):
                slot = leaf.output_slots[k]
                prev = "" if last is None else (
                    f"; last finite value (t = {last_t:.9g} s): "
                    f"{np.array2string(np.asarray(last[slot]), precision=8)}")
                raise SimulationError(
                    f"non-finite value in output '{port.name}' of block '{leaf.name}' at "
                    f"t = {t:.9g} s: {np.array2string(np.asarray(value), precision=8)}"
                    f"{prev}; the block's inputs were: {_values(u, b) or 'none'}. Check "
                    "the block's math (division by zero, overflow) or, if the "
                    "simulation went unstable, the gains and the step size",
                    time=t, block=leaf.name, port=port.name)
        return _for_store(b, ports, partial, values)

    def _checked_derivative(self, leaf: Leaf, t: float, x: np.ndarray, u: tuple,
                            d: Any) -> np.ndarray:
        b = leaf.block
        if not _is_real(d):
            raise BlockError(f"derivative() returned {_describe(d)} at t = {t:.9g} s; "
                             "return a float array of the state's shape",
                             block=leaf.name, port="state")
        if np.shape(d) != b.state_shape:
            raise BlockError(f"derivative() returned shape {np.shape(d)}, the state is "
                             f"{b.state_shape}", block=leaf.name, port="state")
        if not np.all(np.isfinite(d)):
            xc = x[self.state_slices[leaf.name]].reshape(b.state_shape)
            raise SimulationError(
                f"non-finite derivative of the state of block '{leaf.name}' at "
                f"t = {t:.9g} s: {np.array2string(np.asarray(d), precision=8)}; state "
                f"{np.array2string(xc, precision=8)}, inputs: {_values(u, b) or 'none'}",
                time=t, block=leaf.name, port="state")
        return np.reshape(d, -1)

    # -- tracing --------------------------------------------------------------
    def trace(self, t: Any, x: Any, xd: list, params: list, xp: Any, signals: list,
              dx: Any, view: Any, perturb: Mapping[int, Any] | None = None) -> Any:
        """Run the plan on CasADi symbols; fills ``signals`` (each in its port's shape)
        and the derivative column ``dx``, and returns ``dx``.

        ``xd`` holds each discrete state as a symbol in its declared shape,
        ``params`` the parameters per leaf (symbols where traced so),
        ``signals`` starts as zeros and the constants, and ``view(column,
        shape)`` shows a flat column in a state's shape.  ``perturb`` maps
        output slots to values (symbols) added to the signal right where it
        is computed, so every reader sees ``y + perturbation`` (a
        linearization's input point).  A block method that raises gives
        :class:`~admittance.diagrams.compiled.UntraceableBlockError`.
        """
        plan = self._plan(params, "trace", view, dict(perturb or {}))
        return self.walk(plan, t, x, xd, signals, xp, dx)

    # -- zero crossings -------------------------------------------------------
    def crossings(self, t: float, x: np.ndarray) -> list[np.ndarray]:
        """Each crossing block's event values at ``(t, x)``; the signals must hold the
        outputs at ``(t, x)`` (call :meth:`outputs` first)."""
        s = self.signals
        values = []
        for leaf, kind, gather, p, sl, dk in self._crossing_steps:
            b = leaf.block
            u = gather(s)
            try:
                if kind == 1:  # a function block: the crossing only ends the step
                    g = b.crossing(t, u, p, np)
                elif kind == 3:  # a discrete block: its mode changes there
                    g = b.crossing(t, self.xd[dk], u, p, np)
                else:
                    xc = x[sl].reshape(b.state_shape)
                    g = b.crossing(t, xc, u, p, np) if kind == 2 else \
                        b.crossing(t, xc, self.xd[dk], u, p, np)
            except (AdmittanceError, _Stop):
                raise
            except Exception as exc:
                raise self._run_failure(leaf, "crossing", t, x, u, exc) from exc
            g = np.asarray(g, dtype=float).reshape(-1)
            if g.shape != (len(b.crossing_directions),):
                raise BlockError(f"crossing() returned {g.size} values; the block declares "
                                 f"{len(b.crossing_directions)} zero crossings",
                                 block=leaf.name, port="crossing")
            values.append(g)
        return values

    def apply_crossings(self, t: float, x: np.ndarray, hits: dict[int, tuple[int, ...]]
                        ) -> np.ndarray:
        """Run ``on_crossing`` of the crossing blocks ``hits`` (index into
        :attr:`crossing_leaves` -> the events that crossed) from the outputs at
        ``(t, x)``, all reading the same values; the new state."""
        s = self.signals
        new = []
        for k, which in sorted(hits.items()):
            leaf, kind, gather, p, sl, dk = self._crossing_steps[k]
            b = leaf.block
            if getattr(b, "on_crossing", None) is None:  # located and recorded only
                continue
            xc = None if sl is None else x[sl].reshape(b.state_shape)
            u = gather(s)
            try:
                if kind == 3:
                    xn, xdn = None, b.on_crossing(t, self.xd[dk], u, p, np, which)
                elif kind == 2:
                    xn, xdn = b.on_crossing(t, xc, u, p, np, which), None
                else:
                    res = b.on_crossing(t, xc, self.xd[dk], u, p, np, which)
                    if not (isinstance(res, tuple) and len(res) == 2):
                        raise BlockError("on_crossing() of a hybrid block must return "
                                         "(x, xd)", block=leaf.name)
                    xn, xdn = res
            except (AdmittanceError, _Stop):
                raise
            except Exception as exc:
                raise self._run_failure(leaf, "on_crossing", t, x, u, exc) from exc
            if xn is not None:
                xn = np.asarray(xn, dtype=float)
                if xn.shape != b.state_shape or not np.all(np.isfinite(xn)):
                    raise BlockError(f"on_crossing() at t = {t:.9g} s returned a state "
                                     f"{xn.tolist()}; it must be finite, of shape "
                                     f"{b.state_shape}", block=leaf.name, port="state")
            if xdn is not None:
                xdn = np.asarray(xdn, dtype=float)
                if xdn.shape != b.discrete_shape or not np.all(np.isfinite(xdn)):
                    raise BlockError(f"on_crossing() returned a discrete state "
                                     f"{xdn.tolist()}; it must be finite, of shape "
                                     f"{b.discrete_shape}", block=leaf.name)
            new.append((sl, xn, dk, xdn))
        x = x.copy()
        for sl, xn, dk, xdn in new:  # committed together, as discrete updates are
            if xn is not None:
                x[sl] = xn.reshape(-1)
            if xdn is not None:
                self.xd[dk] = xdn
        return x

    # -- discrete updates -----------------------------------------------------
    def discrete_index(self, leaf: Leaf) -> int:
        return self._dindex[leaf.index]

    def reset_discrete(self, overrides: Mapping[str, Any] | None = None) -> None:
        """Every discrete state back to its block's initial value, then ``overrides``."""
        self.xd = [leaf.block.initial_discrete.copy() for leaf in self.discrete_leaves]
        self.set_discrete(overrides)

    def update(self, t: float, x: np.ndarray, due: list[int]) -> np.ndarray:
        """Run ``update`` of the discrete leaves ``due`` (indices into
        ``discrete_leaves``) from the current signals; commit all together.
        Returns the continuous state, reset where a hybrid block asked."""
        s = self.signals
        new = []
        for k in due:
            leaf = self.discrete_leaves[k]
            b = leaf.block
            u = tuple(s[i] for i in leaf.input_slots)
            p = self.params[leaf.index]
            try:
                if b.category == "discrete":
                    res = (None, b.update(t, self.xd[k], u, p, self.xp))
                else:
                    sl = self.state_slices[leaf.name]
                    res = b.update(t, x[sl].reshape(b.state_shape), self.xd[k], u, p, self.xp)
                    if not (isinstance(res, tuple) and len(res) == 2):
                        raise BlockError("update() of a hybrid block must return "
                                         "(x, xd)", block=leaf.name)
            except BlockError:
                raise
            except Exception as exc:
                raise SimulationError(f"block '{leaf.name}': update() raised "
                                      f"{type(exc).__name__}: {exc} at t = {t:.9g} s",
                                      time=t, block=leaf.name) from exc
            xc, xdn = res
            xdn = np.asarray(xdn, dtype=float)
            if xdn.shape != b.discrete_shape:
                raise BlockError(f"update() returned a discrete state of shape {xdn.shape}, "
                                 f"declared {b.discrete_shape}", block=leaf.name,
                                 port="discrete state")
            if xc is not None:
                xc = np.asarray(xc, dtype=float)
                if xc.shape != b.state_shape:
                    raise BlockError(f"update() returned a state of shape {xc.shape}, "
                                     f"declared {b.state_shape}", block=leaf.name, port="state")
            for value, what in ((xdn, "discrete state"), (xc, "state")):
                if value is not None and not np.all(np.isfinite(value)):
                    raise SimulationError(
                        f"block '{leaf.name}': update() at t = {t:.9g} s returned a "
                        f"non-finite {what}: {value}", time=t, block=leaf.name, port=what)
            new.append((k, xc, xdn))
        if any(xc is not None for _, xc, _ in new):
            x = x.copy()
        for k, xc, xdn in new:
            self.xd[k] = xdn
            if xc is not None:
                x[self.state_slices[self.discrete_leaves[k].name]] = xc.reshape(-1)
        return x

    def initial_state(self, overrides: Mapping[str, Any] | None = None) -> np.ndarray:
        """The flat initial continuous state, with ``{block: value}`` overrides."""
        x0 = np.zeros(self.nx)
        overrides = dict(overrides or {})
        for leaf in self.built.leaves:
            if leaf.name in self.state_slices:
                value = _state_value(overrides.pop(leaf.name, leaf.block.initial_state),
                                     "initial state", leaf.name)
                if value.shape != leaf.block.state_shape:
                    raise BlockError(f"initial state has shape {value.shape}, the state is "
                                     f"{leaf.block.state_shape}", block=leaf.name)
                x0[self.state_slices[leaf.name]] = value.reshape(-1)
        if overrides:
            raise BlockError(f"initial states given for blocks without continuous state or "
                             f"not in the diagram: {sorted(overrides)} (blocks with state: "
                             f"{', '.join(self.state_slices) or 'none'})")
        return x0

    def set_discrete(self, overrides: Mapping[str, Any] | None) -> None:
        for name, value in dict(overrides or {}).items():
            leaf = self.built.leaf(name)
            if leaf not in self.discrete_leaves:
                raise BlockError("has no discrete state", block=name)
            value = _state_value(value, "initial discrete state", name)
            if value.shape != leaf.block.discrete_shape:
                raise BlockError(f"initial discrete state has shape {value.shape}, declared "
                                 f"{leaf.block.discrete_shape}", block=name)
            self.xd[self.discrete_index(leaf)] = value.copy()

    def locate_state(self, i: int) -> str:
        for name, sl in self.state_slices.items():
            if sl.start <= i < sl.stop:
                return f"{name}[{i - sl.start}]"
        return f"state[{i}]"


def _ports_together(functions: list) -> Any:
    """Call the per-port output functions of a split group; their values in port order."""
    def call(*args: Any) -> tuple:
        return tuple(f(*args) for f in functions)
    return call


def _port_values(block: Block, ports: tuple[int, ...], partial: bool, raw: Any) -> dict:
    """The group's raw value as ``{port index: value}``."""
    if partial:
        return dict(zip(ports, raw if len(ports) > 1 else (raw,)))
    return dict(enumerate(output_tuple(block, raw)))


def _for_store(block: Block, ports: tuple[int, ...], partial: bool, values: dict) -> Any:
    """The checked or traced values in the layout the group's store expects."""
    if partial:
        return values[ports[0]] if len(ports) == 1 else tuple(values[k] for k in ports)
    if len(block.outputs) == 1:
        return values[0]
    return tuple(values[k] for k in range(len(block.outputs)))


def _bind_output(post: Any, engine: Engine, leaf: Leaf, ports: tuple[int, ...],
                 partial: bool, perturb: dict[int, Any] | None = None) -> Any:
    if post is _traced_output:
        return lambda t, u, raw: _traced_output(leaf, ports, partial, raw, perturb)
    return lambda t, u, raw: post(leaf, ports, partial, t, u, raw)


def _bind_derivative(post: Any, engine: Engine, leaf: Leaf) -> Any:
    if post is _traced_derivative:
        return lambda t, x, u, d: _traced_derivative(leaf, d)
    return lambda t, x, u, d: post(leaf, t, x, u, d)


def _traced_output(leaf: Leaf, ports: tuple[int, ...], partial: bool, raw: Any,
                   perturb: dict[int, Any] | None = None) -> Any:
    from .compiled import flat_column, port_view  # CasADi-only helpers

    b = leaf.block
    values = _port_values(b, ports, partial, raw)
    outs = list(b.outputs.values())
    for k in ports:
        shape = outs[k].shape
        column = flat_column(values[k], shape, f"output '{outs[k].name}'", leaf.name)
        if perturb and leaf.output_slots[k] in perturb:
            column = column + perturb[leaf.output_slots[k]]
        values[k] = port_view(column, shape)
    return _for_store(b, ports, partial, values)


class TracedDerivative:
    """The derivative column of a trace, collected block by block (pass as ``dx``).

    :meth:`Engine.trace` assigns each block's derivative to its state slice;
    :meth:`column` stacks them.  A stack, not a column of zeros assigned
    slice by slice: CasADi's generated C then writes each piece straight into
    the function's output, where the assignments cleared the column, copied
    each piece into it and copied the column out (three passes over the
    state per evaluation, on the 7-joint Fig. 2 loop 6,972 numbers each).

    Examples
    --------
    >>> import casadi as ca
    >>> dx = TracedDerivative(3)
    >>> dx[slice(1, 3)] = ca.SX([2.0, 3.0])
    >>> dx.column(ca.SX).T
    SX([[0, 2, 3]])
    """

    def __init__(self, n: int):
        self.n = n
        self._pieces: dict[int, tuple[int, Any]] = {}

    def __setitem__(self, where: slice, value: Any) -> None:
        start, stop, step = where.indices(self.n)
        if step != 1:
            raise ValueError(f"a state slice has step 1, got {where}")
        self._pieces[start] = (stop, value)

    def column(self, S: Any) -> Any:
        """The ``n x 1`` column (``S`` is ``casadi.SX`` or ``casadi.MX``): the pieces in
        order, zeros where no block assigned one."""
        parts, at = [], 0
        for start in sorted(self._pieces):
            stop, value = self._pieces[start]
            if start > at:
                parts.append(S.zeros(start - at, 1))
            parts.append(value)
            at = stop
        if at < self.n:
            parts.append(S.zeros(self.n - at, 1))
        return ca.vertcat(*parts) if parts else S.zeros(0, 1)


def _traced_derivative(leaf: Leaf, d: Any) -> Any:
    from .compiled import flat_column

    return flat_column(d, leaf.block.state_shape, "derivative", leaf.name)


def _traced_failure(leaf: Leaf, method: str, t: Any, x: Any, u: tuple,
                    exc: Exception) -> Exception:
    from .compiled import UntraceableBlockError

    if isinstance(exc, UntraceableBlockError):
        return exc
    return UntraceableBlockError(leaf.name, f"{method}() raised {type(exc).__name__}: {exc}")


def _apply_links(built: BuiltDiagram, params: list, overrides: dict[str, dict]) -> None:
    """Derive every linked parameter from its source block's parameters of this run
    (:meth:`~admittance.blocks.block.Block.link_parameter`); refuse an override of a
    linked parameter that disagrees with its source."""
    leaf_of = {id(leaf.block): leaf for leaf in built.leaves}
    for leaf in built.leaves:
        for name, source, names, derive in leaf.block.parameter_links:
            src = leaf_of.get(id(source))
            if src is None:  # the source is not in this diagram: nothing to follow
                continue
            expected = np.asarray(derive(*(params[src.index][k] for k in names)), dtype=float)
            values = params[leaf.index].as_dict()
            if name in overrides.get(leaf.name, {}):
                given = np.asarray(values[name], dtype=float)
                if given.shape != expected.shape or not np.allclose(given, expected,
                                                                    rtol=1e-12, atol=0.0):
                    raise BlockError(
                        f"parameter '{name}' follows {', '.join(names)} of block "
                        f"'{src.name}' ({expected.tolist()} in this run), but is overridden "
                        f"with {given.tolist()}: override only '{src.name}' and it "
                        "carries over", block=leaf.name)
                continue
            values[name] = expected
            params[leaf.index] = type(params[leaf.index])(values)


def _state_value(value: Any, what: str, block: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise BlockError(f"{what} must be a number or a rectangular array of numbers, got "
                         f"{value!r}", block=block) from None
    if not np.all(np.isfinite(arr)):
        raise BlockError(f"{what} has non-finite entries: {arr.tolist()}", block=block)
    return arr


def split_overrides(built: BuiltDiagram, params: Mapping[str, Any]) -> dict[str, dict]:
    """``{"block.param": v}`` or ``{"block": {"param": v}}`` overrides as ``{block: {param: v}}``
    (a key naming no block of the diagram is a BlockError listing the blocks)."""
    names = {leaf.name for leaf in built.leaves}
    out: dict[str, dict] = {}
    for key, value in params.items():
        if not isinstance(key, str):
            raise BlockError(f"parameter override key {key!r} must be a string "
                             "'block.param' (or a block name with a dict of parameters)")
        if key in names and isinstance(value, Mapping):
            out.setdefault(key, {}).update(value)
            continue
        block, dot, name = key.rpartition(".")
        if not dot or block not in names:
            raise BlockError(f"parameter override '{key}' does not name a block of diagram "
                             f"'{built.name}': use 'block.param' (blocks: "
                             f"{', '.join(sorted(names))})")
        out.setdefault(block, {})[name] = value
    return out
