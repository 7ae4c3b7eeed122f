"""Which compiled diagram a ``simulate(backend="compiled")`` call runs, and its cache.

:func:`compile_or_warn` returns the :class:`~admittance.diagrams.compiled.CompiledDiagram`
for a built diagram, its parameter overrides, ``jit`` and ``graph``, tracing
(and compiling) only what is not cached yet, or ``None`` after a
:class:`~admittance.diagrams.compiled.BackendWarning` when the diagram cannot
be traced.  Numeric-array overrides are traced as symbols and the cached
diagram is rebound to their values (:meth:`CompiledDiagram.bound
<admittance.diagrams.compiled.CompiledDiagram.bound>`), so a sweep over them
traces once and, with ``jit``, compiles one C library.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from .build import BuiltDiagram
from .codegen import CompilerError
from .compiled import BackendWarning, CompiledDiagram, UntraceableBlockError

__all__ = ["compile_or_warn"]


def _numeric_keys(built: BuiltDiagram, params: Any) -> tuple[str, ...] | None:
    """The override keys, sorted, when every overridden parameter is a numeric array
    (so that it can be a symbol); ``None`` otherwise."""
    keys = []
    for key in params or {}:
        block, _, name = key.rpartition(".")
        try:
            default = built.leaf(block).block.params.get(name)
        except KeyError:
            return None  # an unknown block or parameter: the engine will name it
        if not isinstance(default, np.ndarray):
            return None
        keys.append(key)
    return tuple(sorted(keys))


def compile_or_warn(built: BuiltDiagram, params: Any, jit: bool, graph: str = "SX", *,
                    t_start: float = 0.0, initial_state: Any = None,
                    initial_discrete: Any = None) -> CompiledDiagram | None:
    """The compiled diagram, checked at the initial state, or ``None`` after a
    :class:`BackendWarning` saying why not.

    The compiled diagram is cached on ``built`` per ``jit``, ``graph`` and
    set of overridden parameters: when every override is a numeric array,
    those parameters are traced as symbols (inputs of the functions and of
    the C code) and the cached diagram is rebound to the values, so a sweep
    over them traces and compiles once.  Other overrides (layers, callables)
    are baked in as constants and not cached, and so are numeric ones when
    the symbolic trace fails or disagrees with the numeric engine (a block
    that reads a parameter with ``float()``).

    The returned diagram's engine holds the initial discrete states; it is
    checked with :meth:`CompiledDiagram.verify
    <admittance.diagrams.compiled.CompiledDiagram.verify>` at ``t_start``.
    """
    cache = built.__dict__.setdefault("_compiled", {})
    keys = _numeric_keys(built, params)
    reason = None
    for symbolic in ((True, False) if keys else (False,)):
        entry = (jit, graph, keys) if symbolic or not params else None
        try:
            if entry is None:
                compiled = _compile(built, params, jit, graph, ())  # values as constants
            else:
                if entry not in cache:
                    cache[entry] = _compile(built, None, jit, graph, keys or ())
                compiled = cache[entry].bound(params) if params else cache[entry]
            eng = compiled.engine
            eng.xd = [leaf.block.initial_discrete.copy() for leaf in eng.discrete_leaves]
            eng.set_discrete(initial_discrete)
            compiled.verify(t_start, eng.initial_state(initial_state))
            return compiled
        except UntraceableBlockError as exc:
            cache.pop(entry, None)
            reason = exc
    warnings.warn(f"{reason}; running the numeric backend instead", BackendWarning,
                  stacklevel=3)
    return None


def _compile(built: BuiltDiagram, params: Any, jit: bool, graph: str,
             symbolic: tuple[str, ...]) -> CompiledDiagram:
    try:
        return CompiledDiagram(built, params, jit=jit, graph=graph, symbolic=symbolic)
    except CompilerError as exc:
        warnings.warn(f"{exc}; the compiled backend runs in CasADi's virtual machine",
                      BackendWarning, stacklevel=4)
        return CompiledDiagram(built, params, jit=False, graph=graph, symbolic=symbolic)
