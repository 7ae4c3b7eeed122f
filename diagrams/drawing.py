"""A diagram draws itself: Graphviz where ``dot`` exists, matplotlib otherwise.

:func:`to_dot` writes the Graphviz source (blocks as records listing their
ports, wires from output port to input port, subsystems as clusters);
:func:`draw_diagram` renders it with the ``dot`` program when it is on the
``PATH`` and falls back to a layered matplotlib drawing that needs no system
package.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

from .build import BuiltDiagram
from .diagram import Diagram
from .result import atomic_path

__all__ = ["draw_diagram", "to_dot"]

_COLORS = {"source": "#dbeafe", "function": "#f3f4f6", "continuous": "#dcfce7",
           "discrete": "#fef3c7", "hybrid": "#fde68a", "sink": "#fce7f3"}


def _built(diagram: Diagram | BuiltDiagram) -> BuiltDiagram:
    return diagram if isinstance(diagram, BuiltDiagram) else diagram.build()


def _wires(built: BuiltDiagram) -> list[tuple[int, str, int, str]]:
    """(source leaf, output port, destination leaf, input port) of every wire."""
    owner = {}
    for leaf in built.leaves:
        for port, slot in zip(leaf.block.outputs, leaf.output_slots):
            owner[slot] = (leaf.index, port)
    wires = []
    for leaf in built.leaves:
        for port, slot in zip(leaf.block.inputs, leaf.input_slots):
            if slot in owner:
                wires.append((*owner[slot], leaf.index, port))
    return wires


def _dot_id(name: str) -> str:
    return '"' + name.replace('"', "") + '"'


def to_dot(diagram: Diagram | BuiltDiagram) -> str:
    """The Graphviz DOT source of a diagram.

    Examples
    --------
    >>> from admittance.blocks import Gain, Integrator
    >>> from admittance.diagrams import Diagram, to_dot
    >>> d = Diagram("loop")
    >>> _ = d.add(Integrator(initial=1.0, name="x"), Gain(-1.0, name="k"))
    >>> d.connect("x.y", "k.u"); d.connect("k.y", "x.u")
    >>> print(to_dot(d).splitlines()[0])
    digraph "loop" {
    """
    built = _built(diagram)
    lines = [f"digraph {_dot_id(built.name)} {{", "  rankdir=LR;",
             '  node [shape=record, style="rounded,filled", fontname="Helvetica", '
             "fontsize=10];", '  edge [fontname="Helvetica", fontsize=8];']
    clusters: dict[str, list[str]] = {}
    for leaf in built.leaves:
        b = leaf.block
        ins = "|".join(f"<i_{p}> {p}" for p in b.inputs) or " "
        outs = "|".join(f"<o_{p}> {p}" for p in b.outputs) or " "
        label = f"{{{{{ins}}}|{leaf.name.rsplit('.', 1)[-1]}\\n{type(b).__name__}|{{{outs}}}}}"
        node = (f"  {_dot_id(leaf.name)} [label=\"{label}\", "
                f"fillcolor=\"{_COLORS.get(b.category, '#ffffff')}\"];")
        prefix = leaf.name.rpartition(".")[0]
        clusters.setdefault(prefix, []).append(node)
    for prefix, nodes in clusters.items():
        if prefix:
            lines.append(f"  subgraph {_dot_id('cluster_' + prefix)} {{")
            lines.append(f"    label={_dot_id(prefix)}; style=dashed;")
            lines.extend("  " + n for n in nodes)
            lines.append("  }")
        else:
            lines.extend(nodes)
    for src, out, dst, inp in _wires(built):
        a, b = built.leaves[src].name, built.leaves[dst].name
        lines.append(f"  {_dot_id(a)}:o_{out}:e -> {_dot_id(b)}:i_{inp}:w;")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _layers(built: BuiltDiagram) -> tuple[list[int], set[tuple[int, int]]]:
    """Column of each block (longest path from the sources, feedback edges removed)."""
    n = len(built.leaves)
    succ: dict[int, list[int]] = {i: [] for i in range(n)}
    for src, _, dst, _ in _wires(built):
        if dst not in succ[src]:
            succ[src].append(dst)
    back: set[tuple[int, int]] = set()
    state = [0] * n  # 0 new, 1 on stack, 2 done

    def visit(v: int) -> None:
        state[v] = 1
        for w in succ[v]:
            if state[w] == 1:
                back.add((v, w))
            elif state[w] == 0:
                visit(w)
        state[v] = 2

    for v in range(n):
        if state[v] == 0:
            visit(v)
    layer = [0] * n
    for _ in range(n):  # relax n times: longest path in a DAG of n nodes
        for v in range(n):
            for w in succ[v]:
                if (v, w) not in back and layer[w] < layer[v] + 1:
                    layer[w] = layer[v] + 1
    return layer, back


def _matplotlib_figure(built: BuiltDiagram) -> Any:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyBboxPatch

    layer, back = _layers(built)
    columns: dict[int, list[int]] = {}
    for i, c in enumerate(layer):
        columns.setdefault(c, []).append(i)
    pos = {}
    for c, members in columns.items():
        for r, i in enumerate(members):
            pos[i] = (3.2 * c, -1.6 * r - 0.8 * (c % 2))
    width = max(6.0, 2.4 * (max(columns) + 1))
    height = max(3.0, 1.3 * max(len(m) for m in columns.values()) + 1)
    fig, ax = plt.subplots(figsize=(width, height))
    for i, (x, y) in pos.items():
        leaf = built.leaves[i]
        ax.add_patch(FancyBboxPatch((x - 1.1, y - 0.45), 2.2, 0.9,
                                    boxstyle="round,pad=0.05",
                                    facecolor=_COLORS.get(leaf.block.category, "white"),
                                    edgecolor="#374151"))
        ax.text(x, y + 0.12, leaf.name, ha="center", va="center", fontsize=9, weight="bold")
        ax.text(x, y - 0.2, type(leaf.block).__name__, ha="center", va="center", fontsize=7)
    labels: dict[tuple[int, int], list[str]] = {}
    for src, out, dst, inp in _wires(built):  # one arrow per pair of blocks
        labels.setdefault((src, dst), []).append(out if out == inp else f"{out}\u2192{inp}")
    for (src, dst), names in labels.items():
        (x0, y0), (x1, y1) = pos[src], pos[dst]
        feedback = (src, dst) in back or x1 <= x0
        ax.annotate("", xy=(x1 - 1.1, y1), xytext=(x0 + 1.1, y0),
                    arrowprops=dict(arrowstyle="->", color="#b91c1c" if feedback else "#374151",
                                    lw=0.9, shrinkA=2, shrinkB=2,
                                    connectionstyle="arc3,rad=-0.35" if feedback
                                    else "arc3,rad=0.0"))
        fx = 0.5 if feedback else 0.3
        ax.text(x0 + fx * (x1 - x0), y0 + fx * (y1 - y0) + (0.45 if feedback else 0.1),
                ", ".join(names), fontsize=6, ha="center", color="#4b5563")
    xs = [p[0] for p in pos.values()]
    ys = [p[1] for p in pos.values()]
    ax.set_xlim(min(xs) - 1.6, max(xs) + 1.6)
    ax.set_ylim(min(ys) - 1.4, max(ys) + 1.4)
    ax.set_axis_off()
    ax.set_title(f"diagram '{built.name}'", fontsize=10)
    fig.tight_layout()
    return fig


def _draw_matplotlib(built: BuiltDiagram, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig = _matplotlib_figure(built)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png")
    plt.close(fig)


def _render_matplotlib(built: BuiltDiagram, fmt: str) -> bytes:
    import io

    import matplotlib.pyplot as plt

    fig = _matplotlib_figure(built)
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110, format=fmt)
    plt.close(fig)
    return buf.getvalue()


def draw_diagram(diagram: Diagram | BuiltDiagram, path: str | os.PathLike | None = None, *,
                 engine: str = "auto", format: str = "svg") -> Any:
    """Draw a diagram into ``path`` (``.png`` or ``.svg``), or return the drawing.

    Parameters
    ----------
    diagram
        The diagram (it is built, so wiring errors surface here).
    path
        Output file; written atomically.  Without it nothing is written and
        the drawing is returned: SVG text for ``format="svg"`` (what a
        notebook displays with ``IPython.display.SVG``), PNG bytes for
        ``format="png"``.
    engine
        ``"graphviz"`` (needs the ``dot`` program), ``"matplotlib"`` (no system
        package) or ``"auto"``: Graphviz when ``dot`` is found, else matplotlib.
        Graphviz lays a diagram out much more readably (signal flow left to
        right, feedback routed around the blocks, labels beside their wires);
        the built-in matplotlib layout is a fallback.
    format
        ``"svg"`` or ``"png"``, when ``path`` is not given.

    Returns
    -------
    str or bytes
        With ``path``: the engine used (``"graphviz"`` or ``"matplotlib"``).
        Without: the drawing (SVG text or PNG bytes).

    Examples
    --------
    >>> from admittance.diagrams.fig2 import fig2_diagram
    >>> svg = draw_diagram(fig2_diagram(inner_loop="computed_torque"))
    >>> "<svg" in svg
    True
    """
    built = _built(diagram)
    if engine not in ("auto", "graphviz", "matplotlib"):
        raise ValueError(f"engine must be 'auto', 'graphviz' or 'matplotlib', got {engine!r}")
    dot = shutil.which("dot")
    if engine == "graphviz" and dot is None:
        raise RuntimeError("the Graphviz 'dot' program is not on the PATH; install graphviz "
                           "or use engine='matplotlib'")
    if path is None:
        if format not in ("svg", "png"):
            raise ValueError(f"format must be 'svg' or 'png', got {format!r}")
        if engine in ("auto", "graphviz") and dot is not None:
            data = subprocess.run([dot, f"-T{format}"], input=to_dot(built).encode(),
                                  check=True, capture_output=True, timeout=60).stdout
        else:
            data = _render_matplotlib(built, format)
        return data.decode() if format == "svg" else data
    path = Path(path)
    if engine in ("auto", "graphviz") and dot is not None:
        fmt = path.suffix.lstrip(".") or "png"
        with atomic_path(path) as tmp:
            subprocess.run([dot, f"-T{fmt}", "-o", str(tmp)], input=to_dot(built), text=True,
                           check=True, capture_output=True, timeout=60)
        return "graphviz"
    _draw_matplotlib(built, path)
    return "matplotlib"

