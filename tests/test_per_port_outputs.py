"""Per-port output functions: a split output group never sees inputs not yet evaluated.

A block whose outputs differ in feedthrough is evaluated in several groups
when a loop runs through it.  With only ``output``, the group that comes
first is computed with the other inputs still at their previous values
(zeros at the first evaluation); a block that defines ``output_<port>``
gets that port computed alone, from the inputs it declares.
"""

from __future__ import annotations

import numpy as np
import pytest

from admittance.blocks import (
    BlockDefinitionError,
    BlockError,
    Constant,
    Function,
    SimulationError,
    Sink,
    evaluate_block,
)
from admittance.diagrams import Diagram, simulate


class Solver2(Function, abstract=True):
    """y = 2 b (feeds through from b only); z = A^-1 b (needs A and b)."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.add_input("A", (2, 2))
        self.add_input("b", (2,))
        self.add_output("y", (2,), feedthrough=("b",))
        self.add_output("z", (2,))


class PerPort(Solver2):
    def output_y(self, t, u, p, xp):
        return 2.0 * u[1]

    def output_z(self, t, u, p, xp):
        return xp.linalg.solve(u[0], u[1])


class Whole(Solver2):
    def output(self, t, u, p, xp):
        A, b = u
        return 2.0 * b, xp.linalg.solve(A, b)


class MakeA(Function):
    """A = (1 + |y|^2) I: built from the block's own first output."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.add_input("y", (2,))
        self.add_output("A", (2, 2))

    def output(self, t, u, p, xp):
        (y,) = u
        s = 1.0 + y[0] * y[0] + y[1] * y[1]
        return xp.stack([xp.stack([s, 0.0 * s]), xp.stack([0.0 * s, s])]) if xp is not np \
            else np.eye(2) * s


def loop(block: Solver2) -> Diagram:
    d = Diagram("loop")
    b = d.add(Constant(np.array([1.0, -2.0]), name="b"))
    d.add(block, MakeA(name="make_a"))
    d.connect(b.outputs.y, "div.b")
    d.connect("div.y", "make_a.y")
    d.connect("make_a.A", "div.A")
    return d


def test_the_split_group_calls_the_port_alone():
    res = simulate(loop(PerPort(name="div")), 0.01, dt=0.01)
    b = np.array([1.0, -2.0])
    s = 1.0 + 4.0 * (b @ b)
    np.testing.assert_allclose(res["div.y"][-1], 2 * b, rtol=1e-15)
    np.testing.assert_allclose(res["div.z"][-1], b / s, rtol=1e-15)


def test_without_per_port_functions_the_stale_call_is_named():
    # the old contract: output() with A still zero; the singular solve is reported
    with pytest.raises(SimulationError, match=r"block 'div': output\(\) raised LinAlgError"):
        simulate(loop(Whole(name="div")), 0.01, dt=0.01)


def test_per_port_functions_trace_into_the_compiled_backend():
    numeric = simulate(loop(PerPort(name="div")), 0.05, dt=0.01)
    compiled = simulate(loop(PerPort(name="div")), 0.05, dt=0.01, backend="compiled")
    np.testing.assert_allclose(compiled["div.z"], numeric["div.z"], rtol=1e-14)


def test_a_block_with_only_per_port_functions_has_a_composed_output():
    ev = evaluate_block(PerPort(name="div"), inputs={"A": 2 * np.eye(2), "b": [2.0, 4.0]})
    y, z = ev.outputs["y"], ev.outputs["z"]
    np.testing.assert_allclose(y, [4.0, 8.0])
    np.testing.assert_allclose(z, [1.0, 2.0])


def test_per_port_function_rules_are_checked_when_the_class_is_defined():
    with pytest.raises(BlockDefinitionError, match="must take"):
        class BadSignature(Solver2):
            def output_y(self, t, x, u, p, xp):  # a Function block has no x
                return u[1]
    with pytest.raises(BlockDefinitionError, match="may not define output_u"):
        class NoOutputs(Sink):
            def output_u(self, t, u, p, xp):
                return u[0]


def test_a_missing_per_port_function_names_the_port():
    class OnlyY(Solver2):
        def output_y(self, t, u, p, xp):
            return 2.0 * u[1]

    with pytest.raises(BlockError, match="none for output 'z': define output_z"):
        evaluate_block(OnlyY(name="div"), inputs={"A": np.eye(2), "b": [1.0, 1.0]})
