"""python-control both ways (issue 15): its systems as blocks with their names, a diagram as
a NonlinearIOSystem, plant matrices from a StateSpace, SISO ports scalar."""

import control as ct
import numpy as np
import pytest

from admittance.analysis.lqr import policy_cost, solve_lqr
from admittance.blocks import (
    BlockError,
    Constant,
    Gain,
    LinearSystem,
    Signal,
    Sine,
    Step,
    Sum,
    WiringError,
    evaluate_block,
)
from admittance.blocks.state_space import (
    DiscreteIOSystem,
    DiscreteLinearSystem,
    IOSystem,
    StaticIOSystem,
    control_block,
)
from admittance.diagrams import (
    Diagram,
    as_iosystem,
    find_operating_point,
    initial_state,
    linearize,
    simulate,
)
from admittance.diagrams.compiled import BackendWarning

# -- python-control systems as blocks -------------------------------------------------------


def test_added_systems_keep_their_names_and_siso_ports_are_scalar():
    d = Diagram("names")
    plant = d.add(ct.tf([2], [1, 3, 2], inputs="force", outputs="pos", name="plant"))
    assert isinstance(plant, LinearSystem) and d["plant"] is plant
    assert list(plant.inputs) == ["force"] and list(plant.outputs) == ["pos"]
    assert plant.inputs["force"].shape == () and plant.outputs["pos"].shape == ()
    assert plant.outputs["pos"].feedthrough == ()
    siso = d.add(ct.tf([1], [1, 1]))                       # python-control's default names
    assert list(siso.inputs) == ["u"] and list(siso.outputs) == ["y"]
    assert siso.name.startswith("sys") and "[" not in siso.name   # sys[k] -> sysk
    mimo = d.add(ct.ss([[-1.0, 0.0], [0.0, -2.0]], np.eye(2), np.eye(2),
                       [[0.0, 0.5], [0.0, 0.0]], name="sys[3]"))
    assert mimo.name == "sys3"
    assert list(mimo.inputs) == ["u0", "u1"] and list(mimo.outputs) == ["y0", "y1"]
    assert all(p.shape == () for p in [*mimo.inputs.values(), *mimo.outputs.values()])
    # each output feeds through from the inputs its row of D reads
    assert mimo.outputs["y0"].feedthrough == ("u1",) and mimo.outputs["y1"].feedthrough == ()
    assert mimo.state_names == ("x[0]", "x[1]")
    ev = evaluate_block(mimo, inputs={"u0": 1.0, "u1": 2.0}, state=[0.5, -0.5])
    np.testing.assert_allclose([ev["y0"], ev["y1"]], [0.5 + 1.0, -0.5])
    np.testing.assert_allclose(ev.derivative, [-0.5 + 1.0, 1.0 + 2.0])
    # SISO LinearSystem from matrices: scalar ports; scalar_ports=False keeps (1,)
    ls = LinearSystem([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    assert ls.inputs["u"].shape == () and ls.outputs["y"].shape == ()
    vec = LinearSystem([[-1.0]], [[1.0]], [[1.0]], [[0.0]], scalar_ports=False)
    assert vec.inputs["u"].shape == (1,) and vec.outputs["y"].shape == (1,)
    simo = LinearSystem(np.eye(2), [[1.0], [0.0]], np.eye(2), np.zeros((2, 1)))
    assert simo.inputs["u"].shape == () and simo.outputs["y"].shape == (2,)


def test_names_and_refusals():
    with pytest.raises(WiringError, match="python-control systems"):
        Diagram().add("plant")
    with pytest.raises(BlockError, match="both inputs and outputs"):
        control_block(ct.tf([1], [1, 1], inputs="x", outputs="x"))
    with pytest.raises(BlockError, match="sample period"):
        control_block(ct.tf([1], [1, -0.5], True))
    with pytest.raises(BlockError, match="discrete-time"):
        LinearSystem(ct.tf([1], [1, -0.5], 0.1))
    with pytest.raises(BlockError, match="2 input names"):
        LinearSystem([[-1.0]], [[1.0]], [[1.0]], [[0.0]], inputs=["a", "b"])
    d = Diagram()
    sys = ct.tf([1], [1, 1], name="g")
    d.add(sys)
    with pytest.raises(WiringError, match="duplicate block name 'g'"):
        d.add(sys)
    odd = control_block(ct.tf([1], [1, 1], inputs="f$1", outputs="2y", name="my plant"))
    assert odd.name == "my_plant" and list(odd.inputs) == ["f_1"] and list(odd.outputs) == ["_2y"]


def test_transfer_function_added_directly_steps_like_python_control():
    G = ct.tf([2.0, 1.0], [1.0, 0.8, 4.0], inputs="e", outputs="v", name="g")
    d = Diagram("step")
    d.add(Step(0.0, name="one"), G)
    d.connect("one.y", "g.e")
    res = simulate(d, 8.0, dt=1e-3)
    ref = ct.step_response(G, T=res.t)
    err = np.max(np.abs(res["g.v"] - ref.outputs))
    print(f"ct.tf added to a diagram, step vs control.step_response: {err:.1e}")
    assert res["g.v"].shape == res.t.shape and err < 1e-9


def test_discrete_system_is_a_sampled_block_matching_python_control():
    dt = 0.1
    Gd = ct.c2d(ct.tf([1.0], [1.0, 1.0, 1.0]), dt, "zoh")
    Gd = ct.tf(Gd.num, Gd.den, dt, inputs="u", outputs="y", name="gd")
    d = Diagram("sampled")
    d.add(Sine(1.0, frequency=0.7, name="r"), Gd)
    d.connect("r.y", "gd.u")
    block = d["gd"]
    assert isinstance(block, DiscreteLinearSystem) and block.sampling.period == dt
    assert block.outputs["y"].feedthrough == ()
    res = simulate(d, 5.0, dt=0.01)
    k = np.arange(51)
    ref = ct.forced_response(Gd, T=k * dt, U=np.sin(0.7 * k * dt)).outputs
    idx = np.searchsorted(res.t, k * dt - 1e-9)
    got = res["gd.y"][idx]
    err = np.max(np.abs(got - ref))
    print(f"discrete tf as a sampled block vs control.forced_response: {err:.1e}")
    assert err < 1e-12
    # held between samples
    mid = np.searchsorted(res.t, 0.25)
    assert res["gd.y"][mid] == pytest.approx(ref[2], abs=1e-12)


def pendulum_nlsys(name="pend"):
    def upd(t, x, u, params):
        return np.array([x[1], -params["g"] * np.sin(x[0]) - 0.2 * x[1] + u[0]])

    def out(t, x, u, params):
        return np.array([x[0], x[1] + 0.0 * u[0]])

    return ct.nlsys(upd, out, inputs="torque", outputs=["angle", "rate"],
                    states=["theta", "omega"], params={"g": 9.81}, name=name)


def test_nonlinear_io_system_as_a_block_matches_input_output_response():
    sys = pendulum_nlsys()
    d = Diagram("nl")
    d.add(Sine(0.5, frequency=1.1, name="tau"), sys)
    d.connect("tau.y", "pend.torque")
    block = d["pend"]
    assert isinstance(block, IOSystem) and block.state_names == ("theta", "omega")
    assert block.outputs["angle"].feedthrough == ()   # found by tracing outfcn: 0 * u
    x0 = [0.4, 0.0]
    res = simulate(d, 5.0, dt=1e-3, initial_state={"pend": x0})
    T = res.t
    ref = ct.input_output_response(sys, T, 0.5 * np.sin(1.1 * T), x0,
                                   solve_ivp_kwargs={"rtol": 1e-11, "atol": 1e-12})
    err = np.max(np.abs(res["pend.angle"] - ref.outputs[0]))
    print(f"NonlinearIOSystem as a block vs control.input_output_response: {err:.1e}")
    assert err < 1e-6
    # exact linearization through the numpy functions traced by CasADi
    L = linearize(d, "tau.y", "pend.angle", x={"pend": [np.pi, 0.0]})
    np.testing.assert_allclose(L.A, [[0.0, 1.0], [9.81, -0.2]], atol=1e-14)
    assert L.state_labels == ["pend.theta", "pend.omega"]
    # the same in the compiled backend
    comp = simulate(d, 1.0, dt=1e-3, initial_state={"pend": x0}, backend="compiled")
    assert comp.meta["backend"] == "compiled"
    np.testing.assert_allclose(comp["pend.angle"], res["pend.angle"][:1001], atol=1e-12)


def test_static_and_discrete_nonlinear_systems():
    sq = ct.nlsys(None, lambda t, x, u, p: np.array([u[0] * u[1]]), inputs=["a", "b"],
                  outputs="ab", name="mult")
    block = control_block(sq)
    assert isinstance(block, StaticIOSystem) and block.outputs["ab"].feedthrough is None
    assert float(evaluate_block(block, inputs={"a": 2.0, "b": 3.0})["ab"]) == 6.0
    acc = ct.nlsys(lambda t, x, u, p: x + u, None, inputs=1, outputs=1, states=1, dt=0.5,
                   name="acc")
    blk = control_block(acc)
    assert isinstance(blk, DiscreteIOSystem) and blk.sampling.period == 0.5
    d = Diagram("acc")
    d.add(Constant(1.0, name="one"), blk)
    d.connect("one.y", "acc.u")
    res = simulate(d, 2.0, dt=0.05)
    idx = np.searchsorted(res.t, [0.0, 0.5, 1.0, 1.5, 2.0] - np.array(1e-9))
    np.testing.assert_allclose(res["acc.y"][idx], [0.0, 1.0, 2.0, 3.0, 4.0])


# -- a diagram as a NonlinearIOSystem --------------------------------------------------------


def controlled_pendulum(dist=None):
    """The pendulum under a PD law, a reference sine and an extra torque ``dist``."""
    d = Diagram("pd_pendulum")
    d.add(Sine(0.3, frequency=0.8, name="ref"), Sum("+-", name="err"),
          Gain(12.0, name="kp"), dist or Constant(0.0, name="dist"), Sum("++-", name="tau"),
          Gain(3.0, name="kd"), pendulum_nlsys())
    d.connect("ref.y", "err.u0")
    d.connect("pend.angle", "err.u1")
    d.connect("err.y", "kp.u")
    d.connect("kp.y", "tau.u0")
    d.connect("dist.y", "tau.u1")
    d.connect("pend.rate", "kd.u")
    d.connect("kd.y", "tau.u2")
    d.connect("tau.y", "pend.torque")
    return d


def test_diagram_as_nonlinear_io_system_matches_simulate():
    d = controlled_pendulum()
    sys = as_iosystem(d, "dist.y", ["pend.angle", "tau.y"])
    assert sys.input_labels == ["dist:y"] and sys.output_labels == ["pend:angle", "tau:y"]
    assert sys.state_labels == ["pend.theta", "pend.omega"]
    T = np.linspace(0.0, 6.0, 6001)
    U = 0.5 * np.cos(2.0 * T)
    out = ct.input_output_response(sys, T, U, initial_state(d),
                                   solve_ivp_kwargs={"rtol": 1e-11, "atol": 1e-12})
    # the same disturbance as a block of the diagram
    twin = controlled_pendulum(Signal(lambda t: 0.5 * np.cos(2.0 * t), name="dist"))
    res = simulate(twin, 6.0, dt=1e-3)
    err = max(np.max(np.abs(out.outputs[0] - res["pend.angle"])),
              np.max(np.abs(out.outputs[1] - res["tau.y"])))
    print(f"diagram as NonlinearIOSystem, input_output_response vs simulate: {err:.1e}")
    assert err < 1e-6
    # python-control's own numerical linearization of it agrees with ours
    x_op = [0.1, 0.0]
    ours = linearize(d, "dist.y", ["pend.angle", "tau.y"], x=x_op, t=0.5)
    theirs = ct.linearize(sys, x_op, [0.0], t=0.5)
    for M in "ABCD":
        np.testing.assert_allclose(getattr(theirs, M), getattr(ours, M), atol=1e-5)
    # and its equilibrium finder the same point as ours
    still = Diagram("still")
    still.add(Constant(0.0, name="dist"), pendulum_nlsys())
    still.connect("dist.y", "pend.torque")
    op_ct = ct.find_operating_point(as_iosystem(still, "dist.y", "pend.angle"), [3.0, 0.1],
                                    [0.0])
    op = find_operating_point(still, "dist.y", x0=[3.0, 0.1])
    np.testing.assert_allclose(op_ct.states, op.states, atol=1e-8)
    np.testing.assert_allclose(op.states, [np.pi, 0.0], atol=1e-12)


def test_as_iosystem_symbolic_parameters_and_untraceable_diagrams():
    d = Diagram("gain")
    d.add(Constant(0.0, name="u"), Gain(2.0, name="k"),
          ct.tf([1.0], [1.0, 1.0], inputs="e", outputs="v", name="g"))
    d.connect("u.y", "k.u")
    d.connect("k.y", "g.e")
    sys = as_iosystem(d, "u.y", "g.v", symbolic=["k.k"])
    assert sys.params == {"k.k": pytest.approx(np.array(2.0))}
    T = np.linspace(0.0, 4.0, 401)
    kw = {"solve_ivp_kwargs": {"rtol": 1e-11, "atol": 1e-12}}
    two = ct.input_output_response(sys, T, np.ones_like(T), **kw).outputs
    five = ct.input_output_response(sys, T, np.ones_like(T), params={"k.k": 5.0}, **kw).outputs
    np.testing.assert_allclose(two[-1], 2.0 * (1 - np.exp(-4.0)), rtol=1e-8)
    np.testing.assert_allclose(five[-1], 5.0 * (1 - np.exp(-4.0)), rtol=1e-8)

    class Opaque(Gain):
        def output(self, t, u, p, xp):
            return float(p.k) * float(np.asarray(u[0]))

    e = Diagram("opaque")
    e.add(Constant(0.0, name="u"), Opaque(2.0, name="k"),
          ct.tf([1.0], [1.0, 1.0], inputs="e", outputs="v", name="g"))
    e.connect("u.y", "k.u")
    e.connect("k.y", "g.e")
    with pytest.warns(BackendWarning, match="numeric engine"):
        slow = as_iosystem(e, "u.y", "g.v")
    np.testing.assert_allclose(ct.input_output_response(slow, T, np.ones_like(T),
                                                        **kw).outputs, two, atol=1e-9)


# -- analysis functions take a StateSpace ------------------------------------------------------


def test_solve_lqr_accepts_a_python_control_state_space():
    A, B = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    sys = ct.ss(A, B, [[1.0, 0.0]], 0)
    sol = solve_lqr(sys, None, 1.0, 1.0)
    np.testing.assert_allclose(sol.K, [[1.0, np.sqrt(3.0)]], rtol=1e-12)
    np.testing.assert_allclose(sol.K, solve_lqr(A, B, 1.0, 1.0).K, rtol=1e-14)
    assert policy_cost(sys, None, 1.0, 1.0, sol.K, [1.0, 0.0]) == pytest.approx(
        sol.cost([1.0, 0.0]))
    with pytest.raises(ValueError, match="holds B too"):
        solve_lqr(sys, B, 1.0, 1.0)
    with pytest.raises(ValueError, match="discrete-time"):
        solve_lqr(ct.ss(A, B, [[1.0, 0.0]], 0, 0.1), None, 1.0, 1.0)
    with pytest.raises(ValueError, match="B is missing"):
        solve_lqr(A, None, 1.0, 1.0)
