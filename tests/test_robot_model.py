"""Tests of the symbolic planar-arm dynamics in :mod:`admittance.blocks.robot_model`.

Finite-difference tolerances: a central difference with step ``h`` has truncation
error ~ h^2/6 |f'''| and rounding error ~ eps |f| / h.  With h = 1e-6 and
eps = 2.2e-16 the rounding term dominates (~2e-10 |f|), so the bounds below are
written as ``FD_REL * scale`` with FD_REL = 1e-8: ~50x the expected error, yet
far smaller than any modelling mistake (a wrong term is O(|f|)).
"""

from __future__ import annotations

import doctest

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from admittance.blocks import robot_model
from admittance.blocks.robot_model import ArmModel, ArmParameters, generate_arm_model

H = 1e-6
FD_REL = 1e-8


def random_params(n: int, rng: np.random.Generator) -> ArmParameters:
    """Valid parameters with I > 0 so that M(q) is strictly positive definite."""
    lengths = rng.uniform(0.1, 1.0, n)
    return ArmParameters(
        masses=rng.uniform(0.5, 5.0, n),
        lengths=lengths,
        com=rng.uniform(0.1, 0.9, n) * lengths,
        inertias=rng.uniform(0.01, 0.5, n),
    )


def random_state(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(-np.pi, np.pi, n), rng.uniform(-3.0, 3.0, n)


@pytest.fixture(scope="module")
def table1() -> ArmModel:
    return ArmModel(ArmParameters.table1())


@pytest.fixture(scope="module", params=[2, 3])
def model(request: pytest.FixtureRequest) -> ArmModel:
    return generate_arm_model(random_params(request.param, np.random.default_rng(request.param)))


def fd_along(f, q: np.ndarray, qd: np.ndarray, h: float = H) -> np.ndarray:
    """d/dt f(q(t)) at q(t) = q, qdot = qd, by central differences."""
    return (f(q + h * qd) - f(q - h * qd)) / (2 * h)


# -- 1. closed-form two-link dynamics -------------------------------------------------


def textbook(q, qd, m1, m2, l1, lc1, lc2, I1, I2, g):
    a1 = m1 * lc1**2 + I1 + m2 * (l1**2 + lc2**2) + I2
    a2 = m2 * l1 * lc2
    a3 = m2 * lc2**2 + I2
    c2 = np.cos(q[1])
    M = np.array([[a1 + 2 * a2 * c2, a3 + a2 * c2], [a3 + a2 * c2, a3]])
    h = -a2 * np.sin(q[1])
    C = np.array([[h * qd[1], h * (qd[0] + qd[1])], [-h * qd[0], 0.0]])
    c12 = np.cos(q[0] + q[1])
    G = np.array([(m1 * lc1 + m2 * l1) * g * np.cos(q[0]) + m2 * lc2 * g * c12, m2 * lc2 * g * c12])
    return M, C, G


@pytest.mark.parametrize("com_fraction", [0.5, 0.3])
def test_table1_matches_textbook(com_fraction: float) -> None:
    p = ArmParameters.table1(com_fraction=com_fraction)
    m = ArmModel(p)
    rng = np.random.default_rng(0)
    err = 0.0
    for _ in range(50):
        q, qd = random_state(2, rng)
        M, C, G = textbook(q, qd, *p.masses, p.lengths[0], *p.com, *p.inertias, p.gravity)
        for got, want in ((m.M(q), M), (m.C(q, qd), C), (m.G(q), G)):
            assert got.shape == want.shape
            err = max(err, np.abs(got - want).max())
    print(f"table I (com {com_fraction}) max |model - textbook| = {err:.2e}")
    assert err < 1e-12


def test_table1_values() -> None:
    p = ArmParameters.table1()
    assert (p.masses, p.lengths, p.inertias) == ((2.0, 2.0), (0.2, 0.2), (0.027, 0.027))
    assert p.com == (0.1, 0.1)
    assert p.gravity == 9.81 and p.gravity_direction == (0.0, -1.0)


def test_gravity_direction_is_normalised_and_used(table1: ArmModel) -> None:
    # Gravity along +X is gravity along -Y in a world rotated by -90 deg: q1 -> q1 - pi/2.
    sideways = ArmModel(
        ArmParameters((2.0, 2.0), (0.2, 0.2), (0.1, 0.1), (0.027, 0.027), gravity_direction=(3, 0))
    )
    assert sideways.params.gravity_direction == (1.0, 0.0)
    q = np.array([0.4, -1.1])
    np.testing.assert_allclose(sideways.G(q), table1.G(q - [np.pi / 2, 0]), rtol=0, atol=1e-12)
    zero_g = ArmModel(ArmParameters((1.0,), (1.0,), (0.5,), (0.1,), gravity=0.0))
    assert np.all(zero_g.G([0.3]) == 0.0)


# -- 2. property 1: M symmetric positive definite --------------------------------------


def test_mass_matrix_spd(model: ArmModel) -> None:
    rng = np.random.default_rng(1)
    min_eig = np.inf
    for _ in range(50):
        M = model.M(rng.uniform(-np.pi, np.pi, model.n))
        assert np.array_equal(M, M.T)  # symmetric bit-for-bit
        min_eig = min(min_eig, np.linalg.eigvalsh(M).min())
    print(f"n={model.n}: min eig(M) = {min_eig:.3e}")
    assert min_eig > 0.0


# -- 3. property 2: Mdot - 2C skew-symmetric, Mdot = C + C^T ----------------------------


def test_skew_symmetry(model: ArmModel) -> None:
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(30):
        q, qd = random_state(model.n, rng)
        x = rng.normal(size=model.n)
        Mdot = fd_along(model.M, q, qd)  # independent of C: differentiates M itself
        C = model.C(q, qd)
        scale = np.abs(model.M(q)).max() * max(1.0, np.abs(qd).max())
        tol = FD_REL * scale
        err = np.abs(Mdot - (C + C.T)).max()
        assert err < tol
        assert abs(x @ (Mdot - 2 * C) @ x) < tol * (x @ x)
        worst = max(worst, err / scale)
    print(f"n={model.n}: max |Mdot_fd - (C + C^T)| / scale = {worst:.2e}")


def test_coriolis_is_lagrangian(model: ArmModel) -> None:
    # Euler-Lagrange velocity terms: C qd = Mdot qd - dT/dq, with T = 1/2 qd^T M(q) qd.
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, qd = random_state(model.n, rng)
        T = model.kinetic_energy
        dT_dq = np.array([(T(q + H * e, qd) - T(q - H * e, qd)) / (2 * H) for e in np.eye(model.n)])
        want = fd_along(model.M, q, qd) @ qd - dT_dq
        scale = np.abs(model.M(q)).max() * max(1.0, np.abs(qd).max()) ** 2
        np.testing.assert_allclose(model.C(q, qd) @ qd, want, rtol=0, atol=FD_REL * scale)


@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 4), seed=st.integers(0, 2**32 - 1))
def test_velocity_products_equal_the_matrix_forms(n: int, seed: int) -> None:
    """C_qd and Ct_qd (by differentiation) against C @ qd and C.T @ qd, random arms."""
    rng = np.random.default_rng(seed)
    model = generate_arm_model(random_params(n, rng))
    for _ in range(5):
        q, qd = random_state(n, rng)
        C = model.C(q, qd)
        scale = np.abs(model.M(q)).max() * max(1.0, np.abs(qd).max()) ** 2
        np.testing.assert_allclose(model.C_qd(q, qd), C @ qd, rtol=0, atol=1e-13 * scale)
        np.testing.assert_allclose(model.Ct_qd(q, qd), C.T @ qd, rtol=0, atol=1e-13 * scale)


@settings(max_examples=50, deadline=None)
@given(n=st.integers(1, 8), seed=st.integers(0, 2**32 - 1))
def test_spd_solve_matches_numpy(n: int, seed: int) -> None:
    """The unpivoted L D L^T solve against LAPACK, on SPD matrices of condition up to 1e6."""
    rng = np.random.default_rng(seed)
    Q = np.linalg.qr(rng.normal(size=(n, n)))[0]
    A = Q @ np.diag(np.logspace(0, rng.uniform(0, 6), n)) @ Q.T
    A = 0.5 * (A + A.T)
    b = rng.normal(size=n)
    got = np.array(robot_model.spd_solve(ca.DM(A), ca.DM(b))).ravel()
    want = np.linalg.solve(A, b)
    cond = np.linalg.cond(A)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * cond * np.abs(want).max())
    # and symbolically: the same numbers through an SX function
    a, v = ca.SX.sym("a", n, n), ca.SX.sym("b", n)
    f = ca.Function("f", [a, v], [robot_model.spd_solve(a, v)])
    np.testing.assert_allclose(np.array(f(A, b)).ravel(), want, rtol=0,
                               atol=1e-13 * cond * np.abs(want).max())


def test_gravity_is_potential_gradient(model: ArmModel) -> None:
    rng = np.random.default_rng(4)
    p = model.params
    scale = p.gravity * sum(p.masses) * sum(p.lengths)  # bound on |V|
    h = 1e-5  # |V| is O(10-100) here; a larger step balances rounding and truncation
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, model.n)
        fd = [
            (model.potential_energy(q + h * e) - model.potential_energy(q - h * e)) / (2 * h)
            for e in np.eye(model.n)
        ]
        np.testing.assert_allclose(model.G(q), fd, rtol=0, atol=1e-8 * scale)


# -- 4. kinematics ---------------------------------------------------------------------


def test_jacobians_match_finite_differences(model: ArmModel) -> None:
    rng = np.random.default_rng(5)
    reach = sum(model.params.lengths)
    worst_j = worst_jd = 0.0
    for _ in range(30):
        q, qd = random_state(model.n, rng)
        J_fd = np.column_stack(
            [(model.kappa(q + H * e) - model.kappa(q - H * e)) / (2 * H) for e in np.eye(model.n)]
        )
        Jp_fd = np.column_stack(
            [
                (model.kappa_pose(q + H * e) - model.kappa_pose(q - H * e)) / (2 * H)
                for e in np.eye(model.n)
            ]
        )
        Jdot_qd_fd = fd_along(model.J, q, qd) @ qd
        worst_j = max(worst_j, np.abs(model.J(q) - J_fd).max())
        worst_jd = max(worst_jd, np.abs(model.Jdot_qd(q, qd) - Jdot_qd_fd).max())
        assert np.abs(model.J_pose(q) - Jp_fd).max() < FD_REL * reach
        np.testing.assert_array_equal(model.J_pose(q)[:2], model.J(q))
        np.testing.assert_array_equal(model.J_pose(q)[2], np.ones(model.n))
        assert model.kappa_pose(q)[2] == pytest.approx(q.sum(), abs=1e-15)
    print(f"n={model.n}: max |J - J_fd| = {worst_j:.2e}, max |Jdot qd - fd| = {worst_jd:.2e}")
    assert worst_j < FD_REL * reach
    assert worst_jd < FD_REL * reach * 9.0  # |qd| <= 3 enters squared


def test_kappa_closed_form(table1: ArmModel) -> None:
    q = np.array([0.7, -0.2])
    want = 0.2 * np.array([np.cos(0.7) + np.cos(0.5), np.sin(0.7) + np.sin(0.5)])
    np.testing.assert_allclose(table1.kappa(q), want, rtol=0, atol=1e-15)


# -- 5. dynamics: equation of motion and energy conservation ---------------------------


def test_forward_dynamics_satisfies_equation_of_motion(model: ArmModel) -> None:
    rng = np.random.default_rng(6)
    for _ in range(20):
        q, qd = random_state(model.n, rng)
        tau, tau_ext = rng.normal(size=(2, model.n)) * 5.0
        qdd = model.qdd(q, qd, tau, tau_ext)
        lhs = model.M(q) @ qdd + model.C(q, qd) @ qd + model.G(q) + tau_ext
        np.testing.assert_allclose(lhs, tau, rtol=0, atol=1e-10 * (1 + np.abs(lhs).max()))


def rk4_energy_drift(model: ArmModel, q0, dt: float = 1e-3, t_end: float = 5.0):
    n = model.n
    zero = np.zeros(n)
    x = np.concatenate([np.asarray(q0, float), zero])

    def f(x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[n:], model.qdd(x[:n], x[n:], zero, zero)])

    e0 = model.energy(x[:n], x[n:])
    drift = ke_max = 0.0
    for _ in range(round(t_end / dt)):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        drift = max(drift, abs(model.energy(x[:n], x[n:]) - e0))
        ke_max = max(ke_max, model.kinetic_energy(x[:n], x[n:]))
    return drift, ke_max


@pytest.mark.parametrize("n", [2, 3])
def test_free_swing_conserves_energy(n: int, table1: ArmModel) -> None:
    if n == 2:
        m, q0 = table1, [0.5, -0.3]
    else:
        lengths = (0.3, 0.25, 0.2)
        p = ArmParameters((1.5, 1.0, 0.5), lengths, [l / 2 for l in lengths], (0.02, 0.01, 0.005))
        m, q0 = ArmModel(p), [0.5, -0.3, 0.2]
    drift, ke_max = rk4_energy_drift(m, q0)
    print(
        f"n={n}: max |E - E0| = {drift:.2e} J, max T = {ke_max:.3f} J, ratio {drift / ke_max:.1e}"
    )
    assert ke_max > 0.1  # the arm really swings
    assert drift < 1e-6 * ke_max


# -- 6. parameter validation -----------------------------------------------------------

GOOD = {"masses": [1.0, 2.0], "lengths": [0.5, 0.4], "com": [0.25, 0.2], "inertias": [0.1, 0.1]}


@pytest.mark.parametrize(
    ("override", "pattern"),
    [
        ({"masses": [1.0, 0.0]}, r"masses\[1\] = 0\.0.*> 0"),
        ({"masses": [-1.0, 2.0]}, r"masses\[0\] = -1\.0"),
        ({"lengths": [0.5, -0.4]}, r"lengths\[1\]"),
        ({"lengths": [0.0, 0.4]}, r"lengths\[0\]"),
        ({"inertias": [-0.1, 0.1]}, r"inertias\[0\] = -0\.1.*>= 0"),
        ({"com": [0.6, 0.2]}, r"com\[0\] = 0\.6.*\[0, 0\.5\]"),
        ({"com": [0.25, -0.01]}, r"com\[1\]"),
        ({"masses": [1.0, float("nan")]}, r"masses\[1\].*finite"),
        ({"lengths": [0.5, float("inf")]}, r"lengths\[1\].*finite"),
        ({"inertias": [1.0, 2.0, 3.0]}, r"inertias has 3 entries"),
        ({"com": [0.1]}, r"com has 1 entries"),
        ({"masses": [], "lengths": [], "com": [], "inertias": []}, r"masses.*n >= 1"),
        ({"masses": [[1.0, 2.0]]}, r"masses must be 1-D"),
        ({"masses": "12"}, r"masses"),
        ({"masses": [1.0, "x"]}, r"masses\[1\]"),
        ({"gravity": -9.81}, r"gravity = -9\.81.*>= 0"),
        ({"gravity": float("nan")}, r"gravity"),
        ({"gravity_direction": (0.0, 0.0)}, r"gravity_direction.*nonzero"),
        ({"gravity_direction": (0.0, 0.0, -1.0)}, r"gravity_direction"),
    ],
)
def test_bad_parameters_raise(override: dict, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        ArmParameters(**{**GOOD, **override})


def test_parameters_are_float_tuples_and_frozen() -> None:
    p = ArmParameters(np.array([1, 2]), [1, 1], (0, 1), [0, 0])
    assert p.masses == (1.0, 2.0) and all(type(v) is float for v in p.masses + p.com)
    with pytest.raises(AttributeError):
        p.masses = (3.0, 3.0)  # type: ignore[misc]


# -- wrappers and symbolic interface ---------------------------------------------------


def test_wrapper_shapes_and_errors(table1: ArmModel) -> None:
    q, qd = [0.1, 0.2], np.array([[0.3], [0.4]])  # lists and column vectors accepted
    shapes = {
        "M": (table1.M(q), (2, 2)),
        "C": (table1.C(q, qd), (2, 2)),
        "G": (table1.G(q), (2,)),
        "kappa": (table1.kappa(q), (2,)),
        "kappa_pose": (table1.kappa_pose(q), (3,)),
        "J": (table1.J(q), (2, 2)),
        "J_pose": (table1.J_pose(q), (3, 2)),
        "Jdot_qd": (table1.Jdot_qd(q, qd), (2,)),
        "qdd": (table1.qdd(q, qd, [0, 0], [0, 0]), (2,)),
    }
    for name, (value, shape) in shapes.items():
        assert value.shape == shape and value.dtype == np.float64, name
    # Results are fresh arrays, not views of a reused buffer.
    a = table1.M(q)
    table1.M([1.0, 1.0])
    np.testing.assert_array_equal(a, table1.M(q))
    assert isinstance(table1.energy(q, qd), float)
    assert table1.energy(q, qd) == pytest.approx(
        table1.kinetic_energy(q, qd) + table1.potential_energy(q), abs=1e-14
    )
    with pytest.raises(ValueError, match=r"q must have shape \(2,\)"):
        table1.M([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="qd"):
        table1.C(q, [0.0])
    with pytest.raises(ValueError, match="tau_ext"):
        table1.qdd(q, q, q, np.zeros((2, 2)))


def test_functions_accept_symbols(table1: ArmModel) -> None:
    q, qd = ca.MX.sym("q", 2), ca.MX.sym("qd", 2)
    f = table1.functions
    # A composed MX graph (end-effector acceleration) evaluates like the numpy wrappers.
    xdd = f["J"](q) @ f["forward_dynamics"](q, qd, ca.DM.zeros(2), ca.DM.zeros(2)) + f["Jdot_qd"](
        q, qd
    )
    assert isinstance(xdd, ca.MX)
    g = ca.Function("xdd", [q, qd], [xdd])
    qv, qdv = np.array([0.3, 0.9]), np.array([-1.0, 0.5])
    want = table1.J(qv) @ table1.qdd(qv, qdv, [0, 0], [0, 0]) + table1.Jdot_qd(qv, qdv)
    np.testing.assert_allclose(g(qv, qdv).full().ravel(), want, rtol=1e-13, atol=1e-13)
    assert isinstance(f["M"](table1.symbols["q"]), ca.SX)
    assert set(table1.expressions) == set(f)


def test_module_doctests() -> None:
    result = doctest.testmod(robot_model)
    assert result.attempted > 0 and result.failed == 0


# -- 7. hypothesis ---------------------------------------------------------------------

angles = st.floats(-20.0, 20.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(q=st.tuples(angles, angles), qd=st.tuples(angles, angles))
def test_hypothesis_mass_matrix_and_dynamics(q, qd) -> None:
    model = _TABLE1
    M = model.M(q)
    assert np.array_equal(M - M.T, np.zeros((2, 2)))
    assert np.linalg.eigvalsh(M).min() > 0.0
    C = model.C(q, qd)
    # Mdot = C + C^T follows the textbook: Mdot = -a2 sin(q2) qd2 [[2, 1], [1, 0]].
    a2 = 2.0 * 0.2 * 0.1
    np.testing.assert_allclose(
        C + C.T, -a2 * np.sin(q[1]) * qd[1] * np.array([[2.0, 1.0], [1.0, 0.0]]), atol=1e-12
    )


_TABLE1 = ArmModel(ArmParameters.table1())


def test_one_link_arm_returns_matrices_as_matrices():
    one = ArmModel(ArmParameters([2.0], [0.2], [0.1], [0.027]))
    assert one.M([0.1]).shape == (1, 1)
    assert one.C([0.1], [0.2]).shape == (1, 1)
    assert one.J([0.1]).shape == (2, 1)
    assert one.J_pose([0.1]).shape == (3, 1)
    assert one.G([0.1]).shape == (1,)
    # a pendulum: M = m lc^2 + I
    assert one.M([0.3])[0, 0] == pytest.approx(2.0 * 0.1**2 + 0.027, rel=1e-14)
