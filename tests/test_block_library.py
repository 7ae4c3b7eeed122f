"""Each basic block alone, through evaluate_block, against its defining formula."""

import control as ct
import numpy as np
import pytest

from admittance.blocks import (
    BlockError,
    Constant,
    Gain,
    Hybrid,
    Integrator,
    LinearSystem,
    Logger,
    Product,
    SampledFunction,
    Saturation,
    Signal,
    Sine,
    Step,
    Sum,
    ZeroOrderHold,
    evaluate_block,
)


def test_constant_step_sine_signal():
    assert evaluate_block(Constant([[1.0, 2.0]]))["y"].shape == (1, 2)
    s = Step(0.5, after=[1.0, 2.0], before=-1.0)
    np.testing.assert_array_equal(evaluate_block(s, t=0.49)["y"], [-1.0, -1.0])
    np.testing.assert_array_equal(evaluate_block(s, t=0.5)["y"], [1.0, 2.0])
    w = Sine(amplitude=[1.0, 2.0], frequency=3.0, phase=0.1, bias=0.5)
    for t in (0.0, 0.7, 2.3):
        np.testing.assert_allclose(evaluate_block(w, t=t)["y"],
                                   0.5 + np.array([1.0, 2.0]) * np.sin(3.0 * t + 0.1),
                                   rtol=0, atol=1e-15)
    sig = Signal(lambda t: np.array([t, t**2]))
    assert sig.outputs["y"].shape == (2,)
    np.testing.assert_array_equal(evaluate_block(sig, t=3.0)["y"], [3.0, 9.0])
    with pytest.raises(BlockError, match="callable"):
        Signal(3.0)


def test_gain_scalar_elementwise_matrix():
    np.testing.assert_array_equal(evaluate_block(Gain(2.0), inputs={"u": 3.0})["y"], 6.0)
    g = Gain([1.0, -1.0])
    np.testing.assert_array_equal(evaluate_block(g, inputs={"u": [2.0, 3.0]})["y"], [2.0, -3.0])
    K = np.array([[1.0, 2.0, 3.0], [0.0, 1.0, 0.0]])
    gm = Gain(K)
    assert gm.inputs["u"].shape == (3,) and gm.outputs["y"].shape == (2,)
    u = np.array([1.0, -1.0, 2.0])
    np.testing.assert_array_equal(evaluate_block(gm, inputs={"u": u})["y"], K @ u)
    ge = Gain(K, matrix=False)  # elementwise on a (2, 3) signal
    np.testing.assert_array_equal(evaluate_block(ge, inputs={"u": np.ones((2, 3))})["y"], K)
    with pytest.raises(BlockError, match="does not broadcast"):
        Gain([1.0, 2.0], shape=3)


def test_sum_and_product():
    s = Sum("+--", shape=2, names=["a", "b", "c"])
    out = evaluate_block(s, inputs={"a": [5.0, 5.0], "b": [1.0, 2.0], "c": [1.0, 1.0]})["y"]
    np.testing.assert_array_equal(out, [3.0, 2.0])
    with pytest.raises(BlockError, match="signs"):
        Sum("+*")
    p = Product("/**")
    assert float(evaluate_block(p, inputs={"u0": 4.0, "u1": 2.0, "u2": 3.0})["y"]) == 1.5
    with pytest.raises(BlockError, match="ops"):
        Product("+")


def test_saturation():
    s = Saturation([-1.0, 0.0], [1.0, 2.0], shape=2)
    np.testing.assert_array_equal(evaluate_block(s, inputs={"u": [5.0, -3.0]})["y"], [1.0, 0.0])
    with pytest.raises(BlockError, match="exceeds"):
        Saturation(1.0, -1.0)


def test_integrator_and_matrix_state():
    i = Integrator((2, 2), initial=np.eye(2))
    ev = evaluate_block(i, inputs={"u": np.ones((2, 2))})
    np.testing.assert_array_equal(ev["y"], np.eye(2))
    np.testing.assert_array_equal(ev.derivative, np.ones((2, 2)))
    from admittance.diagrams import Diagram, simulate

    d = Diagram()
    d.add(i, Constant(np.ones((2, 2)), name="c"))
    d.connect("c.y", i.inputs.u)
    res = simulate(d, 1.0, dt=0.1)
    np.testing.assert_allclose(res[f"{i.name}.y"][-1], np.eye(2) + 1.0)
    assert res.states[i.name].shape == (11, 2, 2)


def test_linear_system_from_matrices_and_from_python_control():
    A, B = np.array([[0.0, 1.0], [-2.0, -3.0]]), np.array([[0.0], [1.0]])
    C, D = np.array([[1.0, 0.0]]), np.array([[0.5]])
    ls = LinearSystem(A, B, C, D, initial=[1.0, 0.0])
    assert ls.outputs["y"].feedthrough is None  # D != 0: feeds through
    ev = evaluate_block(ls, inputs={"u": 2.0})  # SISO: scalar ports (issue 15)
    np.testing.assert_allclose(ev["y"], [1.0 + 1.0])
    np.testing.assert_allclose(ev.derivative, A @ [1.0, 0.0] + B @ [2.0])
    from_ct = LinearSystem(ct.ss(A, B, C, 0 * D))
    assert from_ct.outputs["y"].feedthrough == ()
    with pytest.raises(BlockError, match="discrete-time"):
        LinearSystem(ct.ss(A, B, C, D, 0.1))
    with pytest.raises(BlockError, match=r"B has shape \(3, 1\), expected \(2, 1\)"):
        LinearSystem(A, np.ones((3, 1)), C, D)
    with pytest.raises(BlockError, match="Gain"):
        LinearSystem(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), D)


def test_linear_system_step_response_matches_python_control():
    sys = ct.tf([2.0, 1.0], [1.0, 0.8, 4.0])
    from admittance.diagrams import Diagram, simulate

    d = Diagram()
    d.add(LinearSystem(sys, name="g"), Constant(1.0, name="one"))
    d.connect("one.y", "g.u")
    res = simulate(d, 8.0, dt=1e-3)
    ref = ct.step_response(sys, T=res.t)
    err = np.max(np.abs(res["g.y"] - ref.outputs))
    print(f"LinearSystem step vs control.step_response: {err:.1e}")
    assert err < 1e-9


def test_zero_order_hold_and_sampled_function_declarations():
    z = ZeroOrderHold(0.1, shape=2, offset=0.05, initial=[1.0, 2.0])
    assert z.sampling.period == 0.1 and z.sampling.offset == 0.05
    assert z.outputs["y"].feedthrough == ()
    ev = evaluate_block(z, inputs={"u": [3.0, 4.0]})
    np.testing.assert_array_equal(ev["y"], [1.0, 2.0])  # output is the held state
    np.testing.assert_array_equal(ev.update, [3.0, 4.0])
    f = SampledFunction(lambda t, a, b: a + b, {"a": 2, "b": 2}, 2, period=0.01)
    np.testing.assert_array_equal(
        evaluate_block(f, inputs={"a": [1.0, 2.0], "b": [1.0, 1.0]}).update, [2.0, 3.0])
    with pytest.raises(BlockError, match="period must be positive"):
        ZeroOrderHold(0.0)


def test_logger_has_only_inputs():
    lg = Logger({"q": 2, "tau": (2,)}, units={"q": "rad"})
    assert list(lg.inputs) == ["q", "tau"] and len(lg.outputs) == 0
    assert lg.inputs["q"].unit == "rad"
    with pytest.raises(BlockError, match="sink block has no outputs"):
        lg.add_output("y")


def test_hybrid_update_must_return_a_pair():
    class BadHybrid(Hybrid):
        def __init__(self):
            super().__init__("bad")
            self.add_output("y", feedthrough=())
            self.declare_state((), 0.0)
            self.declare_discrete_state((), 0.0)
            self.declare_sampling(0.1)

        def output(self, t, x, xd, u, p, xp):
            return x

        def derivative(self, t, x, xd, u, p, xp):
            return 1.0 + 0.0 * x

        def update(self, t, x, xd, u, p, xp):
            return xd

    from admittance.diagrams import Diagram, simulate

    d = Diagram()
    d.add(BadHybrid())
    with pytest.raises(Exception, match=r"must return \(x, xd\)"):
        simulate(d, 1.0)


def test_evaluate_block_checks_its_inputs():
    with pytest.raises(BlockError, match="'u'.*not given"):
        evaluate_block(Gain(1.0))
    with pytest.raises(BlockError, match=r"shape \(2,\), the port expects \(\)"):
        evaluate_block(Gain(1.0), inputs={"u": [1.0, 2.0]})
    with pytest.raises(BlockError, match="no input ports"):
        evaluate_block(Gain(1.0), inputs={"u": 1.0, "v": 2.0})
