"""Tests of the environment blocks: joint-space (mass-)damping-stiffness and a Cartesian wall.

Sign convention under test (paper eq. 4): ``tau_ext`` is the torque the
robot spends on the environment, so a passive environment gives
``qd . tau_ext >= 0`` minus the rate of its stored energy.

Tolerances
----------
* Closed-form formulas evaluated in floating point: ``1e-12`` relative.
* Wall against its joint-space linearization: the difference is second
  order, O(eps^2) for displacements and velocities of size eps, so the
  relative error must be O(eps) and fall ~10x when eps does (accepted
  7x to 13x); at eps = 1e-4 it is ~1e-4.
* Closed loops integrated with RK4 at 1 ms against closed-form or scipy
  (DOP853, rtol 1e-12) solutions: RK4's global error is O(h^4), measured
  1e-12 (one link) and 4e-9 (two links with gravity, state error); the
  bounds 1e-8 and 1e-7 leave margin while an error in any term (a missing
  ``M_E`` changes the frequency by 30 %) is O(1e-1).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from admittance.blocks import (
    ArmModel,
    ArmParameters,
    BlockError,
    CartesianWall,
    JointDampingStiffness,
    JointMassDampingStiffness,
    Robot,
    Sine,
    Sum,
    evaluate_block,
)
from admittance.blocks.evaluate import block_parameters
from admittance.blocks.namespaces import casadi_xp
from admittance.diagrams import Diagram, simulate

# The CasADi array namespace: what the compiled backend hands the blocks.
CASADI_XP = casadi_xp


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel(ArmParameters.table1())


def tau_of(block, **inputs):
    return evaluate_block(block, inputs=inputs)["tau_ext"]


# -- JointDampingStiffness -------------------------------------------------------------


def test_damping_stiffness_formula():
    rng = np.random.default_rng(0)
    C = np.array([[0.5, 0.1], [-0.1, 0.2]])  # PSD symmetric part plus a gyroscopic part
    G = np.array([[2.0, 0.5], [0.5, 1.0]])
    q0 = np.array([0.3, -0.2])
    cases = [
        (JointDampingStiffness(0.01, 1.0, 0.3), 0.01 * np.eye(2), np.eye(2), 0.3),
        (JointDampingStiffness([0.1, 0.2], [3.0, 4.0], q0), np.diag([0.1, 0.2]),
         np.diag([3.0, 4.0]), q0),
        (JointDampingStiffness(C, G, q0), C, G, q0),
        (JointDampingStiffness(0.1, 2.0, n=3), 0.1 * np.eye(3), 2.0 * np.eye(3), 0.0),
    ]
    for env, C_E, G_E, rest in cases:
        n = C_E.shape[0]
        assert env.outputs.tau_ext.shape == (n,) and env.inputs.q.unit == "rad"
        for _ in range(5):
            q, qd = rng.uniform(-2, 2, n), rng.uniform(-2, 2, n)
            np.testing.assert_allclose(tau_of(env, q=q, qd=qd), C_E @ qd + G_E @ (q - rest),
                                       rtol=1e-12, atol=1e-15)
    # the paper's environment, 0.01 qd + (q - 0.3) = -(torque on the robot): pressing in loads
    assert np.all(tau_of(cases[0][0], q=[0.5, 0.5], qd=[0.0, 0.0]) > 0)


@pytest.mark.parametrize(("args", "kwargs", "match"), [
    ((-0.1, 1.0), {}, "parameter 'damping' must be >= 0"),
    ((0.1, [1.0, -1.0]), {}, "parameter 'stiffness' must be >= 0"),
    ((0.1, [[1.0, 0.0], [0.5, 1.0]]), {}, "parameter 'stiffness' must be a symmetric"),
    ((0.1, [[1.0, 2.0], [2.0, 1.0]]), {}, "parameter 'stiffness' must be positive semidef"),
    (([[0.1, 0.0], [0.0, -0.1]], 1.0), {}, "parameter 'damping' must be positive semidef"),
    ((0.1, [[1.0, 0.0, 0.0]]), {}, r"parameter 'stiffness' has shape \(1, 3\)"),
    (([0.1, 0.1], [1.0, 1.0, 1.0]), {}, "imply different numbers of joints"),
    ((0.1, 1.0, [0.0, 0.0]), {"n": 3}, "imply different numbers of joints"),
    ((np.nan, 1.0), {}, "parameter 'damping' has non-finite"),
    ((0.1, "stiff"), {}, "parameter 'stiffness' must be a real"),
    ((0.1, 1.0), {"n": 0}, "parameter 'n' must be a positive integer"),
])
def test_bad_damping_stiffness_parameters(args, kwargs, match):
    with pytest.raises(BlockError, match=match) as err:
        JointDampingStiffness(*args, name="env", **kwargs)
    assert err.value.block == "env"
    assert str(err.value).startswith("block 'env': ")


# -- CartesianWall -----------------------------------------------------------------------


def test_wall_matches_joint_space_model_to_first_order(arm):
    k, c = 800.0, 3.0
    q_c = np.array([0.3, 1.2])  # end effector exactly on the wall's surface
    surface = arm.kappa(q_c)[1]
    wall = CartesianWall(surface, k, c, model=arm)
    J_y = arm.J(q_c)[1]
    joint = JointDampingStiffness(c * np.outer(J_y, J_y), k * np.outer(J_y, J_y), q_c)
    rng = np.random.default_rng(3)
    direction = rng.normal(size=2)
    direction *= np.sign(J_y @ direction)  # moves the end effector into the wall (+y)
    velocity = rng.normal(size=2)  # any sign: the damper acts both ways in contact
    errors = []
    for eps in (1e-2, 1e-3, 1e-4):
        q, qd = q_c + eps * direction, eps * velocity
        tw, tj = tau_of(wall, q=q, qd=qd), tau_of(joint, q=q, qd=qd)
        errors.append(np.linalg.norm(tw - tj) / np.linalg.norm(tj))
    ratios = [errors[i] / errors[i + 1] for i in range(2)]
    print(f"\nwall vs J_y^T k J_y, J_y^T c J_y: relative errors {np.array(errors)}, "
          f"ratios {np.round(ratios, 2)}")
    assert errors[-1] < 1e-3
    assert all(7 < r < 13 for r in ratios)
    # out of contact: exactly zero, whatever the velocity
    for eps in (1e-4, 1e-2, 0.3):
        q = q_c - eps * direction
        ev = evaluate_block(wall, inputs={"q": q, "qd": velocity})
        assert arm.kappa(q)[1] < surface
        np.testing.assert_array_equal(ev["tau_ext"], np.zeros(2))
        np.testing.assert_array_equal(ev["f_ext"], np.zeros(2))


def test_wall_force_sign_power_and_options(arm):
    rng = np.random.default_rng(4)
    q = np.array([0.0, np.pi / 2])  # end effector at (0.2, 0.2)
    # side=+1: the wall fills y > 0.19; the robot pushes on it along +y
    ev = evaluate_block(CartesianWall(0.19, 1000.0, 0.0, model=arm),
                        inputs={"q": q, "qd": [0.0, 0.0]})
    np.testing.assert_allclose(ev["f_ext"], [0.0, 10.0], rtol=1e-12)
    np.testing.assert_allclose(ev["tau_ext"], arm.J(q).T @ ev["f_ext"], rtol=1e-12)
    # side=-1 along x: a wall filling x < 0.21 holds the end effector at x = 0.2
    ev = evaluate_block(CartesianWall(0.21, 1000.0, 0.0, model=arm, axis="x", side=-1),
                        inputs={"q": q, "qd": [0.0, 0.0]})
    np.testing.assert_allclose(ev["f_ext"], [-10.0, 0.0], rtol=1e-12)
    # virtual work: qd . tau_ext = xd . f_ext at any state in contact
    wall = CartesianWall(0.0, 500.0, 2.0, model=arm, axis=1)
    for _ in range(20):
        qv, qdv = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2)
        ev = evaluate_block(wall, inputs={"q": qv, "qd": qdv})
        np.testing.assert_allclose(qdv @ ev["tau_ext"], (arm.J(qv) @ qdv) @ ev["f_ext"],
                                   rtol=1e-12, atol=1e-12)


def test_arm_bouncing_on_a_floor_conserves_energy(arm):
    """Closed loop: the arm falls on an undamped floor and bounces; robot energy plus
    spring energy is conserved (a wrong sign or a missing J^T would not conserve it)."""
    k, floor = 2000.0, -0.25
    d = Diagram("floor")
    d.add(Robot(arm, q0=[0.0, 0.0], name="robot"),
          CartesianWall(floor, k, 0.0, model=arm, side=-1, name="floor"))
    d.fix_input("robot.tau", np.zeros(2))
    d.connect("robot.q", "floor.q")
    d.connect("robot.qd", "floor.qd")
    d.connect("floor.tau_ext", "robot.tau_ext")
    res = simulate(d, 2.0, dt=1e-3)
    y = res["robot.x"][:, 1]
    depth = np.maximum(floor - y, 0.0)
    q, qd = res["robot.q"], res["robot.qd"]
    E = np.array([arm.energy(a, b) for a, b in zip(q, qd)]) + 0.5 * k * depth**2
    T = np.array([arm.kinetic_energy(a, b) for a, b in zip(q, qd)])
    drift = np.abs(E - E[0]).max()
    # RK4 loses its order at each impact (the force's derivative jumps at contact), so
    # the bound is looser than for the smooth free swing: 1e-4 of the largest kinetic
    # energy.  A wrong sign (a wall that pulls) or torque map would be off by O(1).
    print(f"\nbouncing on a floor (k = {k:g} N/m): max depth {depth.max() * 1e3:.1f} mm, "
          f"contact {np.mean(depth > 0) * 100:.0f} % of the time, energy drift {drift:.2e} J "
          f"= {drift / T.max():.1e} of max T")
    assert depth.max() > 0.01 and y[-200:].max() > floor  # it hit the floor and came back
    assert drift < 1e-4 * T.max()
    assert np.all(res["floor.f_ext"][:, 1] <= 0) and np.all(res["floor.f_ext"][:, 0] == 0)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"wall": 0.1, "k": -1.0}, "parameter 'k' must be >= 0"),
    ({"wall": 0.1, "k": 1.0, "c": -0.5}, "parameter 'c' must be >= 0"),
    ({"wall": np.inf, "k": 1.0}, "parameter 'wall' must be finite"),
    ({"wall": [0.1, 0.2], "k": 1.0}, "parameter 'wall' must be a real number"),
    ({"wall": 0.1, "k": 1.0, "axis": "z"}, "parameter 'axis' must be 'x', 'y', 0 or 1"),
    ({"wall": 0.1, "k": 1.0, "side": 0}, "parameter 'side' must be"),
    ({"wall": 0.1, "k": 1.0, "model": object()}, "parameter 'model' must be an ArmModel"),
])
def test_bad_wall_parameters(kwargs, match):
    with pytest.raises(BlockError, match=match) as err:
        CartesianWall(name="wall", **kwargs)
    assert err.value.block == "wall"


# -- JointMassDampingStiffness ---------------------------------------------------------


def one_link(gravity: float = 0.0) -> ArmModel:
    return ArmModel(ArmParameters(masses=[2.0], lengths=[0.2], com=[0.1], inertias=[0.027],
                                  gravity=gravity))


def closed_loop(model, env, q0, tau=None, t_final=4.0):
    d = Diagram("contact")
    d.add(Robot(model, q0=q0, name="robot"), env)
    d.connect("robot.q", "env.q")
    d.connect("robot.qd", "env.qd")
    d.connect("env.tau_ext", "robot.tau_ext")
    if tau is None:
        d.fix_input("robot.tau", np.zeros(model.n))
        d.fix_input("env.tau", np.zeros(model.n))
    else:
        d.add(tau)
        d.connect(f"{tau.name}.y", "robot.tau")
        d.connect(f"{tau.name}.y", "env.tau")
    return simulate(d, t_final, dt=1e-3)


def test_mass_environment_against_closed_form():
    """One link without gravity: (M + M_E) x'' + C_E x' + G_E x = 0, x = q - q0, a damped
    oscillator with a closed-form solution."""
    model = one_link()
    M = float(model.M([0.0]).item())  # m c^2 + I = 0.047, constant
    M_E, C_E, G_E, rest, x0 = 0.05, 0.02, 1.0, 0.3, 0.2
    env = JointMassDampingStiffness(M_E, C_E, G_E, rest, model=model, name="env")
    res = closed_loop(model, env, [rest + x0])

    def oscillator(total_mass, t):
        wn = np.sqrt(G_E / total_mass)
        zeta = C_E / (2 * np.sqrt(G_E * total_mass))
        sigma, wd = zeta * wn, wn * np.sqrt(1 - zeta**2)
        A, B = x0, sigma * x0 / wd
        e, co, si = np.exp(-sigma * t), np.cos(wd * t), np.sin(wd * t)
        x = e * (A * co + B * si)
        v = e * ((wd * B - sigma * A) * co - (sigma * B + wd * A) * si)
        return x, v, -(C_E * v + G_E * x) / total_mass

    x, v, a = oscillator(M + M_E, res.t)
    err_q = np.abs(res["robot.q"][:, 0] - rest - x).max()
    err_tau = np.abs(res["env.tau_ext"][:, 0] - (M_E * a + C_E * v + G_E * x)).max()
    err_a = np.abs(res["env.qdd"][:, 0] - a).max()
    wrong = np.abs(res["robot.q"][:, 0] - rest - oscillator(M, res.t)[0]).max()
    print(f"\n1-link, M = {M:.3f}, M_E = {M_E}: max |q - closed form| = {err_q:.1e} rad, "
          f"|tau_ext - ...| = {err_tau:.1e} N m, |qdd - ...| = {err_a:.1e}; without M_E "
          f"the closed form is off by {wrong:.2f} rad")
    assert err_q < 1e-8 and err_tau < 1e-8 and err_a < 1e-7
    assert wrong > 0.05


def test_mass_environment_against_scipy(arm):
    """Two links with gravity and a torque input, against scipy on the coupled equation
    (M + M_E) qdd + (C + C_E) qd + G + G_E (q - q0) = tau."""
    M_E = np.array([[0.03, 0.01], [0.01, 0.02]])
    C_E = np.array([[0.05, 0.01], [0.01, 0.03]])
    G_E = np.diag([2.0, 1.0])
    rest, q0 = np.array([0.3, 0.0]), np.array([0.2, 0.5])
    amp, freq = np.array([0.5, 0.2]), np.array([2.0, 3.0])
    env = JointMassDampingStiffness(M_E, C_E, G_E, rest, model=arm, name="env")
    res = closed_loop(arm, env, q0, Sine(amp, freq, name="tau"), t_final=3.0)

    def rhs(t, s):
        q, qd = s[:2], s[2:]
        tau = amp * np.sin(freq * t)
        f = tau - arm.C(q, qd) @ qd - arm.G(q) - C_E @ qd - G_E @ (q - rest)
        return np.r_[qd, np.linalg.solve(arm.M(q) + M_E, f)]

    ref = solve_ivp(rhs, (0.0, 3.0), np.r_[q0, 0.0, 0.0], method="DOP853", rtol=1e-12,
                    atol=1e-12, t_eval=res.t)
    err = np.abs(res.states["robot"] - ref.y.T).max()
    # the robot block's own acceleration (eq. 4 with this tau_ext) is the coupled one
    robot = Robot(arm)
    gap = 0.0
    for i in range(0, len(res.t), 50):
        ev = evaluate_block(robot, inputs={"tau": res["tau.y"][i],
                                               "tau_ext": res["env.tau_ext"][i]},
                            state=res.states["robot"][i])
        gap = max(gap, np.abs(ev.derivative[2:] - res["env.qdd"][i]).max())
    print(f"\n2-link with M_E, C_E, G_E, tau = sine: max state error vs scipy {err:.1e}; "
          f"robot qdd vs environment qdd {gap:.1e}")
    assert err < 1e-7
    assert gap < 1e-12


def test_mass_environment_other_loads(arm):
    env = JointMassDampingStiffness(0.05, 0.1, 2.0, [0.3, 0.0], model=arm)
    assert env.inputs.tau_other.default is not None
    q, qd, tau, other = [0.4, -0.3], [0.5, 1.0], [1.0, 0.5], [0.3, -0.2]
    base = evaluate_block(env, inputs={"q": q, "qd": qd, "tau": tau})
    loaded = evaluate_block(env, inputs={"q": q, "qd": qd, "tau": tau, "tau_other": other})
    Mt = arm.M(q) + 0.05 * np.eye(2)
    np.testing.assert_allclose(loaded["qdd"] - base["qdd"], -np.linalg.solve(Mt, other),
                               rtol=1e-12, atol=1e-14)
    # with a wall on tau_other and both loads summed into the robot, the robot's
    # acceleration still equals the environment's
    d = Diagram("both")
    d.add(Robot(arm, q0=[0.0, 0.0], name="robot"),
          JointMassDampingStiffness(0.05, 0.1, 2.0, [0.3, 0.0], model=arm, name="env"),
          CartesianWall(-0.05, 1000.0, 5.0, model=arm, side=-1, name="wall"),
          Sum("++", 2, unit="N m", name="loads"))
    for block in ("env", "wall"):
        d.connect("robot.q", f"{block}.q")
        d.connect("robot.qd", f"{block}.qd")
    d.connect("wall.tau_ext", "env.tau_other")
    d.connect("env.tau_ext", "loads.u0")
    d.connect("wall.tau_ext", "loads.u1")
    d.connect("loads.y", "robot.tau_ext")
    d.fix_input("robot.tau", np.zeros(2))
    d.fix_input("env.tau", np.zeros(2))
    res = simulate(d, 1.0, dt=1e-3)
    robot = Robot(arm)
    gap = 0.0
    for i in range(0, len(res.t), 25):
        ev = evaluate_block(robot, inputs={"tau": np.zeros(2), "tau_ext": res["loads.y"][i]},
                            state=res.states["robot"][i])
        gap = max(gap, np.abs(ev.derivative[2:] - res["env.qdd"][i]).max())
    assert np.abs(res["wall.tau_ext"]).max() > 0.1  # the wall was touched
    assert gap < 1e-11


@pytest.mark.parametrize(("args", "match"), [
    ((-0.1, 0.1, 1.0), "parameter 'mass' must be >= 0"),
    (([[0.1, 0.2], [0.0, 0.1]], 0.1, 1.0), "parameter 'mass' must be a symmetric"),
    ((0.1, 0.1, [1.0, 1.0, 1.0]), "imply different numbers of joints"),
    ((0.1, -0.1, 1.0), "parameter 'damping' must be >= 0"),
    ((0.1, 0.1, 1.0, [0.0, 0.0, 0.0]), "imply different numbers of joints"),
])
def test_bad_mass_environment_parameters(args, match):
    with pytest.raises(BlockError, match=match) as err:
        JointMassDampingStiffness(*args, name="env")
    assert err.value.block == "env"


# -- CasADi traces ---------------------------------------------------------------------


def test_environment_blocks_trace_with_casadi(arm):
    q, qd = ca.SX.sym("q", 2), ca.SX.sym("qd", 2)
    tau, other = ca.SX.sym("tau", 2), ca.SX.sym("other", 2)
    blocks = {
        "joint": (JointDampingStiffness([[0.5, 0.1], [0.1, 0.2]], [1.0, 2.0], 0.3), (q, qd)),
        "wall": (CartesianWall(0.1, 1000.0, 5.0, model=arm), (q, qd)),
        "mass": (JointMassDampingStiffness(0.05, 0.1, 2.0, 0.3, model=arm),
                 (q, qd, tau, other)),
    }
    rng = np.random.default_rng(5)
    for label, (block, syms) in blocks.items():
        out = block.output(0.0, syms, block_parameters(block), CASADI_XP)
        out = out if isinstance(out, tuple) else (out,)
        traced = ca.Function(label, list(syms), list(out))
        for _ in range(20):
            values = [rng.uniform(-2, 2, 2) for _ in syms]
            num = evaluate_block(block, inputs=dict(zip(block.inputs, values)))
            for sym, ref in zip(traced(*values) if len(out) > 1 else [traced(*values)],
                                num.outputs.values()):
                np.testing.assert_allclose(sym.full().ravel(), ref, rtol=1e-12, atol=1e-12)
