"""linearize, find_operating_point and to_casadi (issue 15): exact Jacobians through the
CasADi trace, named states / inputs / outputs, operating points, the CasADi export."""

import math
import warnings

import casadi as ca
import control as ct
import numpy as np
import pytest

from admittance.analysis.adp_studies import _arm_in_contact, admittance_loop, paper_K0
from admittance.blocks import (
    ArmModel,
    ArmParameters,
    BlockError,
    Constant,
    Continuous,
    Gain,
    Integrator,
    LinearSystem,
    Robot,
    Sine,
    Step,
    Sum,
    ZeroOrderHold,
)
from admittance.diagrams import (
    Diagram,
    Engine,
    find_operating_point,
    initial_state,
    linearize,
    state_names,
    to_casadi,
)
from admittance.diagrams.compiled import BackendWarning, UntraceableBlockError

G_EARTH = 9.81


def freq_error(a, b, w):
    """The largest ``|a(jw) - b(jw)| / |b(jw)|`` (matrix 2-norms for MIMO systems)."""
    errs = [np.linalg.norm(np.atleast_2d(a(1j * x)) - np.atleast_2d(b(1j * x)), 2)
            / np.linalg.norm(np.atleast_2d(b(1j * x)), 2) for x in w]
    return float(np.max(errs))


# -- the loop of the issue ----------------------------------------------------------------


def step_sum_gain_plant():
    G = ct.tf([2], [1, 3, 2], inputs="force", outputs="pos", name="plant")
    d = Diagram("loop")
    d.add(Step(0.0, name="ref"), Sum("+-", name="err"), Gain(3.0, name="k"), G)
    d.connect("ref.y", "err.u0")
    d.connect("plant.pos", "err.u1")
    d.connect("err.y", "k.u")
    d.connect("k.y", "plant.force")
    return d, G


def test_loop_with_a_python_control_plant_is_feedback_of_3G():
    d, G = step_sum_gain_plant()
    T = linearize(d, "ref.y", "plant.pos")
    closed = ct.feedback(3 * G, 1)
    w = np.geomspace(1e-3, 1e4, 400)
    err = freq_error(T, closed, w)
    print(f"linearize(ref.y -> plant.pos) vs control.feedback(3 G, 1): {err:.1e} "
          f"(relative, {w.size} frequencies)")
    assert err < 1e-8
    assert T.input_labels == ["ref:y"] and T.output_labels == ["plant:pos"]
    assert T.state_labels == ["plant.x[0]", "plant.x[1]"]
    assert T.name == "loop"
    # python-control's own tools take it (no '.' in its input/output names)
    np.testing.assert_allclose(ct.dcgain(T), 6.0 / 8.0, rtol=1e-12)
    assert ct.feedback(T, 1).ninputs == 1


def test_open_loop_by_an_input_point_on_the_feedback_signal():
    """A perturbation of plant.pos where it is computed: both err and the output see it."""
    d, G = step_sum_gain_plant()
    S = linearize(d, "plant.pos", "plant.pos")   # y + du read back: sensitivity 1/(1+3G)
    err = freq_error(S, ct.feedback(ct.tf(1, 1), 3 * G), np.geomspace(1e-2, 1e3, 100))
    assert err < 1e-8


# -- pendulum, operating points --------------------------------------------------------------


class Pendulum(Continuous):
    """m l^2 theta'' = -m g l sin(theta) - b theta' + tau; theta = 0 hanging down."""

    def __init__(self, length=1.0, mass=1.0, damping=0.0, theta0=0.0, name=None):
        super().__init__(name)
        self.add_input("tau", unit="N m")
        self.add_output("theta", feedthrough=(), unit="rad")
        self.add_output("omega", feedthrough=(), unit="rad/s")
        self.add_parameter("l", float(length))
        self.add_parameter("m", float(mass))
        self.add_parameter("b", float(damping))
        self.add_parameter("g", G_EARTH)
        self.declare_state(2, [theta0, 0.0], names=["theta", "omega"])

    def output(self, t, x, u, p, xp):
        return x[0], x[1]

    def derivative(self, t, x, u, p, xp):
        acc = (-p.m * p.g * p.l * xp.sin(x[0]) - p.b * x[1] + u[0]) / (p.m * p.l**2)
        return xp.stack([x[1], acc])


def pendulum_diagram(**kwargs):
    d = Diagram("pendulum")
    d.add(Constant(0.0, name="tau"), Pendulum(name="pend", **kwargs))
    d.connect("tau.y", "pend.tau")
    return d


def test_inverted_pendulum_at_the_top_has_eigenvalues_plus_minus_sqrt_g():
    d = pendulum_diagram()
    top = linearize(d, "tau.y", ["pend.theta", "pend.omega"], x={"pend": [np.pi, 0.0]})
    eig = np.sort(np.linalg.eigvals(top.A).real)
    err = np.max(np.abs(eig - [-math.sqrt(G_EARTH), math.sqrt(G_EARTH)]))
    print(f"pendulum at the top: eigenvalues {eig}, error to ±sqrt(g) {err:.1e}")
    assert err < 1e-6
    assert top.state_labels == ["pend.theta", "pend.omega"]
    assert top.output_labels == ["pend:theta", "pend:omega"]
    np.testing.assert_allclose(top.B, [[0.0], [1.0]], atol=1e-15)
    down = linearize(d, "tau.y", "pend.theta")                    # initial state: hanging
    np.testing.assert_allclose(np.sort(down.poles().imag), [-math.sqrt(G_EARTH),
                                                            math.sqrt(G_EARTH)], rtol=1e-12)
    # a state as a vector, and the time: same answer
    again = linearize(d, "tau.y", "pend.theta", x=[np.pi, 0.0], t=2.0)
    np.testing.assert_allclose(again.A, top.A, atol=1e-15)


def test_find_operating_point_finds_the_torque_free_equilibria():
    d = pendulum_diagram(damping=0.3)
    found = []
    for guess in (0.4, 2.5, -2.8, 6.0, 3.5):
        op = find_operating_point(d, "tau.y", "pend.theta", x0=[guess, 0.3])
        assert op.result.success
        k = op.states[0] / np.pi
        found.append(round(k))
        assert abs(k - round(k)) < 1e-12 and abs(op.states[1]) < 1e-12
        assert op.inputs.tolist() == [0.0]                     # the torque was held at 0
        np.testing.assert_allclose(op.outputs, op.states[:1], atol=1e-15)
    print(f"torque-free equilibria found: theta = {found} pi")
    assert found == [0, 1, -1, 2, 1]
    # the top is unstable, the bottom stable: linearize at the operating points found
    top = linearize(d, "tau.y", "pend.theta", x=find_operating_point(d, "tau.y",
                                                                     x0=[3.0, 0.0]))
    assert np.max(top.poles().real) > 2.5
    bottom = linearize(d, "tau.y", "pend.theta", x=find_operating_point(d, "tau.y"))
    assert np.max(bottom.poles().real) < 0


def test_find_operating_point_with_outputs_and_free_inputs():
    d = pendulum_diagram()
    # the torque that holds theta = 45 degrees: m g l sin(theta)
    op = find_operating_point(d, "tau.y", "pend.theta", y0=np.pi / 4, x0=[0.5, 0.0])
    assert op.result.success and op.result.method == "newton"
    np.testing.assert_allclose(op.inputs, [G_EARTH * np.sin(np.pi / 4)], rtol=1e-12)
    held = linearize(d, "tau.y", "pend.theta", x=op)
    np.testing.assert_allclose(np.sort(held.poles().imag),
                               np.sqrt(G_EARTH * np.cos(np.pi / 4)) * np.array([-1, 1]),
                               rtol=1e-10)
    # fewer equations than unknowns (a free torque, no output): ipopt, nearest the guess
    free = find_operating_point(d, "tau.y", x0=[1.0, 0.0], u0=[2.0], input_indices=[])
    assert free.result.success and free.result.method == "ipopt"
    theta, tau = free.states[0], free.inputs[0]
    assert abs(G_EARTH * np.sin(theta) - tau) < 1e-9 and abs(free.states[1]) < 1e-9
    # fixing a state by name: theta at 1 rad, the torque follows
    fixed = find_operating_point(d, "tau.y", x0=[1.0, 0.0], input_indices=[],
                                 state_indices=["pend.theta"], deriv_indices=["pend.omega"])
    np.testing.assert_allclose(fixed.inputs, [G_EARTH * np.sin(1.0)], rtol=1e-12)
    with pytest.warns(RuntimeWarning, match="no operating point"):
        bad = find_operating_point(d, "tau.y", "pend.theta", y0=5.0, u0=[0.0],
                                   input_indices=[0], method="ipopt")
    assert not bad.result.success


# -- names ------------------------------------------------------------------------------------


def arm_diagram():
    d = Diagram("arm")
    d.add(Robot(ArmModel(ArmParameters.table1()), q0=[0.3, 0.5], name="robot"),
          Constant(np.zeros(2), name="tau"))
    d.connect("tau.y", "robot.tau")
    d.fix_input("robot.tau_ext", [0.0, 0.0])
    return d


def test_states_inputs_and_outputs_are_named():
    d = arm_diagram()
    L = linearize(d, ["tau.y", "robot.tau_ext"], ["robot.q", "robot.x"])
    assert L.state_labels == ["robot.q[0]", "robot.q[1]", "robot.qd[0]", "robot.qd[1]"]
    assert L.input_labels == ["tau:y[0]", "tau:y[1]", "robot:tau_ext[0]", "robot:tau_ext[1]"]
    assert L.output_labels == ["robot:q[0]", "robot:q[1]", "robot:x[0]", "robot:x[1]"]
    assert state_names(d) == L.state_labels
    # a fixed input and the wired torque enter the same way (tau - tau_ext in the model)
    np.testing.assert_allclose(L.B[:, :2], -L.B[:, 2:], atol=1e-12)
    # unnamed states are block.x[i]
    i = Diagram("i")
    i.add(Integrator(2, name="integ"))
    i.fix_input("integ.u", [0.0, 0.0])
    assert linearize(i, "integ.u", "integ.y").state_labels == ["integ.x[0]", "integ.x[1]"]


def test_signal_name_errors():
    d = arm_diagram()
    with pytest.raises(BlockError, match="no input 'robot.nope'"):
        linearize(d, "robot.nope", "robot.q")
    with pytest.raises(BlockError, match="wired to 'tau.y'"):
        linearize(d, "robot.tau", "robot.q")
    with pytest.raises(BlockError, match="one signal twice"):
        linearize(d, ["tau.y", "tau:y"], "robot.q")
    with pytest.raises(BlockError, match="the state has 4 entries"):
        linearize(d, "tau.y", "robot.q", x=[0.0, 1.0])


def test_exact_jacobian_matches_central_differences_on_the_arm():
    d = arm_diagram()
    x = {"robot": [0.7, -0.4, 0.5, 0.2]}
    exact = linearize(d, "tau.y", ["robot.q", "robot.p", "robot.xd"], x=x)
    built = d.build()
    eng = Engine(built)
    x0 = eng.initial_state(x)
    h = 1e-6
    A = np.zeros((4, 4))
    for i in range(4):
        e = np.zeros(4)
        e[i] = h
        A[:, i] = (eng.rhs(0.0, x0 + e) - eng.rhs(0.0, x0 - e)) / (2 * h)
    err = np.max(np.abs(A - exact.A)) / np.max(np.abs(A))
    print(f"arm: exact A vs central differences {err:.1e}")
    assert err < 1e-8


class NumpyOnly(Continuous):
    """x' = -x + u with math.tanh on the state: cannot be traced."""

    def __init__(self, name=None):
        super().__init__(name)
        self.add_input("u")
        self.add_output("y", feedthrough=())
        self.declare_state((), 0.5)

    def output(self, t, x, u, p, xp):
        return x

    def derivative(self, t, x, u, p, xp):
        return -math.tanh(float(x)) + 2.0 * u[0]


def test_untraceable_diagram_falls_back_to_central_differences_with_a_warning():
    d = Diagram("numpy")
    d.add(Constant(0.0, name="c"), NumpyOnly(name="blk"))
    d.connect("c.y", "blk.u")
    with pytest.warns(BackendWarning, match="central differences"):
        L = linearize(d, "c.y", "blk.y")
    np.testing.assert_allclose(L.A, [[-(1 - np.tanh(0.5) ** 2)]], rtol=1e-8)
    np.testing.assert_allclose(L.B, [[2.0]], rtol=1e-8)
    assert L.state_labels == ["blk.x[0]"]
    with pytest.warns(BackendWarning):
        op = find_operating_point(d, "c.y", x0=[0.3], u0=[0.25])
    np.testing.assert_allclose(op.states, [np.arctanh(0.5)], rtol=1e-9)
    with pytest.raises(UntraceableBlockError):
        to_casadi(d)


def test_discrete_blocks_are_held_at_their_state():
    """A sampled gain in the loop: its held output is a constant of the linear model."""
    d = Diagram("sampled")
    d.add(Constant(0.0, name="r"), Sum("+-", name="e"), ZeroOrderHold(0.1, name="hold"),
          LinearSystem([[-1.0]], [[1.0]], [[1.0]], [[0.0]], name="plant"))
    d.connect("r.y", "e.u0")
    d.connect("plant.y", "e.u1")
    d.connect("e.y", "hold.u")
    d.connect("hold.y", "plant.u")
    L = linearize(d, "r.y", ["plant.y", "e.y"], xd={"hold": 0.7})
    np.testing.assert_allclose(L.A, [[-1.0]])
    np.testing.assert_allclose(L.B, [[0.0]])            # r reaches the plant only at samples
    np.testing.assert_allclose(L.D, [[0.0], [1.0]])
    f = to_casadi(d, xd={"hold": 0.7})
    np.testing.assert_allclose(float(f(0.0, 0.0, [], [])[0]), 0.7)  # the held value


# -- the admittance loop ----------------------------------------------------------------------


def finite_difference_loop(K, q0, step=1e-6):
    """Today's admittance_loop before issue 15: central differences of the engine."""
    model = ArmModel(ArmParameters.table1())
    n = model.n
    d = _arm_in_contact("admittance_loop", model, 200.0, np.asarray(K, float),
                        np.asarray(q0, float), np.zeros(n), 1.0, 0.01, 1.0, 30.0, (10.0, 2.0))
    d.add(Constant(np.zeros(n), name="tau_in"))
    d.connect("tau_in.y", "adm.tau_hat")
    built = d.build()
    slot = built.signal_slot("obs.tau_hat")
    x0 = Engine(built).initial_state(None)

    def evaluate(x, tau_in):
        engine = Engine(built, {"tau_in.value": tau_in})
        return engine.rhs(0.0, x), np.array(engine.signals[slot], dtype=float)

    nx = x0.size
    A, C, B, D = np.zeros((nx, nx)), np.zeros((n, nx)), np.zeros((nx, n)), np.zeros((n, n))
    for i in range(nx):
        e = np.zeros(nx)
        e[i] = step
        (fp, yp), (fm, ym) = evaluate(x0 + e, np.zeros(n)), evaluate(x0 - e, np.zeros(n))
        A[:, i], C[:, i] = (fp - fm) / (2 * step), (yp - ym) / (2 * step)
    for j in range(n):
        e = np.zeros(n)
        e[j] = step
        (fp, yp), (fm, ym) = evaluate(x0, e), evaluate(x0, -e)
        B[:, j], D[:, j] = (fp - fm) / (2 * step), (yp - ym) / (2 * step)
    return ct.ss(A, B, C, D)


@pytest.mark.parametrize("K", [paper_K0(2), np.array([[-0.4142, 0, 0.7021, 0],
                                                      [0, -0.4142, 0, 0.7021]])],
                         ids=["K0", "K*"])
def test_admittance_loop_agrees_with_the_finite_difference_one(K):
    L = admittance_loop(K, q0=[0.3, 0.0])
    L_fd = finite_difference_loop(K, [0.3, 0.0])
    w = np.geomspace(0.1, 2e3, 120)
    err = freq_error(L, L_fd, w)
    mats = max(np.max(np.abs(getattr(L, M) - getattr(L_fd, M))) /
               max(1.0, np.max(np.abs(getattr(L_fd, M)))) for M in "ABCD")
    print(f"admittance loop, linearize vs finite differences: frequency response {err:.1e}, "
          f"matrices {mats:.1e}")
    assert err < 1e-6 and mats < 1e-6
    assert L.state_labels[:4] == ["robot.q[0]", "robot.q[1]", "robot.qd[0]", "robot.qd[1]"]
    assert L.input_labels == ["tau_in:y[0]", "tau_in:y[1]"]
    assert L.output_labels == ["obs:tau_hat[0]", "obs:tau_hat[1]"]


# -- the CasADi export ------------------------------------------------------------------------


def library_loop():
    d = Diagram("library")
    d.add(Sine([1.0, 0.5], frequency=[1.3, 2.0], name="sine"),
          Sum("++", shape=2, name="add"),
          LinearSystem([[0.0, 1.0], [-4.0, -0.4]], [[0.0, 0.0], [1.0, 0.5]], np.eye(2),
                       np.zeros((2, 2)), name="plant"),
          Gain([[-1.0, 0.2], [0.0, -0.5]], name="k"),
          Integrator((2, 2), initial=np.eye(2), name="integ"),
          Constant(np.ones((2, 2)), name="c"))
    d.connect("sine.y", "add.u0")
    d.connect("k.y", "add.u1")
    d.connect("add.y", "plant.u")
    d.connect("plant.y", "k.u")
    d.connect("c.y", "integ.u")
    return d


@pytest.mark.parametrize("make", [library_loop, arm_diagram,
                                  lambda: __import__("admittance.diagrams.fig2",
                                                     fromlist=["fig2_diagram"]).fig2_diagram()],
                         ids=["library", "arm", "fig2"])
def test_casadi_export_equals_the_diagram_at_random_points(make):
    d = make()
    built = d.build()
    f = to_casadi(built)
    assert f.name_in() == ["t", "x", "u", "p"] and f.name_out() == ["xdot", "y"]
    eng = Engine(built)
    x0 = eng.initial_state()
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(20):
        t = rng.uniform(0.0, 5.0)
        x = x0 + 0.2 * rng.standard_normal(x0.size)
        dx = eng.rhs(t, x)
        y = np.concatenate([np.ravel(eng.signals[j]) for j in range(built.n_outputs)])
        dxc, yc = (np.asarray(v, dtype=float).ravel() for v in f(t, x, [], []))
        worst = max(worst, np.max(np.abs(dxc - dx) / np.maximum(1.0, np.abs(dx))),
                    np.max(np.abs(yc - y) / np.maximum(1.0, np.abs(y))))
    print(f"{built.name}: to_casadi vs the engine at 20 random points: {worst:.1e}")
    assert worst < 1e-12


def test_casadi_export_inputs_outputs_and_symbolic_parameters():
    d, _ = step_sum_gain_plant()
    f = to_casadi(d, "ref.y", ["plant.pos", "err.y"], symbolic=["k.k"], name="loop_fn")
    assert f.name() == "loop_fn" and f.size_in(2) == (1, 1) and f.size_in(3) == (1, 1)
    x = np.array([0.3, -0.2])
    xdot, y = (np.asarray(v, dtype=float).ravel() for v in f(0.5, x, 0.25, 5.0))
    # ref is 1 from t = 0; err = ref + du - pos; force = k err
    pos = 2.0 * x[1]
    err = 1.0 + 0.25 - pos
    A, B = np.array([[-3.0, -2.0], [1.0, 0.0]]), np.array([1.0, 0.0])
    np.testing.assert_allclose(xdot, A @ x + B * 5.0 * err, rtol=1e-14)
    np.testing.assert_allclose(y, [pos, err], rtol=1e-14)
    np.testing.assert_allclose(initial_state(d), [0.0, 0.0])
    # the function integrates: casadi's integrator over it, against simulate
    xs, us = ca.MX.sym("x", 2), ca.MX.sym("t")
    ode = {"x": xs, "t": us, "ode": f(us, xs, 0.0, 3.0)[0]}
    sim = ca.integrator("sim", "cvodes", ode, 0.0, 2.0, {"reltol": 1e-12, "abstol": 1e-12})
    from admittance.diagrams import simulate

    res = simulate(d, 2.0, dt=1e-3)
    np.testing.assert_allclose(float(sim(x0=[0.0, 0.0])["xf"][1]) * 2.0, res["plant.pos"][-1],
                               atol=1e-9)


def test_linearize_is_quick_on_the_fig2_diagram():
    import time

    from admittance.diagrams.fig2 import fig2_diagram

    d = fig2_diagram(inner_loop="computed_torque")
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("error", BackendWarning)
        L = linearize(d, "observer.tau_hat", ["observer.tau_hat", "robot.q"])
    elapsed = time.perf_counter() - start
    print(f"Fig. 2 (computed torque): {L.nstates} states linearized in {elapsed:.2f} s")
    assert L.nstates == len(state_names(d)) and elapsed < 10.0


def test_analyze_margins_are_python_controls_on_the_linearized_loop():
    from admittance.analysis.analyze import loop_margins, scenario_admittance_loop
    from admittance.analysis.scenario import default_scenario

    s = default_scenario()
    K = np.array([[-0.414214, 0.0, 0.702142, 0.0], [0.0, -0.414214, 0.0, 0.702142]])
    L = scenario_admittance_loop(s, K)
    m = loop_margins(L, "K*")
    # joint 1 with joint 2's loop closed, by hand
    closed = ct.feedback(L, np.diag([0.0, 1.0]), sign=1)
    gm, pm, _, wpc, wgc, _ = ct.stability_margins(-ct.ss(closed.A, closed.B[:, [0]],
                                                          closed.C[[0], :], closed.D[0, 0]))
    print(f"K*: gain margin {m.gain_margin}, phase margin {m.phase_margin} deg, uniform "
          f"{m.uniform_gain_margin:.4g}")
    assert m.gain_margin[0] == pytest.approx(gm, rel=1e-9)
    assert m.phase_margin[0] == pytest.approx(pm, rel=1e-9)
    assert m.phase_crossover[0] == pytest.approx(wpc, rel=1e-9)
    assert m.gain_crossover[0] == pytest.approx(wgc, rel=1e-9)
    # the two-joint uniform margin is the smaller of the one-at-a-time ones here (decoupled
    # enough), and a time-domain factor above it destabilizes: eigenvalues of the closed loop
    assert m.uniform_gain_margin == pytest.approx(min(m.gain_margin), rel=1e-2)
    k = 1.01 * m.uniform_gain_margin
    A = L.A + k * L.B @ np.linalg.solve(np.eye(2) - k * L.D, L.C)
    assert np.max(np.linalg.eigvals(A).real) > 0
    lines = m.lines()
    assert lines[0].startswith("K*, joint 1: gain margin ") and "phase margin" in lines[0]
    assert m.as_dict()["policy"] == "K*"


@pytest.mark.parametrize("n", [2, 3])  # n = 1: python-control 0.10.2 cannot hold a
def test_the_stability_reports_environment_eigenvalues_agree_with_linearize(n):  # 1x0 B
    """The report computes eig(A - B K) in closed form; the same loop built from blocks
    (environment, exosystem, xi, policy) and linearized gives the same eigenvalues."""
    import numpy as np

    from admittance.analysis.stability import stability_report
    from admittance.blocks import DesiredTrajectory, Gain, LinearSystem, PolicyState
    from admittance.diagrams import Diagram, linearize

    rng = np.random.default_rng(n)
    damping, stiffness, decay = rng.uniform(0.01, 0.5, n), rng.uniform(0.5, 5.0, n), 1.3
    K = rng.uniform(-1.0, 1.0, (n, 2 * n))
    rep = stability_report(K_learned=K, damping=damping, stiffness=stiffness, decay=decay,
                           n_joints=n, grid=2)
    C, G = np.diag(damping), np.diag(stiffness)
    d = Diagram("env_loop")
    d.add(LinearSystem(-np.linalg.solve(C, G), -np.linalg.inv(C), np.eye(n),
                       np.zeros((n, n)), scalar_ports=False, name="env"),
          DesiredTrajectory.exosystem(0.0, np.full(n, 0.2), decay, name="offset"),
          PolicyState(np.zeros(n), name="xi"), Gain(-K, name="policy"))
    d.connect("env.y", "xi.q")
    d.connect("offset.q_d", "xi.q_d")
    d.connect("xi.xi", "policy.u")
    d.connect("policy.y", "env.u")
    sys = linearize(d, [], "env.y")
    # the exosystem is a source (its decaying offset is not a state here): compare the
    # environment's closed-loop modes, the eigenvalues of A - B K on the q~ block
    ours = np.sort_complex(np.linalg.eigvals(sys.A))
    A, B = -np.linalg.solve(C, G), -np.linalg.inv(C)
    closed = np.sort_complex(np.linalg.eigvals(A + B @ (-K[:, :n])))
    np.testing.assert_allclose(ours, closed, atol=1e-10)
    # and the report's eigenvalues hold those modes plus the exosystem's -decay
    report = np.sort_complex(rep.environment_learned)
    expected = np.sort_complex(np.concatenate([closed, np.full(n, -decay)]))
    np.testing.assert_allclose(report, expected, atol=1e-10)
