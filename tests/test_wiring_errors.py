"""Every wiring mistake gets an error that names the block and the port."""

import numpy as np
import pytest

from admittance.blocks import (
    AlgebraicLoopError,
    BlockDefinitionError,
    BlockError,
    Constant,
    Continuous,
    Function,
    Gain,
    Integrator,
    Sum,
    WiringError,
)
from admittance.diagrams import Diagram


def test_unknown_port_names_block_and_port_and_lists_the_ports():
    d = Diagram()
    d.add(Gain(2.0, name="k"), Integrator(name="i"))
    with pytest.raises(WiringError, match=r"block 'k' has no output port 'yy' \(its outputs: y\)"):
        d.connect("k.yy", "i.u")
    with pytest.raises(WiringError, match="no block 'nope'"):
        d.connect("nope.y", "i.u")
    with pytest.raises(BlockError, match="'k'.*no output port 'z'"):
        d.connect(d["k"].outputs.z, "i.u")


def test_shape_mismatch_names_both_ends_and_both_shapes():
    d = Diagram()
    d.add(Constant([1.0, 2.0], name="c"), Integrator(3, name="i"))
    with pytest.raises(WiringError) as info:
        d.connect("c.y", "i.u")
    msg = str(info.value)
    assert "c.y (shape (2,))" in msg and "i.u (shape (3,))" in msg


def test_unit_mismatch_names_both_ends_and_units():
    d = Diagram()
    d.add(Constant(1.0, unit="N m", name="c"), Integrator(unit_in="rad", name="i"))
    with pytest.raises(WiringError, match=r"c.y \[N m\] to i.u \[rad\]"):
        d.connect("c.y", "i.u")
    d2 = Diagram()  # an unspecified unit is compatible with any
    d2.add(Constant(1.0, name="c"), Integrator(unit_in="rad", name="i"))
    d2.connect("c.y", "i.u")


def test_second_driver_on_one_input_raises():
    d = Diagram()
    d.add(Constant(1.0, name="a"), Constant(2.0, name="b"), Integrator(name="i"))
    d.connect("a.y", "i.u")
    with pytest.raises(WiringError, match=r"input i.u already has a driver \(a.y\).*b.y"):
        d.connect("b.y", "i.u")


def test_wrong_direction_and_foreign_ports():
    d = Diagram()
    a, i = d.add(Constant(1.0, name="a"), Integrator(name="i"))
    with pytest.raises(WiringError, match="i.u is an input port"):
        d.connect(i.inputs.u, a.outputs.y)
    stranger = Integrator(name="stranger")
    with pytest.raises(WiringError, match="stranger.u belongs to 'stranger'.*not in this"):
        d.connect(a.outputs.y, stranger.inputs.u)


def test_unconnected_input_is_reported_at_build_with_the_fixes():
    d = Diagram("open")
    d.add(Integrator(name="i"), Sum("++", name="s"))
    d.connect("s.y", "i.u")
    with pytest.raises(WiringError, match=r"unconnected input\(s\) s.u0, s.u1.*fix_input"):
        d.build()
    with pytest.raises(WiringError, match="s.u0 is not finite"):
        d.fix_input("s.u0", np.nan)
    with pytest.raises(WiringError, match=r"s.u0 has shape \(2,\)"):
        d.fix_input("s.u0", [1.0, 2.0])
    d.fix_input("s.u0", 1.0)
    d.fix_input("s.u1", 2.0)
    d.build()


def test_port_default_counts_as_connected():
    class WithDefault(Function):
        def __init__(self):
            super().__init__("wd")
            self.add_input("u", default=3.0)
            self.add_output("y")

        def output(self, t, u, p, xp):
            return 2.0 * u[0]

    d = Diagram()
    d.add(WithDefault())
    from admittance.diagrams import simulate

    assert simulate(d, 0.01, dt=0.01)["wd.y"][0] == 6.0


def test_duplicate_block_names_raise_and_unnamed_blocks_get_unique_names():
    d = Diagram()
    d.add(Gain(1.0, name="k"))
    with pytest.raises(WiringError, match="duplicate block name 'k'"):
        d.add(Gain(2.0, name="k"))
    g1, g2 = d.add(Gain(1.0), Gain(2.0))
    assert (g1.name, g2.name) == ("gain", "gain_1")
    with pytest.raises(WiringError, match="added twice"):
        d.add(g1)


def test_algebraic_loop_prints_the_whole_chain_and_a_hint():
    d = Diagram("loop")
    d.add(Gain(0.5, name="a"), Gain(0.5, name="b"), Sum("++", name="s"),
          Constant(1.0, name="c"))
    d.connect("c.y", "s.u0")
    d.connect("s.y", "a.u")
    d.connect("a.y", "b.u")
    d.connect("b.y", "s.u1")
    with pytest.raises(AlgebraicLoopError) as info:
        d.build()
    err = info.value
    msg = str(err)
    assert "s.u1 -> s.y" in msg or "s.y -> a.u" in msg
    for port in ("a.u", "a.y", "b.u", "b.y", "s.u1", "s.y"):
        assert port in err.chain
    assert "c.y" not in err.chain and "s.u0" not in err.chain
    assert "Integrator" in msg and "feedthrough=()" in msg
    # the chain is a closed walk: input -> output of one block, output -> input wire
    text = msg.split(": ", 2)[2]
    assert text.count("->") == len(err.chain)


def test_loop_through_an_integrator_is_not_algebraic():
    d = Diagram()
    d.add(Integrator(initial=1.0, name="i"), Gain(-1.0, name="k"))
    d.connect("i.y", "k.u")
    d.connect("k.y", "i.u")
    d.build()


def test_category_mistakes_fail_at_class_definition():
    with pytest.raises(BlockDefinitionError, match="must define derivative"):
        class NoDerivative(Continuous):
            def output(self, t, x, u, p, xp):
                return x

    with pytest.raises(BlockDefinitionError, match="may not define derivative"):
        class StaticWithState(Function):
            def output(self, t, u, p, xp):
                return u[0]

            def derivative(self, t, x, u, p, xp):
                return x

    with pytest.raises(BlockDefinitionError, match=r"must take \(self, t, u, p, xp\)"):
        class WrongArgs(Function):
            def output(self, t, u):
                return u[0]


def test_block_declaration_errors():
    with pytest.raises(BlockError, match="not a valid name"):
        Gain(1.0, name="a.b")
    with pytest.raises(BlockError, match="a source block has no inputs"):
        Constant(1.0).add_input("u")
    with pytest.raises(BlockError, match="port declared twice"):
        Integrator().add_output("y")
    with pytest.raises(BlockError, match=r"initial state has shape \(3,\), expected \(2,\)"):
        Integrator(2, initial=[1.0, 2.0, 3.0])


def test_continuous_block_without_state_is_caught_at_build():
    class Forgetful(Continuous):
        def __init__(self):
            super().__init__("forgetful")
            self.add_output("y", feedthrough=())

        def output(self, t, x, u, p, xp):
            return x

        def derivative(self, t, x, u, p, xp):
            return -x

    d = Diagram()
    d.add(Forgetful())
    with pytest.raises(BlockError, match="'forgetful'.*declare_state"):
        d.build()


def test_wrong_output_shape_at_run_time_names_block_and_port():
    class Liar(Function):
        def __init__(self):
            super().__init__("liar")
            self.add_input("u")
            self.add_output("y", 2)

        def output(self, t, u, p, xp):
            return np.zeros(3)

    from admittance.diagrams import simulate

    d = Diagram()
    d.add(Constant(1.0, name="c"), Liar())
    d.connect("c.y", "liar.u")
    with pytest.raises(BlockError, match=r"block 'liar', port 'y'.*shape \(3,\).*\(2,\)"):
        simulate(d, 0.1)


def test_parameter_and_initial_state_overrides_are_checked():
    from admittance.diagrams import simulate

    d = Diagram()
    d.add(Integrator(name="i"), Constant(1.0, name="c"))
    d.connect("c.y", "i.u")
    res = simulate(d, 1.0, dt=0.1, params={"c.value": 3.0}, initial_state={"i": 1.0})
    assert res["i.y"][-1] == pytest.approx(4.0)
    with pytest.raises(BlockError, match="no parameter 'gain'"):
        simulate(d, 1.0, params={"c.gain": 3.0})
    with pytest.raises(BlockError, match="does not name a block"):
        simulate(d, 1.0, params={"x.value": 3.0})
    with pytest.raises(BlockError, match="initial states given for blocks.*'c'"):
        simulate(d, 1.0, initial_state={"c": 1.0})


def test_parameter_overrides_keep_shape_and_obey_block_rules():
    from admittance.blocks import JointDampingStiffness
    from admittance.diagrams import simulate

    d = Diagram()
    d.add(Gain([1.0, 2.0], name="k"), Constant([1.0, 1.0], name="c"))
    d.connect("c.y", "k.u")
    res = simulate(d, 0.01, dt=0.01, params={"k.k": 3.0})  # a scalar broadcasts
    np.testing.assert_array_equal(res["k.y"][-1], [3.0, 3.0])
    with pytest.raises(BlockError, match=r"block 'k'.*parameter 'k' has shape \(3,\)"):
        simulate(d, 0.01, params={"k.k": [1.0, 2.0, 3.0]})
    with pytest.raises(BlockError, match="non-finite"):
        simulate(d, 0.01, params={"k.k": [np.nan, 1.0]})

    e = Diagram()
    e.add(JointDampingStiffness(0.01, 1.0, q0=[0.3, 0.0], name="env"),
          Constant([0.0, 0.0], name="q"))
    e.connect("q.y", "env.q")
    e.connect("q.y", "env.qd")
    res = simulate(e, 0.01, dt=0.01, params={"env.stiffness": 2.0})  # means 2 I
    np.testing.assert_allclose(res["env.tau_ext"][-1], [-0.6, 0.0])
    with pytest.raises(BlockError, match="'env'.*stiffness"):
        simulate(e, 0.01, params={"env.stiffness": -1.0})
