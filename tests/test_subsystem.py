"""Diagrams inside diagrams: same results as flat, loops seen at port level."""

import numpy as np
import pytest

from admittance.blocks import (
    AlgebraicLoopError,
    Constant,
    Continuous,
    Gain,
    Integrator,
    Logger,
    Sine,
    Sum,
    WiringError,
)
from admittance.diagrams import Diagram, simulate


def pi_controller(name="ctrl"):
    sub = Diagram(name)
    kp, ki, integ, add = sub.add(Gain(3.0, name="kp"), Gain(2.0, name="ki"),
                                 Integrator(name="integ"), Sum("++", name="add"))
    sub.connect(integ.outputs.y, ki.inputs.u)
    sub.connect(kp.outputs.y, add.inputs.u0)
    sub.connect(ki.outputs.y, add.inputs.u1)
    sub.export_input("e", kp.inputs.u, integ.inputs.u)
    sub.export_output("u", add.outputs.y)
    return sub


def plant_blocks(d):
    r, e, plant, k = d.add(Sine(1.0, frequency=0.7, name="r"), Sum("+-", name="e"),
                           Integrator(name="plant"), Gain(-1.0, name="leak"))
    leak_sum = d.add(Sum("++", name="leak_sum"))
    d.connect(r.outputs.y, e.inputs.u0)
    d.connect(plant.outputs.y, e.inputs.u1)
    d.connect(plant.outputs.y, k.inputs.u)
    d.connect(k.outputs.y, leak_sum.inputs.u1)
    d.connect(leak_sum.outputs.y, plant.inputs.u)
    return e, leak_sum


def test_nested_diagram_gives_the_same_result_as_the_flat_one():
    nested = Diagram("nested")
    e, leak_sum = plant_blocks(nested)
    ctrl = nested.add(pi_controller())
    nested.connect(e.outputs.y, ctrl.inputs.e)
    nested.connect(ctrl.outputs.u, leak_sum.inputs.u0)

    flat = Diagram("flat")
    e, leak_sum = plant_blocks(flat)
    kp, ki, integ, add = flat.add(Gain(3.0, name="kp"), Gain(2.0, name="ki"),
                                  Integrator(name="integ"), Sum("++", name="add"))
    flat.connect(integ.outputs.y, ki.inputs.u)
    flat.connect(kp.outputs.y, add.inputs.u0)
    flat.connect(ki.outputs.y, add.inputs.u1)
    flat.connect(e.outputs.y, kp.inputs.u)
    flat.connect(e.outputs.y, integ.inputs.u)
    flat.connect(add.outputs.y, leak_sum.inputs.u0)

    a = simulate(nested, 5.0, dt=1e-3)
    b = simulate(flat, 5.0, dt=1e-3)
    np.testing.assert_array_equal(a["plant.y"], b["plant.y"])
    np.testing.assert_array_equal(a["ctrl.integ.y"], b["integ.y"])
    np.testing.assert_array_equal(a["ctrl.u"], b["add.y"])  # exported output by name


class MixedFeedthrough(Continuous):
    """Leaf block: ``direct = 2 u`` feeds through, ``state`` does not."""

    def __init__(self, name="mixed"):
        super().__init__(name)
        self.add_input("u")
        self.add_output("direct")  # default: depends on u
        self.add_output("state", feedthrough=())
        self.declare_state((), 1.0)

    def output(self, t, x, u, p, xp):
        return 2.0 * u[0], x

    def derivative(self, t, x, u, p, xp):
        return u[0] - x


def mixed_subsystem():
    sub = Diagram("sub")
    g, i = sub.add(Gain(2.0, name="g"), Integrator(initial=1.0, name="i"))
    sub.export_input("u", g.inputs.u, i.inputs.u)
    sub.export_output("direct", g.outputs.y)
    sub.export_output("state", i.outputs.y)
    return sub


@pytest.mark.parametrize("make", [mixed_subsystem, MixedFeedthrough])
def test_mixed_feedthrough_in_a_loop_is_not_a_false_algebraic_loop(make):
    # state -> (gain -1) -> u is a loop through the non-feedthrough output only
    d = Diagram("outer")
    s = d.add(make())
    d.add(Gain(-1.0, name="k"))
    scope = d.add(Logger(name="scope"))
    name = s.name
    d.connect(f"{name}.state", "k.u")
    d.connect("k.y", f"{name}.u")
    d.connect(f"{name}.direct", scope.inputs.u)
    built = d.build()
    res = simulate(built, 1.0, dt=1e-3)
    state = res[f"{name}.state"]
    if make is mixed_subsystem:  # x' = -x
        np.testing.assert_allclose(state, np.exp(-res.t), atol=1e-12)
    else:  # x' = -x - x
        np.testing.assert_allclose(state, np.exp(-2 * res.t), atol=1e-12)
    np.testing.assert_allclose(res["scope.u"], -2.0 * state, atol=1e-15)


@pytest.mark.parametrize("make", [mixed_subsystem, MixedFeedthrough])
def test_true_loop_through_a_subsystem_is_found_with_inner_ports(make):
    d = Diagram("outer")
    s = d.add(make())
    k = d.add(Gain(-1.0, name="k"))
    d.connect(f"{s.name}.direct", k.inputs.u)
    d.connect(k.outputs.y, f"{s.name}.u")
    with pytest.raises(AlgebraicLoopError) as info:
        d.build()
    inner = "sub.g.u" if make is mixed_subsystem else "mixed.u"
    assert inner in info.value.chain and "k.u" in info.value.chain


def test_subsystem_wiring_errors():
    sub = mixed_subsystem()
    d = Diagram("outer")
    d.add(sub)
    with pytest.raises(WiringError, match=r"unconnected input\(s\) sub.u \(drives sub.g.u, "
                                          r"sub.i.u\)"):
        d.build()
    with pytest.raises(WiringError, match="already driven; it cannot also be exported"):
        sub.export_input("again", "g.u")
    with pytest.raises(WiringError, match="has exported inputs"):
        sub.build()
    d.add(Constant(0.5, name="c"))
    d.connect("c.y", "sub.u")
    res = simulate(d, 1.0, dt=0.01)
    np.testing.assert_allclose(res["sub.direct"], 1.0)
    np.testing.assert_allclose(res["sub.i.y"][-1], 1.5, atol=1e-12)


def test_two_levels_of_nesting_and_describe():
    inner = mixed_subsystem()
    middle = Diagram("middle")
    middle.add(inner)
    middle.export_input("u", "sub.u")
    middle.export_output("y", "sub.state")
    outer = Diagram("outer")
    m = outer.add(middle)
    c = outer.add(Constant(1.0, name="c"))
    outer.connect(c.outputs.y, m.inputs.u)
    built = outer.build()
    assert [leaf.name for leaf in built.leaves] == ["middle.sub.g", "middle.sub.i", "c"]
    text = built.describe()
    assert "middle.sub.g" in text and "u <- c.y" in text
    res = simulate(built, 1.0, dt=0.01)
    np.testing.assert_allclose(res["middle.y"][-1], 2.0, atol=1e-12)


def test_a_block_is_split_into_feedthrough_groups_only_when_a_loop_needs_it():
    # not in a loop: one output() call per evaluation
    d = Diagram("open")
    d.add(MixedFeedthrough(), Constant(1.0, name="c"), Logger(name="scope"))
    d.connect("c.y", "mixed.u")
    d.connect("mixed.direct", "scope.u")
    built = d.build()
    assert [(leaf.name, ports) for leaf, ports in built.groups] == [("c", (0,)),
                                                                     ("mixed", (0, 1))]
    # in a loop through its state output: split, and state is evaluated first
    d2 = Diagram("loop")
    d2.add(MixedFeedthrough(), Gain(-1.0, name="k"), Logger(name="scope"))
    d2.connect("mixed.state", "k.u")
    d2.connect("k.y", "mixed.u")
    d2.connect("mixed.direct", "scope.u")
    order = [(leaf.name, ports) for leaf, ports in d2.build().groups]
    assert order == [("mixed", (1,)), ("k", (0,)), ("mixed", (0,))]
