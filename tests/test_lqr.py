"""Tests of the model-based LQR of the environment (paper eqs. 27-40; docs/paper.rst, sec. 1, 2, 4).

Tolerances
----------
* The scalar environment's ARE is solved here by hand (a quadratic for
  ``P11``, then linear equations for ``P12`` and ``P22``): the solver must
  agree to 1e-10 relative (Riccati solvers are accurate to ~1e-13 on this
  well-conditioned 2 x 2 problem).  The paper-number table of docs/paper.rst (section 4) has
  6-7 significant digits, so it is checked to 5e-7 absolute.
* ARE residuals are rounding-level: below 1e-10 (the entries of ``A`` are
  ~100, of ``P`` ~0.1-1).
* Policy costs are checked against a direct numerical integration of the
  closed loop (``solve_ivp``, rtol 1e-11): agreement to 1e-8 relative.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_are

from admittance.analysis.lqr import (
    NoStabilizingSolutionError,
    NotStabilizingError,
    are_residual,
    environment_lqr,
    environment_matrices,
    policy_cost,
    policy_value,
    solve_lqr,
)

C_E, G_E, U = 0.01, 1.0, -1.0


def scalar_closed_form(c, g, u, q, r):
    """The ARE of the scalar environment solved by hand (A = diag(-a, u), B = [-b; 0])."""
    a, b = g / c, 1.0 / c
    p11 = r * (-a + np.sqrt(a**2 + b**2 * q / r)) / b**2  # (1,1): b^2/r p11^2 + 2 a p11 - q = 0
    p12 = -q / (a - u + b**2 * p11 / r)  # (1,2): (u - a - b^2 p11 / r) p12 - q = 0
    p22 = (q - b**2 * p12**2 / r) / (-2.0 * u)  # (2,2): 2 u p22 - b^2 p12^2 / r + q = 0
    P = np.array([[p11, p12], [p12, p22]])
    K = -(b / r) * P[0:1, :]  # K = R^-1 B^T P with B^T = [-b, 0]
    return K, P


@pytest.mark.parametrize(("q", "K_notes", "P_notes"), [
    (1.0, [-0.414214, 0.702142], [0.0041421, -0.0070214, 0.2534984]),
    (5.0, [-1.449490, 2.032942], [0.0144949, -0.0203294, 0.4335734]),
])
def test_paper_numbers(q, K_notes, P_notes):
    sol = environment_lqr(C_E, G_E, U, q, 1.0)
    K_ref, P_ref = scalar_closed_form(C_E, G_E, U, q, 1.0)
    print(f"Q = {q}: K* = {sol.K.ravel()}, P* = {sol.P[0, 0]:.7f}, {sol.P[0, 1]:.7f}, "
          f"{sol.P[1, 1]:.7f}; eig {sol.eigenvalues}; residual {sol.residual:.1e}")
    np.testing.assert_allclose(sol.K, K_ref, rtol=1e-10)
    np.testing.assert_allclose(sol.P, P_ref, rtol=1e-10)
    np.testing.assert_allclose(sol.K.ravel(), K_notes, atol=5e-7)
    np.testing.assert_allclose([sol.P[0, 0], sol.P[0, 1], sol.P[1, 1]], P_notes, atol=5e-8)
    # the paper's K1 (printed to 4 digits) is our K1 (docs/paper.rst, section 4)
    assert sol.K[0, 0] == pytest.approx({1.0: -0.4142, 5.0: -1.4495}[q], abs=5e-5)
    assert sol.residual < 1e-10
    assert are_residual(sol.A, sol.B, sol.Q, sol.R, sol.P) == sol.residual
    # the structure docs/paper.rst prescribes (section 2)
    np.testing.assert_array_equal(sol.A, [[-100.0, 0.0], [0.0, -1.0]])
    np.testing.assert_array_equal(sol.B, [[-100.0], [0.0]])
    np.testing.assert_array_equal(sol.Q, q * np.array([[1.0, -1.0], [-1.0, 1.0]]))
    np.testing.assert_allclose(sol.K, np.linalg.solve(sol.R, sol.B.T @ sol.P), rtol=1e-12)
    assert sol.n == 1 and np.all(sol.eigenvalues.real < 0)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(sol.A - sol.B @ sol.K)),
                               sol.eigenvalues, rtol=1e-9)


def test_two_joints_against_scipy():
    damping = np.array([[0.02, 0.005], [0.005, 0.01]])
    stiffness = [1.0, 3.0]
    U2 = np.array([[-1.0, 0.5], [0.0, -2.0]])
    Q = np.array([[2.0, 0.3], [0.3, 1.0]])
    R = [1.0, 0.5]
    sol = environment_lqr(damping, stiffness, U2, Q, R)
    Cinv = np.linalg.inv(damping)
    Z = np.zeros((2, 2))
    A = np.block([[-Cinv @ np.diag(stiffness), Z], [Z, U2]])
    B = np.vstack([-Cinv, Z])
    Qbar = np.block([[Q, -Q], [-Q, Q]])
    P = solve_continuous_are(A, B, Qbar, np.diag(R))
    K = np.linalg.solve(np.diag(R), B.T @ P)
    # python-control calls scipy's solver here; a second reference shares no code with
    # either: P = X2 X1^-1 from the stable invariant subspace of the Hamiltonian matrix
    H = np.block([[A, -B @ np.linalg.solve(np.diag(R), B.T)], [-Qbar, -A.T]])
    lam, V = np.linalg.eig(H)
    X = V[:, lam.real < 0]
    P_ham = np.real(X[4:] @ np.linalg.inv(X[:4]))
    err_P, err_K = np.abs(sol.P - P).max(), np.abs(sol.K - K).max()
    err_H = np.abs(sol.P - P_ham).max() / np.abs(P_ham).max()
    print(f"n = 2: max |P - P_scipy| = {err_P:.1e}, max |K - K_scipy| = {err_K:.1e}, "
          f"|P - P_hamiltonian| / |P| = {err_H:.1e}, residual {sol.residual:.1e}, "
          f"eig {np.round(sol.eigenvalues, 4)}")
    assert err_H < 1e-9
    assert sol.n == 2 and sol.K.shape == (2, 4) and sol.P.shape == (4, 4)
    np.testing.assert_allclose(sol.A, A, rtol=1e-14)
    np.testing.assert_allclose(sol.P, P, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(sol.K, K, rtol=1e-9, atol=1e-10)
    assert sol.residual < 1e-9
    # scalars broadcast to multiples of I, vectors to diagonals
    diag = environment_lqr([0.01, 0.01], 1.0, -1.0, 1.0, [1.0, 1.0])
    scalar = environment_lqr(0.01, 1.0, -1.0, 1.0, 1.0, n=2)
    np.testing.assert_allclose(diag.K, scalar.K, rtol=1e-12)
    one = environment_lqr(0.01, 1.0, -1.0, 1.0, 1.0)
    # two identical decoupled joints: the gain is the scalar one on each joint
    np.testing.assert_allclose(scalar.K[0, [0, 2]], one.K[0], rtol=1e-9)
    np.testing.assert_allclose(scalar.K[0, [1, 3]], 0.0, atol=1e-12)


def test_policy_cost_against_integration():
    sol = environment_lqr(C_E, G_E, U, 1.0, 1.0)
    K0 = np.array([[-1.0, 0.1]])  # the paper's initial policy (docs/paper.rst, section 1)
    x0 = np.array([0.0, 0.2])

    def integrated_cost(K):
        closed = sol.A - sol.B @ K
        W = sol.Q + K.T @ sol.R @ K

        def rhs(t, z):
            x = z[:2]
            return np.concatenate((closed @ x, [x @ W @ x]))

        out = solve_ivp(rhs, (0.0, 40.0), np.concatenate((x0, [0.0])), method="DOP853",
                        rtol=1e-11, atol=1e-14)
        return out.y[2, -1]

    for K in (K0, sol.K):
        cost = policy_cost(sol.A, sol.B, sol.Q, sol.R, K, x0)
        ref = integrated_cost(K)
        print(f"K = {K.ravel()}: cost {cost:.10f}, integrated {ref:.10f}")
        assert cost == pytest.approx(ref, rel=1e-8)
    assert policy_cost(sol.A, sol.B, sol.Q, sol.R, sol.K, x0) == pytest.approx(sol.cost(x0),
                                                                               rel=1e-10)
    assert policy_cost(sol.A, sol.B, sol.Q, sol.R, K0, x0) > sol.cost(x0)
    P0 = policy_value(sol.A, sol.B, sol.Q, sol.R, K0)
    assert np.linalg.eigvalsh(P0 - sol.P).min() > -1e-12  # P_K >= P* for every stabilizing K
    with pytest.raises(NotStabilizingError, match="does not stabilize"):
        policy_cost(sol.A, sol.B, sol.Q, sol.R, [[1.0, 0.1]], x0)  # u = +K0 xi: eig 0 and U
    with pytest.raises(ValueError, match=r"K has shape \(1, 3\)"):
        policy_value(sol.A, sol.B, sol.Q, sol.R, [[1.0, 0.1, 0.0]])


def test_paper_eq37_as_printed_has_no_stabilizing_solution():
    with pytest.raises(NoStabilizingSolutionError, match=r"U must be Hurwitz.*\[1\.0\]") as err:
        environment_lqr(C_E, G_E, 1.0, 1.0, 1.0)  # I_n in the lower-right block of A
    print(err.value)
    with pytest.raises(NoStabilizingSolutionError, match="U must be Hurwitz"):
        environment_lqr(C_E, G_E, 0.0, 1.0, 1.0)  # a constant desired offset: marginal
    # the general solver says so too, from the uncontrollable mode
    A, B = environment_matrices(C_E, G_E, 1.0)
    with pytest.raises(NoStabilizingSolutionError, match="not stabilizable"):
        solve_lqr(A, B, np.array([[1.0, -1.0], [-1.0, 1.0]]), 1.0)
    # and python-control itself cannot find a solution (what the check guards against)
    import control as ct
    with pytest.raises(np.linalg.LinAlgError):
        ct.lqr(A, B, np.array([[1.0, -1.0], [-1.0, 1.0]]), 1.0)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"R": 0.0}, "R must be positive definite"),
    ({"R": -1.0}, "R must be positive definite"),
    ({"R": [[1.0, 2.0], [2.0, 1.0]], "n": 2}, "R must be positive definite"),
    ({"Q": -1.0}, "Q must be positive semidefinite"),
    ({"Q": [[1.0, 0.5], [0.0, 1.0]], "n": 2}, "Q must be symmetric"),
    ({"damping": 0.0}, "damping must be invertible"),
    ({"damping": -0.01}, "damping must have a positive semidefinite symmetric part"),
    ({"stiffness": [1.0, 2.0, 3.0], "n": 2}, "different numbers of joints"),
    ({"U": np.ones((3, 3)), "Q": [1.0, 2.0]}, "different numbers of joints"),
    ({"Q": np.nan}, "non-finite"),
    ({"R": "one"}, "must be a real scalar"),
])
def test_bad_arguments_raise(kwargs, match):
    args = {"damping": C_E, "stiffness": G_E, "U": U, "Q": 1.0, "R": 1.0, **kwargs}
    with pytest.raises(ValueError, match=match) as err:
        environment_lqr(**args)
    print(err.value)
