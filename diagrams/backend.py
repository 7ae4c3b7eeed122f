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


def _numeric_keys(built: BuiltDiagram, params: Any) -> tuple[str, ...]:
    """The override keys whose parameters are numeric arrays (they can be symbols)."""
    keys = []
    for key in params or {}:
        block, _, name = key.rpartition(".")
        try:
            default = built.leaf(block).block.params.get(name)
        except KeyError:
            return ()  # an unknown block or parameter: the engine will name it
        if not isinstance(default, np.ndarray):
            return ()
        keys.append(key)
    return tuple(sorted(keys))


def compile_or_warn(built: BuiltDiagram, params: Any, jit: bool, graph: str = "SX", *,
                    symbolic: bool = True) -> CompiledDiagram | None:
    """The compiled diagram, or ``None`` after a :class:`BackendWarning` saying why not.

    The compiled diagram is cached on ``built`` per ``jit``, ``graph`` and
    set of overridden parameters: when every override is a numeric array,
    those parameters are traced as symbols (inputs of the functions and of
    the C code) and the cached diagram is rebound to the values, so a sweep
    over them traces and compiles once.  Other overrides (layers, callables)
    are baked in as constants and not cached; so are all of them with
    ``symbolic=False``, or when a block cannot trace its parameters as symbols.
    """
    cache = built.__dict__.setdefault("_compiled", {})
    keys = _numeric_keys(built, params) if symbolic else ()
    try:
        if not params or (keys and len(keys) == len(params)):
            try:
                if (jit, graph, keys) not in cache:
                    cache[jit, graph, keys] = _compile(built, None, jit, graph, keys)
                compiled = cache[jit, graph, keys]
                return compiled.bound(params) if keys else compiled
            except UntraceableBlockError:
                if not keys:
                    raise  # nothing symbolic to give up: the diagram does not trace
        return _compile(built, params, jit, graph, ())  # the values as constants
    except UntraceableBlockError as exc:
        warnings.warn(f"{exc}; running the numeric backend instead", BackendWarning,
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
