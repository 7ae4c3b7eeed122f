"""Signal routing: stack signals into a vector, split it, pick entries, switch.

Every block here is static, traceable (written with ``xp``) and feeds every
input through.  Vectors are the row-major flattening of their parts, as in
numpy: a matrix input of :class:`Mux` contributes its rows one after the
other, and :class:`Demux` reshapes a slice the same way.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise
from typing import Any

import numpy as np

from .block import Function, as_shape
from .errors import BlockError
from .validation import finite_scalar, positive_integer

__all__ = ["Demux", "Mux", "Selector", "Switch"]


def _shapes(specs: Sequence[Any], what: str, block: str) -> list[tuple[int, ...]]:
    if not specs:
        raise BlockError(f"give at least one {what} shape, e.g. {what}s (), 2 for a scalar "
                         "and a 2-vector", block=block)
    out = []
    for k, spec in enumerate(specs):
        try:
            out.append(as_shape(spec, f"{what} shape {k}"))
        except (BlockError, TypeError, ValueError):
            raise BlockError(f"parameter '{what}s' entry {k} must be a shape: () for a scalar, "
                             f"n for a vector, (r, c) for a matrix; got {spec!r}",
                             block=block) from None
    return out


def _names(names: Sequence[str] | None, prefix: str, n: int, block: str) -> list[str]:
    if names is None:
        return [f"{prefix}{k}" for k in range(n)]
    names = [names] if isinstance(names, str) else list(names)
    if len(names) != n:
        raise BlockError(f"parameter 'names' has {len(names)} entries for {n} ports",
                         block=block)
    return names


def _size(shape: tuple[int, ...]) -> int:
    return int(np.prod(shape)) if shape else 1


class Mux(Function):
    """Stack scalars, vectors (and matrices, row-major) into one vector ``y``.

    Parameters
    ----------
    *shapes
        One shape per input port ``u0, u1, ...``: ``()`` for a scalar, ``n``
        for an ``n``-vector, ``(r, c)`` for a matrix (flattened row by row).
        ``y`` has the total size.
    names
        Input port names instead of ``u0, u1, ...``.
    unit, name
        Unit of every port, block name.

    Examples
    --------
    >>> from admittance.blocks import Mux, evaluate_block
    >>> m = Mux((), 2)
    >>> m.outputs["y"].shape
    (3,)
    >>> evaluate_block(m, inputs={"u0": 1.0, "u1": [2.0, 3.0]})["y"]
    array([1., 2., 3.])
    """

    def __init__(self, *shapes: Any, names: Sequence[str] | None = None,
                 unit: str | None = None, name: str | None = None):
        super().__init__(name)
        shapes_ = _shapes(shapes, "shape", self.name)
        for key, shape in zip(_names(names, "u", len(shapes_), self.name), shapes_):
            self.add_input(key, shape, unit=unit)
        self.sizes = tuple(_size(s) for s in shapes_)
        self.add_output("y", (sum(self.sizes),), unit=unit, description="stacked inputs")

    def output(self, t, u, p, xp):
        return xp.concatenate([xp.reshape(v, (n,)) for v, n in zip(u, self.sizes)])


class Demux(Function):
    """Split a vector ``u`` into consecutive parts ``y0, y1, ...``; the inverse of :class:`Mux`.

    Parameters
    ----------
    *sizes
        The shape of each output: an int ``n`` for an ``n``-vector, ``()``
        for a scalar, ``(r, c)`` for a matrix (filled row by row).  ``u``
        has the total size.
    names
        Output port names instead of ``y0, y1, ...``.
    unit, name
        Unit of every port, block name.

    Examples
    --------
    >>> from admittance.blocks import Demux, evaluate_block
    >>> ev = evaluate_block(Demux((), 2), inputs={"u": [1.0, 2.0, 3.0]})
    >>> ev["y0"], ev["y1"]
    (array(1.), array([2., 3.]))
    """

    def __init__(self, *sizes: Any, names: Sequence[str] | None = None,
                 unit: str | None = None, name: str | None = None):
        super().__init__(name)
        shapes = _shapes(sizes, "size", self.name)
        self.shapes = tuple(shapes)
        bounds = np.cumsum([0] + [_size(s) for s in shapes]).tolist()
        self.bounds = tuple(pairwise(bounds))
        self.add_input("u", (bounds[-1],), unit=unit, description="vector to split")
        for key, shape in zip(_names(names, "y", len(shapes), self.name), shapes):
            self.add_output(key, shape, unit=unit)

    def output(self, t, u, p, xp):
        (v,) = u
        parts = []
        for shape, (a, b) in zip(self.shapes, self.bounds):
            if shape == ():
                parts.append(v[a])
            elif len(shape) == 1:
                parts.append(v[a:b])
            else:
                parts.append(xp.reshape(v[a:b], shape))
        return parts[0] if len(parts) == 1 else tuple(parts)


class Selector(Function):
    """Pick entries of a vector: ``y = u[indices]``.

    Parameters
    ----------
    indices
        An int (``y`` is a scalar) or a sequence of ints (``y`` a vector of
        that length, in that order, repeats allowed); negative indices count
        from the end, as in Python.
    size
        Length of the input vector ``u``.
    unit, name
        Unit of both ports, block name.

    Examples
    --------
    >>> from admittance.blocks import Selector, evaluate_block
    >>> evaluate_block(Selector([2, 0], size=3), inputs={"u": [1.0, 2.0, 3.0]})["y"]
    array([3., 1.])
    >>> float(evaluate_block(Selector(-1, size=3), inputs={"u": [1.0, 2.0, 3.0]})["y"])
    3.0
    """

    def __init__(self, indices: int | Sequence[int], size: int, *, unit: str | None = None,
                 name: str | None = None):
        super().__init__(name)
        size = positive_integer(size, "size", self.name, reason="the input's length")
        scalar = isinstance(indices, (int, np.integer)) and not isinstance(indices, bool)
        items = [indices] if scalar else indices
        try:
            items = list(items)
        except TypeError:
            raise BlockError(f"parameter 'indices' must be an int or a sequence of ints, got "
                             f"{indices!r}", block=self.name) from None
        if not items:
            raise BlockError("parameter 'indices' is empty: select at least one entry",
                             block=self.name)
        picked = []
        for i in items:
            if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)):
                raise BlockError(f"parameter 'indices' must hold ints, got {i!r}",
                                 block=self.name)
            if not -size <= i < size:
                raise BlockError(f"parameter 'indices' has {i}, out of range for an input of "
                                 f"size {size} (allowed {-size} .. {size - 1})",
                                 block=self.name)
            picked.append(int(i) % size)
        self.indices = tuple(picked)
        self.scalar = scalar
        self.add_input("u", (size,), unit=unit)
        self.add_output("y", () if scalar else (len(picked),), unit=unit,
                        description="selected entries")

    def output(self, t, u, p, xp):
        (v,) = u
        if self.scalar:
            return v[self.indices[0]]
        return v[list(self.indices)]


class Switch(Function):
    """``y = u1 if u2 >= threshold else u3`` (Simulink's switch), with ``xp.where``.

    Parameters
    ----------
    threshold
        The switching level of the control input ``u2``.
    shape
        Shape of the data inputs ``u1``, ``u3`` and of the output.
    control_shape
        Shape of ``u2``: ``()`` (the default: one decision for the whole
        signal) or ``shape`` (elementwise decisions).
    unit, name
        Unit of ``u1``, ``u3`` and ``y``; block name.

    Notes
    -----
    The output jumps when ``u2`` crosses the threshold; a fixed-step solver
    sees the jump at the next stage time, an adaptive one steps finely
    around it.

    Examples
    --------
    >>> from admittance.blocks import Switch, evaluate_block
    >>> s = Switch(0.5)
    >>> float(evaluate_block(s, inputs={"u1": 1.0, "u2": 0.5, "u3": -1.0})["y"])
    1.0
    >>> float(evaluate_block(s, inputs={"u1": 1.0, "u2": 0.4, "u3": -1.0})["y"])
    -1.0
    """

    def __init__(self, threshold: float = 0.0, shape: Any = (), *, control_shape: Any = (),
                 unit: str | None = None, name: str | None = None):
        super().__init__(name)
        threshold = finite_scalar(threshold, "threshold", self.name)
        data = self.add_input("u1", shape, unit=unit, description="passed when u2 >= threshold")
        try:
            control = as_shape(control_shape, "control_shape")
        except (BlockError, TypeError, ValueError):
            control = None
        if control not in ((), data.shape):
            raise BlockError(f"parameter 'control_shape' must be () or the data shape "
                             f"{data.shape}, got {control_shape!r}", block=self.name)
        self.add_input("u2", control, description="control input")
        self.add_input("u3", data.shape, unit=unit, description="passed when u2 < threshold")
        self.add_output("y", data.shape, unit=unit)
        self.add_parameter("threshold", np.asarray(threshold))

    def check_parameter(self, name: str, value: Any) -> Any:
        """``threshold`` must stay a finite real number."""
        if name == "threshold":
            return np.asarray(finite_scalar(value, name, self.name))
        return super().check_parameter(name, value)

    def output(self, t, u, p, xp):
        u1, u2, u3 = u
        return xp.where(u2 >= p.threshold, u1, u3)
