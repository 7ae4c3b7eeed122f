"""Tests of the Robot block (paper eq. 4) and the DesiredTrajectory source.

Tolerances
----------
* Algebraic identities evaluated in floating point (``p = M qd``, the eq. 4
  residual, the numpy path against a CasADi trace of the same block) are
  checked to ``1e-12`` relative: a few hundred ulps, while a wrong term is
  O(1).
* Energy of the free swing: classical RK4 has a local error O(h^5), so the
  energy drift over a fixed span is O(h^4).  At h = 1 ms the drift measured
  here is ~1e-8 of the largest kinetic energy; the bound asked for is 1e-6.
  Halving the step must cut the drift by about 2^4 = 16 (accepted: 8 to 32),
  which shows the drift is the integrator's and not a modelling error.
* Finite differences: central, step h = 1e-5, truncation ~h^2/6 |f'''| and
  rounding ~eps |f| / h, both ~1e-11 for these O(1) signals; bound 1e-8.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from admittance.blocks import (
    ArmModel,
    ArmParameters,
    BlockError,
    DesiredTrajectory,
    Function,
    JointDampingStiffness,
    Robot,
    evaluate_block,
)
from admittance.blocks.evaluate import block_parameters
from admittance.blocks.namespaces import casadi_xp
from admittance.diagrams import Diagram, simulate

EPS = np.finfo(float).eps
H_FD = 1e-5
FD_TOL = 1e-8

# The CasADi array namespace: what the compiled backend hands the blocks.
CASADI_XP = casadi_xp


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel(ArmParameters.table1())


class GravityCompensation(Function):
    """``tau = G(q)``: holds the arm still against gravity."""

    def __init__(self, model: ArmModel, name: str = "gravity"):
        super().__init__(name)
        self.add_input("q", model.n, unit="rad")
        self.add_output("tau", model.n, unit="N m")
        self.add_parameter("model", model)

    def output(self, t, u, p, xp):
        return p.model.G(u[0])


def energies(model: ArmModel, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    E = np.array([model.energy(a, b) for a, b in zip(q, qd)])
    T = np.array([model.kinetic_energy(a, b) for a, b in zip(q, qd)])
    return E, T


def free_swing(model: ArmModel, q0, t_final: float, dt: float, damping: float | None = None):
    d = Diagram("swing")
    d.add(Robot(model, q0=q0, name="robot"))
    d.fix_input("robot.tau", np.zeros(model.n))
    if damping is None:
        d.fix_input("robot.tau_ext", np.zeros(model.n))
    else:
        d.add(JointDampingStiffness(damping=damping, stiffness=0.0, n=model.n, name="env"))
        d.connect("robot.q", "env.q")
        d.connect("robot.qd", "env.qd")
        d.connect("env.tau_ext", "robot.tau_ext")
    return simulate(d, t_final, solver="rk4", dt=dt)


# -- Robot: ports, outputs, derivative ------------------------------------------------


def test_ports_and_state(arm):
    robot = Robot(arm, q0=[0.1, 0.2], qd0=[0.3, 0.4])
    assert list(robot.inputs) == ["tau", "tau_ext"]
    assert list(robot.outputs) == ["q", "qd", "p", "x", "xd"]
    assert all(port.feedthrough == () for port in robot.outputs.values())
    assert robot.inputs.tau.unit == robot.inputs.tau_ext.unit == "N m"
    assert robot.state_shape == (4,)
    np.testing.assert_array_equal(robot.initial_state, [0.1, 0.2, 0.3, 0.4])
    assert Robot().params["model"].params == ArmParameters.table1()  # default: Table I


def test_outputs_at_random_states(arm):
    rng = np.random.default_rng(1)
    robot = Robot(arm)
    l1, l2 = arm.params.lengths
    worst = 0.0
    for _ in range(50):
        q, qd = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-5, 5, 2)
        tau, tau_ext = rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2)
        ev = evaluate_block(robot, inputs={"tau": tau, "tau_ext": tau_ext},
                            state=np.r_[q, qd])
        np.testing.assert_array_equal(ev["q"], q)
        np.testing.assert_array_equal(ev["qd"], qd)
        scale = 1.0 + np.abs(arm.M(q)).max() * np.abs(qd).max()
        np.testing.assert_allclose(ev["p"], arm.M(q) @ qd, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(ev["x"], arm.kappa(q), rtol=0, atol=1e-15)
        np.testing.assert_allclose(ev["xd"], arm.J(q) @ qd, rtol=0, atol=1e-12 * scale)
        # independent closed-form kinematics of the two-link arm
        x_cf = [l1 * np.cos(q[0]) + l2 * np.cos(q.sum()), l1 * np.sin(q[0]) + l2 * np.sin(q.sum())]
        np.testing.assert_allclose(ev["x"], x_cf, rtol=0, atol=1e-14)
        # derivative: (qd, qdd) with qdd satisfying eq. (4)
        np.testing.assert_array_equal(ev.derivative[:2], qd)
        qdd = ev.derivative[2:]
        residual = arm.M(q) @ qdd + arm.C(q, qd) @ qd + arm.G(q) + tau_ext - tau
        big = np.abs(arm.M(q) @ qdd).max() + np.abs(arm.C(q, qd) @ qd).max() + 10
        worst = max(worst, np.abs(residual).max() / big)
    print(f"\nworst relative eq. (4) residual over 50 random states: {worst:.2e}")
    assert worst < 1e-13


def test_gravity_compensation_holds_the_arm_at_rest(arm):
    q0 = np.array([0.4, -0.7])
    d = Diagram("hold")
    d.add(Robot(arm, q0=q0, name="robot"), GravityCompensation(arm))
    d.connect("robot.q", "gravity.q")
    d.connect("gravity.tau", "robot.tau")
    d.fix_input("robot.tau_ext", np.zeros(2))
    res = simulate(d, 2.0, dt=1e-3)
    drift = np.abs(res["robot.q"] - q0).max()
    speed = np.abs(res["robot.qd"]).max()
    print(f"\ngravity-compensated arm over 2 s: max |q - q0| = {drift:.1e}, max |qd| = {speed:.1e}")
    assert drift < 1e-12 and speed < 1e-12
    # without compensation the same arm falls: the test can fail
    d2 = Diagram("fall")
    d2.add(Robot(arm, q0=q0, name="robot"))
    d2.fix_input("robot.tau", np.zeros(2))
    d2.fix_input("robot.tau_ext", np.zeros(2))
    fallen = np.abs(simulate(d2, 0.2, dt=1e-3)["robot.q"][-1] - q0).max()
    assert fallen > 1e-2


def test_result_signals_are_consistent_along_a_trajectory(arm):
    res = free_swing(arm, [1.0, 1.5], 0.5, 1e-3)
    q, qd = res["robot.q"], res["robot.qd"]
    np.testing.assert_array_equal(res.states["robot"], np.c_[q, qd])
    p = np.array([arm.M(a) @ b for a, b in zip(q, qd)])
    np.testing.assert_allclose(res["robot.p"], p, rtol=0, atol=1e-12 * np.abs(p).max())
    np.testing.assert_allclose(res["robot.x"], [arm.kappa(a) for a in q], atol=1e-15)


# -- energy -----------------------------------------------------------------------------


def test_free_swing_conserves_energy(arm):
    q0 = [1.0, 1.5]
    res = free_swing(arm, q0, 5.0, 1e-3)
    E, T = energies(arm, res["robot.q"], res["robot.qd"])
    drift = np.abs(E - E[0]).max()
    print(f"\nfree swing, RK4 1 ms, 5 s: E(0) = {E[0]:.6f} J, max T = {T.max():.4f} J, "
          f"max |E - E(0)| = {drift:.3e} J = {drift / T.max():.2e} of max T")
    assert T.max() > 1.0  # it really swings
    assert drift < 1e-6 * T.max()
    res2 = free_swing(arm, q0, 5.0, 5e-4)
    E2, _ = energies(arm, res2["robot.q"], res2["robot.qd"])
    drift2 = np.abs(E2 - E2[0]).max()
    print(f"  at 0.5 ms: {drift2:.3e} J, ratio {drift / drift2:.1f} (RK4: ~16)")
    assert 8 < drift / drift2 < 32


def test_damping_only_environment_dissipates_monotonically(arm):
    res = free_swing(arm, [1.0, 1.5], 5.0, 1e-3, damping=0.05)
    q, qd = res["robot.q"], res["robot.qd"]
    E, T = energies(arm, q, qd)
    V = E - T
    steps = np.diff(E)
    # A step dissipates int qd' C_E qd dt >= 0 (here >= 7e-8 J: qd never vanishes in both
    # joints at once after t = 0), far more than RK4's per-step energy error (the free
    # swing drifts ~1e-7 J in all over 5000 steps).  So any increase must be round-off in
    # evaluating E = T + V: a few ulps of the terms, bounded by 64 eps (|T| + |V|).
    bound = 64 * EPS * (np.abs(T).max() + np.abs(V).max())
    dissipated = np.sum(res["env.tau_ext"] * qd, axis=1)
    print(f"\ndamping 0.05 N m s/rad: E {E[0]:.4f} -> {E[-1]:.4f} J; largest step change "
          f"{steps.max():.3e} J (bound {bound:.1e}), i.e. every step dissipates >= "
          f"{-steps.max():.1e} J; {np.sum(steps > 0)} increases")
    assert E[-1] < E[0] - 1.0
    assert steps.max() <= bound
    assert dissipated.min() >= 0.0


# -- numpy path against a CasADi trace ----------------------------------------------


def test_casadi_trace_matches_numpy(arm):
    robot = Robot(arm)
    p = block_parameters(robot)
    x, tau, tau_ext = ca.MX.sym("x", 4), ca.MX.sym("tau", 2), ca.MX.sym("tau_ext", 2)
    outs = robot.output(0.0, x, (tau, tau_ext), p, CASADI_XP)
    der = robot.derivative(0.0, x, (tau, tau_ext), p, CASADI_XP)
    traced = ca.Function("robot", [x, tau, tau_ext], [*outs, der])
    rng = np.random.default_rng(2)
    for _ in range(10):
        xv, tv, ev_ = rng.uniform(-2, 2, 4), rng.uniform(-2, 2, 2), rng.uniform(-2, 2, 2)
        num = evaluate_block(robot, inputs={"tau": tv, "tau_ext": ev_}, state=xv)
        got = traced(xv, tv, ev_)
        for sym, ref in zip(got, [*num.outputs.values(), num.derivative]):
            np.testing.assert_allclose(sym.full().ravel(), ref, rtol=1e-12, atol=1e-12)


# -- parameters ---------------------------------------------------------------------------


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"q0": [0.0, 0.0, 0.0]}, r"parameter 'q0' has shape \(3,\), expected \(2,\)"),
    ({"qd0": [np.nan, 0.0]}, "parameter 'qd0' has non-finite"),
    ({"q0": "up"}, "parameter 'q0' must be a real number"),
    ({"model": "table1"}, "parameter 'model' must be an ArmModel"),
])
def test_bad_robot_parameters(kwargs, match):
    with pytest.raises(BlockError, match=match) as err:
        Robot(name="arm", **kwargs)
    assert err.value.block == "arm"


# -- DesiredTrajectory -----------------------------------------------------------------------


def outputs_at(block, t):
    ev = evaluate_block(block, t=t)
    return ev["q_d"], ev["qd_d"], ev["qdd_d"]


def assert_derivatives_by_fd(block, times):
    worst = 0.0
    for t in times:
        qp, vp, _ = outputs_at(block, t + H_FD)
        qm, vm, _ = outputs_at(block, t - H_FD)
        _, v, a = outputs_at(block, t)
        err = max(np.abs((qp - qm) / (2 * H_FD) - v).max(),
                  np.abs((vp - vm) / (2 * H_FD) - a).max())
        worst = max(worst, err)
    assert worst < FD_TOL
    return worst


def test_trajectory_from_callables():
    w = np.array([1.0, 3.0])
    traj = DesiredTrajectory(lambda t: np.sin(w * t), lambda t: w * np.cos(w * t),
                             lambda t: -w**2 * np.sin(w * t), name="sine")
    assert list(traj.outputs) == ["q_d", "qd_d", "qdd_d"]
    assert traj.outputs.q_d.shape == (2,)
    worst = assert_derivatives_by_fd(traj, np.linspace(0.0, 3.0, 13))
    print(f"\ncallables: worst finite-difference error {worst:.1e}")
    # a scalar trajectory becomes a one-joint vector
    one = DesiredTrajectory(np.cos, lambda t: -np.sin(t), lambda t: -np.cos(t))
    assert one.outputs.q_d.shape == (1,)
    np.testing.assert_allclose(outputs_at(one, 0.0)[0], [1.0])


def test_paper_trajectory():
    paper = DesiredTrajectory.paper()
    exo = DesiredTrajectory.exosystem(rest=[0.3, 0.0], amplitude=[0.2, 0.3], decay=1.0)
    for t in np.linspace(0.0, 10.0, 21):
        for a, b in zip(outputs_at(paper, t), outputs_at(exo, t)):
            np.testing.assert_array_equal(a, b)
        e = np.exp(-t)
        np.testing.assert_allclose(outputs_at(paper, t)[0], [0.3 + 0.2 * e, 0.3 * e],
                                   rtol=1e-15, atol=1e-16)
    worst = assert_derivatives_by_fd(paper, np.linspace(0.0, 5.0, 11))
    print(f"\npaper(): worst finite-difference error {worst:.1e}")


def test_exosystem_with_a_general_matrix():
    U = np.array([[-1.0, 2.0], [-3.0, -0.5]])  # Hurwitz, oscillatory, not diagonal
    rest = np.array([0.3, -0.1])
    exo = DesiredTrajectory.exosystem(rest, [0.2, 0.4], U=U)
    assert "U" in exo.params and "decay" not in exo.params
    for t in np.linspace(0.0, 4.0, 17):
        q, v, a = outputs_at(exo, t)
        np.testing.assert_allclose(v, U @ (q - rest), rtol=1e-13, atol=1e-15)  # the exosystem
        np.testing.assert_allclose(a, U @ v, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(outputs_at(exo, 0.0)[0], rest + np.array([0.2, 0.4]), rtol=1e-15)
    worst = assert_derivatives_by_fd(exo, np.linspace(0.0, 4.0, 9))
    print(f"\ngeneral U: worst finite-difference error {worst:.1e}")
    # a diagonal U takes the traceable path and agrees with decay=
    diag = DesiredTrajectory.exosystem(rest, [0.2, 0.4], U=np.diag([-1.0, -2.0]))
    ref = DesiredTrajectory.exosystem(rest, [0.2, 0.4], decay=[1.0, 2.0])
    assert "decay" in diag.params
    for a, b in zip(outputs_at(diag, 0.7), outputs_at(ref, 0.7)):
        np.testing.assert_array_equal(a, b)


def test_exosystem_in_a_diagram_and_traced():
    d = Diagram("traj")
    d.add(DesiredTrajectory.paper(name="qd"))
    res = simulate(d, 2.0, dt=0.01)
    np.testing.assert_allclose(res["qd.q_d"][:, 0], 0.3 + 0.2 * np.exp(-res.t), rtol=1e-14)
    # the diagonal exosystem is written with xp: a CasADi trace gives the same values
    exo = DesiredTrajectory.paper()
    t = ca.SX.sym("t")
    traced = ca.Function("traj", [t], list(exo.output(t, block_parameters(exo), CASADI_XP)))
    for tv in (0.0, 0.5, 3.0):
        for sym, ref in zip(traced(tv), outputs_at(exo, tv)):
            np.testing.assert_allclose(sym.full().ravel(), ref, rtol=1e-15)
    general = DesiredTrajectory.exosystem(0.0, [1.0, 0.0], U=[[0.0, 1.0], [-1.0, 0.0]])
    with pytest.raises(BlockError, match="numpy only"):
        general.output(0.0, block_parameters(general), CASADI_XP)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"rest": 0.0, "amplitude": 1.0, "decay": -1.0}, "parameter 'decay' must be >= 0"),
    ({"rest": 0.0, "amplitude": 1.0}, "exactly one of 'decay'"),
    ({"rest": 0.0, "amplitude": 1.0, "decay": 1.0, "U": [[-1.0]]}, "exactly one of 'decay'"),
    ({"rest": 0.0, "amplitude": [1.0, 2.0], "U": [[-1.0, 0.0, 0.0]]},
     "parameter 'U' must be a square matrix"),
    ({"rest": 0.0, "amplitude": [1.0, 2.0], "U": [[1.0, 0.0], [0.0, -1.0]]},
     "parameter 'U' has an eigenvalue with real part 1"),
    ({"rest": [0.0, 0.0, 0.0], "amplitude": [1.0, 2.0], "decay": 1.0},
     "do not broadcast"),
    ({"rest": [[0.0]], "amplitude": 1.0, "decay": 1.0}, "parameter 'rest' must be a scalar"),
    ({"rest": 0.0, "amplitude": np.inf, "decay": 1.0}, "parameter 'amplitude' has non-finite"),
])
def test_bad_exosystem_parameters(kwargs, match):
    with pytest.raises(BlockError, match=match) as err:
        DesiredTrajectory.exosystem(name="qd", **kwargs)
    assert err.value.block == "qd"


def test_bad_callables():
    with pytest.raises(BlockError, match="parameter 'velocity' must be a callable"):
        DesiredTrajectory(np.sin, 1.0, np.sin)
    with pytest.raises(BlockError, match="one shape"):
        DesiredTrajectory(lambda t: np.zeros(2), lambda t: np.zeros(3), lambda t: np.zeros(2))
