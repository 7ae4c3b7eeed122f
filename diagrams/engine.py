"""The per-evaluation path of the scheduler: outputs in order, then derivatives.

:class:`Engine` binds a :class:`~admittance.diagrams.build.BuiltDiagram` to
parameter values and an array namespace.  Its hot methods (:meth:`outputs`,
:meth:`rhs`) walk precomputed tuples and a flat list of signal values; they
build no dicts, look up no names and copy no signals.  The ``checked_*``
methods do the same work with every value validated, for the first
evaluation and for diagnosing a non-finite value.
"""

from __future__ import annotations

from collections.abc import Mapping
from operator import itemgetter
from typing import Any

import numpy as np

from admittance.blocks.block import Block
from admittance.blocks.errors import BlockError, SimulationError
from admittance.blocks.evaluate import block_parameters, call_output, output_tuple

from .build import BuiltDiagram, Leaf

__all__ = ["Engine"]

_KIND = {"source": 0, "function": 1, "continuous": 2, "discrete": 3, "hybrid": 4}


def _gatherer(slots: tuple[int, ...]) -> Any:
    if not slots:
        return lambda s: ()
    if len(slots) == 1:
        (i,) = slots
        return lambda s: (s[i],)
    return itemgetter(*slots)


def _reshaping(method: Any, shape: tuple[int, ...], with_xd: bool, ravel: bool) -> Any:
    """Wrap a method of a block with a matrix-shaped state (rare) to see that shape."""
    if with_xd:
        def call(t, x, xd, u, p, xp):
            out = method(t, x.reshape(shape), xd, u, p, xp)
            return out.reshape(-1) if ravel else out
    else:
        def call(t, x, u, p, xp):
            out = method(t, x.reshape(shape), u, p, xp)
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


class Engine:
    """Evaluate a built diagram at ``(t, x)`` with the discrete states ``xd``.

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
        overrides = _split_overrides(built, params or {})
        self.params = [block_parameters(leaf.block, overrides.get(leaf.name))
                       for leaf in built.leaves]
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
        self.discrete_leaves = [leaf for leaf in built.leaves
                                if leaf.block.category in ("discrete", "hybrid")]
        dindex = {leaf.index: k for k, leaf in enumerate(self.discrete_leaves)}
        # Zeros until first computed: an output group split from its block
        # (mixed feedthrough) may be handed inputs not yet evaluated this pass.
        self.signals: list[Any] = [np.zeros(shape) for shape in
                                   built.slot_shapes[: built.n_outputs]] + list(built.constants)
        self.n_out = built.n_outputs

        # one tuple per output group, in evaluation order
        self._steps = []
        for leaf, ports in built.groups:
            b = leaf.block
            kind = _KIND[b.category]
            fn = b.output
            if kind in (2, 4) and len(b.state_shape) > 1:
                fn = _reshaping(fn, b.state_shape, kind == 4, False)
            if len(b.outputs) == 1:
                store: Any = leaf.output_slots[0]
            elif len(ports) == len(b.outputs):
                store = slice(leaf.output_slots[0], leaf.output_slots[-1] + 1)
            else:
                store = tuple((k, leaf.output_slots[k]) for k in ports)
            self._steps.append((kind, fn, _gatherer(leaf.input_slots),
                                self.params[leaf.index], index[leaf.index],
                                dindex.get(leaf.index), store))
        self._dsteps = []
        for leaf in built.leaves:
            b = leaf.block
            if b.category in ("continuous", "hybrid"):
                kind = _KIND[b.category]
                fn = b.derivative
                if len(b.state_shape) > 1:
                    fn = _reshaping(fn, b.state_shape, kind == 4, True)
                self._dsteps.append((kind, fn, _gatherer(leaf.input_slots),
                                     self.params[leaf.index], index[leaf.index],
                                     dindex.get(leaf.index)))
        self._index = index
        self.xd: list[np.ndarray] = [leaf.block.initial_discrete.copy()
                                     for leaf in self.discrete_leaves]

    # -- hot path -----------------------------------------------------------
    def outputs(self, t: float, x: np.ndarray) -> None:
        """Evaluate every output group in order into ``self.signals``."""
        s = self.signals
        xd = self.xd
        xp = self.xp
        for kind, fn, gather, p, sl, dk, store in self._steps:
            if kind == 1:
                out = fn(t, gather(s), p, xp)
            elif kind == 2:
                out = fn(t, x[sl], gather(s), p, xp)
            elif kind == 0:
                out = fn(t, p, xp)
            elif kind == 3:
                out = fn(t, xd[dk], gather(s), p, xp)
            else:
                out = fn(t, x[sl], xd[dk], gather(s), p, xp)
            if store.__class__ is tuple:
                for k, slot in store:
                    s[slot] = out[k]
            else:
                s[store] = out

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        """``dx/dt`` of all continuous states (outputs are evaluated first)."""
        self.outputs(t, x)
        s = self.signals
        xd = self.xd
        xp = self.xp
        dx = np.empty(self.nx)
        for kind, fn, gather, p, sl, dk in self._dsteps:
            if kind == 2:
                dx[sl] = fn(t, x[sl], gather(s), p, xp)
            else:
                dx[sl] = fn(t, x[sl], xd[dk], gather(s), p, xp)
        return dx

    # -- checked path -------------------------------------------------------
    def checked_outputs(self, t: float, x: np.ndarray, last: list | None = None,
                        last_t: float | None = None) -> None:
        """Like :meth:`outputs`, validating the shape and finiteness of every value."""
        s = self.signals
        for (leaf, ports), step in zip(self.built.groups, self._steps):
            b = leaf.block
            u = step[2](s)
            xc = None if step[4] is None else x[step[4]]
            if xc is not None and len(b.state_shape) > 1:
                xc = xc.reshape(b.state_shape)
            xd = None if step[5] is None else self.xd[step[5]]
            try:
                raw = call_output(b, t, xc, xd, u, step[3], self.xp)
                values = output_tuple(b, raw)
            except BlockError:
                raise
            except Exception as exc:
                raise SimulationError(
                    f"block '{leaf.name}': output() raised {type(exc).__name__}: {exc} "
                    f"at t = {t:.9g} s (inputs: {_values(u, b) or 'none'})",
                    time=t, block=leaf.name) from exc
            for k in ports:
                port = list(b.outputs.values())[k]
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
                s[leaf.output_slots[k]] = value

    def checked_rhs(self, t: float, x: np.ndarray, last: list | None = None,
                    last_t: float | None = None) -> np.ndarray:
        """Like :meth:`rhs`, validating every output and derivative."""
        self.checked_outputs(t, x, last, last_t)
        dx = np.empty(self.nx)
        s = self.signals
        for leaf in self.built.leaves:
            b = leaf.block
            if b.category not in ("continuous", "hybrid"):
                continue
            sl = self.state_slices[leaf.name]
            u = tuple(s[i] for i in leaf.input_slots)
            xc = x[sl].reshape(b.state_shape)
            p = self.params[leaf.index]
            try:
                if b.category == "continuous":
                    d = b.derivative(t, xc, u, p, self.xp)
                else:
                    d = b.derivative(t, xc, self.xd[self.discrete_index(leaf)], u, p, self.xp)
            except BlockError:
                raise
            except Exception as exc:
                raise SimulationError(
                    f"block '{leaf.name}': derivative() raised {type(exc).__name__}: {exc} "
                    f"at t = {t:.9g} s (state {np.array2string(xc, precision=8)}, inputs: "
                    f"{_values(u, b) or 'none'})", time=t, block=leaf.name) from exc
            if not _is_real(d):
                raise BlockError(f"derivative() returned {_describe(d)} at t = {t:.9g} s; "
                                 "return a float array of the state's shape",
                                 block=leaf.name, port="state")
            if np.shape(d) != b.state_shape:
                raise BlockError(f"derivative() returned shape {np.shape(d)}, the state is "
                                 f"{b.state_shape}", block=leaf.name, port="state")
            if not np.all(np.isfinite(d)):
                raise SimulationError(
                    f"non-finite derivative of the state of block '{leaf.name}' at "
                    f"t = {t:.9g} s: {np.array2string(np.asarray(d), precision=8)}; state "
                    f"{np.array2string(xc, precision=8)}, inputs: {_values(u, b) or 'none'}",
                    time=t, block=leaf.name, port="state")
            dx[sl] = np.reshape(d, -1)
        return dx

    # -- discrete updates -----------------------------------------------------
    def discrete_index(self, leaf: Leaf) -> int:
        return next(k for k, d in enumerate(self.discrete_leaves) if d is leaf)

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
                value = overrides.pop(leaf.name, leaf.block.initial_state)
                value = np.asarray(value, dtype=float)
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
            value = np.asarray(value, dtype=float)
            if value.shape != leaf.block.discrete_shape:
                raise BlockError(f"initial discrete state has shape {value.shape}, declared "
                                 f"{leaf.block.discrete_shape}", block=name)
            self.xd[self.discrete_index(leaf)] = value.copy()

    def locate_state(self, i: int) -> str:
        for name, sl in self.state_slices.items():
            if sl.start <= i < sl.stop:
                return f"{name}[{i - sl.start}]"
        return f"state[{i}]"


def _split_overrides(built: BuiltDiagram, params: Mapping[str, Any]) -> dict[str, dict]:
    names = {leaf.name for leaf in built.leaves}
    out: dict[str, dict] = {}
    for key, value in params.items():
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
