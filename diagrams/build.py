"""Flatten a diagram, check its wiring, find algebraic loops and fix the evaluation order.

The result, :class:`BuiltDiagram`, is what the scheduler runs: leaf blocks
with qualified names (``"sub.block"``), one signal slot per output port, the
input slots of every block, and the order in which output groups are
evaluated.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from admittance.blocks.block import Block, Port
from admittance.blocks.errors import AlgebraicLoopError, BlockError, WiringError

from .diagram import Diagram

__all__ = ["BuiltDiagram", "Leaf", "build_diagram"]


@dataclass(eq=False)
class Leaf:
    """A leaf block of a flattened diagram."""

    block: Block
    name: str  # qualified: "sub.block"
    index: int
    sources: list[Any] = field(default_factory=list)  # per input: slot ref (see _source_of)
    input_slots: tuple[int, ...] = ()
    output_slots: tuple[int, ...] = ()
    feedthrough: tuple[tuple[int, ...], ...] = ()  # per output: indices of its inputs


@dataclass(eq=False)
class BuiltDiagram:
    """A flattened diagram with a fixed evaluation order (see :func:`build_diagram`).

    Attributes
    ----------
    name : str
        The diagram's name.
    leaves : list of Leaf
        Leaf blocks, in the order they were added (depth first).
    slot_names : list of str
        ``"block.port"`` of each output slot, followed by constant slots.
    constants : list of numpy.ndarray
        Values of the slots after the output slots (fixed inputs, defaults).
    groups : list of (Leaf, tuple of int)
        Evaluation order: each entry evaluates one block's ``output`` and
        keeps the listed output ports (a block whose outputs differ in
        feedthrough is split into several groups).
    aliases : dict
        Extra signal names (exported outputs, sink inputs) -> slot.
    """

    name: str
    leaves: list[Leaf]
    slot_names: list[str]
    slot_shapes: list[tuple[int, ...]]
    constants: list[np.ndarray]
    groups: list[tuple[Leaf, tuple[int, ...]]]
    aliases: dict[str, int]
    diagram: Diagram
    # the traced (compiled) forms of this diagram, by (jit, graph, symbolic keys):
    # filled and read by admittance.diagrams.backend only
    _compiled: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def compiled_cache(self) -> dict:
        """The compiled forms of this diagram kept for reuse (see
        :func:`admittance.diagrams.backend.traced`)."""
        return self._compiled

    @property
    def n_outputs(self) -> int:
        return len(self.slot_names) - len(self.constants)

    def signal_slot(self, name: str) -> int:
        """The slot of a signal name (``"block.port"``, an exported output or a sink input)."""
        if name in self.aliases:
            return self.aliases[name]
        try:
            return self.slot_names.index(name, 0, self.n_outputs)
        except ValueError:
            raise KeyError(f"no signal '{name}' in diagram '{self.name}'") from None

    def leaf(self, name: str) -> Leaf:
        for leaf in self.leaves:
            if leaf.name == name:
                return leaf
        raise KeyError(f"no block '{name}' in diagram '{self.name}'")

    def describe(self) -> str:
        """A table of blocks, their inputs' sources and the evaluation order."""
        lines = [f"diagram '{self.name}': {len(self.leaves)} blocks"]
        for leaf in self.leaves:
            lines.append(f"  {leaf.name} ({type(leaf.block).__name__}, {leaf.block.category})")
            for port, slot in zip(leaf.block.inputs.values(), leaf.input_slots):
                lines.append(f"    {port.name} <- {self.slot_names[slot]}")
        order = ", ".join(
            leaf.name + ("" if len(ports) == len(leaf.block.outputs) else
                         "[" + ",".join(list(leaf.block.outputs)[k] for k in ports) + "]")
            for leaf, ports in self.groups)
        lines.append(f"  evaluation order: {order}")
        return "\n".join(lines)


# -- flattening ---------------------------------------------------------------
def _resolve_output(src: Port, prefix: str) -> tuple[str, str]:
    owner = src.owner
    if isinstance(owner, Diagram):
        inner = owner.exported_outputs()[src.name]
        return _resolve_output(inner, prefix + owner.name + ".")
    return (prefix + owner.name, src.name)


def _source_of(diagram: Diagram, dst: Port, prefix: str, bindings: dict[str, Any]) -> Any:
    """Where an input gets its value: ("out", block, port), ("value", array) or
    ("unconnected", description)."""
    source = diagram.input_source(dst)
    if source is not None:
        kind, what = source
        if kind == "wire":
            return ("out", *_resolve_output(what, prefix))
        if kind == "export":
            return bindings[what]
        return ("value", what)
    if dst.default is not None:
        return ("value", dst.default)
    return ("unconnected", prefix + dst.full_name)


def _flatten(diagram: Diagram, prefix: str, bindings: dict[str, Any], leaves: list[Leaf]) -> None:
    for block in diagram.blocks.values():
        if isinstance(block, Diagram):
            sub = {}
            for name, port in block.inputs.items():
                src = _source_of(diagram, port, prefix, bindings)
                if src[0] == "unconnected":
                    inner = ", ".join(prefix + block.name + "." + p.full_name
                                      for p in block.exported_input_targets(name))
                    src = ("unconnected", f"{prefix}{block.name}.{name} (drives {inner})")
                sub[name] = src
            _flatten(block, prefix + block.name + ".", sub, leaves)
        else:
            leaf = Leaf(block, prefix + block.name, len(leaves))
            leaf.sources = [_source_of(diagram, p, prefix, bindings)
                            for p in block.inputs.values()]
            leaves.append(leaf)


def _check_leaf(leaf: Leaf) -> None:
    b = leaf.block
    if b.category is None:
        raise BlockError("is a plain Block; derive it from Source, Function, Continuous, "
                         "Discrete, Hybrid or Sink", block=leaf.name)
    if b.category in ("continuous", "hybrid") and b.state_shape is None:
        raise BlockError("is a continuous block but declares no state: call "
                         "self.declare_state(shape, initial) in its constructor", block=leaf.name)
    if b.category in ("discrete", "hybrid"):
        if b.discrete_shape is None:
            raise BlockError("declares no discrete state: call "
                             "self.declare_discrete_state(shape, initial)", block=leaf.name)
        if b.sampling.period is None and not b.sampling.times and not b.crossing_directions:
            raise BlockError("has no sample times: call self.declare_sampling(period) or "
                             "declare_sampling(times=[...])", block=leaf.name)
    names = list(b.inputs)
    ft = []
    for port in b.outputs.values():
        if port.feedthrough is None:
            ft.append(tuple(range(len(names))))
            continue
        unknown = [n for n in port.feedthrough if n not in b.inputs]
        if unknown:
            raise BlockError(f"feedthrough names unknown inputs {unknown} (inputs: "
                             f"{', '.join(names) or 'none'})", block=leaf.name, port=port.name)
        ft.append(tuple(sorted(names.index(n) for n in port.feedthrough)))
    leaf.feedthrough = tuple(ft)


# -- loops and order ----------------------------------------------------------
def _find_loop(leaves: list[Leaf], slot_owner: list[tuple[Leaf, int]], n_out: int) -> list[str]:
    """Depth-first search over output slots; returns the port chain of a loop, or []."""

    def deps(slot: int) -> list[tuple[int, int]]:  # (input index, feeding slot)
        leaf, k = slot_owner[slot]
        return [(j, leaf.input_slots[j]) for j in leaf.feedthrough[k]
                if leaf.input_slots[j] < n_out]

    WHITE, GREY, BLACK = 0, 1, 2
    color = [WHITE] * n_out
    for start in range(n_out):
        if color[start] != WHITE:
            continue
        stack = [(start, iter(deps(start)))]
        path: list[tuple[int, int]] = []  # (slot, input index through which we left it)
        color[start] = GREY
        while stack:
            slot, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                color[slot] = BLACK
                stack.pop()
                if path:
                    path.pop()
                continue
            j, dep = nxt
            if color[dep] == GREY:
                cycle = [*path, (slot, j)]
                idx = next(i for i, (s, _) in enumerate(cycle) if s == dep)
                return _chain_text(cycle[idx:], slot_owner)
            if color[dep] == WHITE:
                color[dep] = GREY
                path.append((slot, j))
                stack.append((dep, iter(deps(dep))))
    return []


def _chain_text(cycle: list[tuple[int, int]], slot_owner: list[tuple[Leaf, int]]) -> list[str]:
    # cycle: each output slot, and the input of its block through which it depends
    # on the next slot in the list (the last depends on the first).
    steps = []
    for slot, j in reversed(cycle):
        leaf, k = slot_owner[slot]
        steps.append(f"{leaf.name}.{list(leaf.block.inputs)[j]}")
        steps.append(f"{leaf.name}.{list(leaf.block.outputs)[k]}")
    return steps


def _order_groups(leaves: list[Leaf], slot_owner: list[tuple[Leaf, int]],
                  n_out: int) -> list[tuple[Leaf, tuple[int, ...]]]:
    """Evaluation order of output groups.

    Each block is one group (one ``output`` call per evaluation) unless that
    makes a cycle; then the blocks on the cycle whose outputs differ in
    feedthrough are split into one group per feedthrough set (which costs
    them an extra ``output`` call), until the order exists.  The port-level
    check has already shown that splitting every block would succeed.
    """
    split: set[int] = set()
    while True:
        groups: list[tuple[Leaf, tuple[int, ...]]] = []
        for leaf in leaves:
            if leaf.index in split:
                by_set: dict[tuple[int, ...], list[int]] = {}
                for k, ft in enumerate(leaf.feedthrough):
                    by_set.setdefault(ft, []).append(k)
                groups += [(leaf, tuple(ports)) for ports in by_set.values()]
            elif leaf.feedthrough:
                groups.append((leaf, tuple(range(len(leaf.feedthrough)))))
        group_of_slot = {leaf.output_slots[k]: g for g, (leaf, ports) in enumerate(groups)
                         for k in ports}
        deps = []
        for leaf, ports in groups:
            needed = {leaf.input_slots[j] for k in ports for j in leaf.feedthrough[k]}
            deps.append({group_of_slot[s] for s in needed if s < n_out})
        order, done = [], set()
        progress = True
        while progress:  # stable Kahn: earliest-added ready group first
            progress = False
            for g in range(len(groups)):
                if g not in done and deps[g] - {g} <= done and g not in deps[g]:
                    order.append(g)
                    done.add(g)
                    progress = True
        if len(order) == len(groups):
            return [groups[g] for g in order]
        stuck = {groups[g][0].index for g in range(len(groups)) if g not in done
                 and len(set(groups[g][0].feedthrough)) > 1} - split
        if not stuck:  # pragma: no cover - _find_loop runs first
            raise AlgebraicLoopError("algebraic loop", [])
        split |= stuck


def build_diagram(diagram: Diagram) -> BuiltDiagram:
    """Flatten ``diagram``, check it, and fix the evaluation order.

    Raises
    ------
    WiringError
        An input is unconnected (and has no default or fixed value), or two
        leaf blocks end up with the same qualified name.
    AlgebraicLoopError
        A loop of direct-feedthrough ports; the message prints the chain.
    BlockError
        A block declares no state although its category needs one, or names
        unknown inputs in ``feedthrough``.
    """
    if diagram.inputs:
        raise WiringError(f"diagram '{diagram.name}' has exported inputs "
                          f"({', '.join(diagram.inputs)}); a diagram simulated on its own "
                          "needs every input driven: add a source block inside it, or "
                          "use it as a subsystem of a diagram that drives them")
    leaves: list[Leaf] = []
    _flatten(diagram, "", {}, leaves)
    if not leaves:
        raise WiringError(f"diagram '{diagram.name}' has no blocks")
    by_name: dict[str, Leaf] = {}
    for leaf in leaves:
        if leaf.name in by_name:
            raise WiringError(f"duplicate block name '{leaf.name}' in diagram '{diagram.name}'")
        by_name[leaf.name] = leaf
        _check_leaf(leaf)

    unconnected = [src[1] for leaf in leaves for src in leaf.sources if src[0] == "unconnected"]
    if unconnected:
        raise WiringError(
            f"diagram '{diagram.name}': unconnected input(s) {', '.join(unconnected)}; "
            "connect each to an output, give it a value with diagram.fix_input(port, value), "
            "or declare a default on the port")

    slot_names: list[str] = []
    slot_shapes: list[tuple[int, ...]] = []
    slot_owner: list[tuple[Leaf, int]] = []
    slot_of: dict[tuple[str, str], int] = {}
    for leaf in leaves:
        slots = []
        for k, port in enumerate(leaf.block.outputs.values()):
            slot_of[(leaf.name, port.name)] = len(slot_names)
            slots.append(len(slot_names))
            slot_names.append(f"{leaf.name}.{port.name}")
            slot_shapes.append(port.shape)
            slot_owner.append((leaf, k))
        leaf.output_slots = tuple(slots)
    n_out = len(slot_names)
    constants: list[np.ndarray] = []
    for leaf in leaves:
        slots = []
        for port, src in zip(leaf.block.inputs.values(), leaf.sources):
            if src[0] == "out":
                slots.append(slot_of[(src[1], src[2])])
            else:
                slots.append(len(slot_names))
                slot_names.append(f"<value for {leaf.name}.{port.name}>")
                slot_shapes.append(port.shape)
                constants.append(np.asarray(src[1], dtype=float))
        leaf.input_slots = tuple(slots)

    chain = _find_loop(leaves, slot_owner, n_out)
    if chain:
        text = " -> ".join([*chain, chain[0]])
        raise AlgebraicLoopError(
            f"diagram '{diagram.name}': algebraic loop (each output depends on its block's "
            f"current input): {text}. Break it with a block that has no direct feedthrough "
            "(an Integrator, a ZeroOrderHold, a strictly proper LinearSystem), or declare "
            "feedthrough=() on an output that does not depend on its inputs", chain)

    aliases: dict[str, int] = {}
    _collect_aliases(diagram, "", slot_of, aliases)
    for leaf in leaves:
        if leaf.block.category == "sink":
            for port, slot in zip(leaf.block.inputs.values(), leaf.input_slots):
                aliases[f"{leaf.name}.{port.name}"] = slot
    groups = _order_groups(leaves, slot_owner, n_out)
    return BuiltDiagram(diagram.name, leaves, slot_names, slot_shapes, constants, groups,
                        aliases, diagram)


def _collect_aliases(diagram: Diagram, prefix: str, slot_of: dict, aliases: dict) -> None:
    for name, src in diagram.exported_outputs().items():
        block, port = _resolve_output(src, prefix)
        aliases[prefix + name] = slot_of[(block, port)]
    for block in diagram.blocks.values():
        if isinstance(block, Diagram):
            _collect_aliases(block, prefix + block.name + ".", slot_of, aliases)
