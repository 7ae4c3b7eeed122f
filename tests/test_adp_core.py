"""Tests of the data-driven policy iteration of Algorithm 1 (eqs. 24-32).

Every reference here is independent of :mod:`admittance.analysis.adp`: the
data come from ``solve_ivp`` (DOP853, rtol 1e-12) integrating the system and
its Kronecker integrals; the optimum from python-control's ``lqr`` and the
hand-solved scalar ARE behind :func:`environment_lqr`; the model-based
Kleinman iterates from scipy's Lyapunov solver.

Tolerances
----------
* Exact data (relative error ~1e-12) and least-squares problems with
  condition numbers up to ~2e4 give a learned gain accurate to ~1e-11, so
  ``||K - K*|| < 1e-8`` (the brief's bound) has a wide margin; each iterate
  must equal the model-based Kleinman iterate to 1e-8 relative.
* Monotonicity ``P_k >= P_{k+1} >= P*`` holds exactly for Kleinman's
  iteration; with data errors ~1e-12 the smallest eigenvalue of each
  difference may be negative by rounding only: bound ``-1e-9 ||P*||``.
"""

from __future__ import annotations

import itertools
import warnings

import control as ct
import numpy as np
import pytest
from scipy.linalg import solve_continuous_lyapunov

from admittance.analysis.adp import (
    IllConditionedDataWarning,
    IntervalData,
    RankDeficientDataError,
    concatenate_data,
    duplication_matrix,
    excitation_rank,
    exploration_noise,
    half_vec,
    iteration_system,
    linear_system_data,
    policy_iteration,
    unhalf_vec,
)
from admittance.analysis.lqr import environment_lqr, environment_matrices

# the paper's K0, used as u = -K0 xi + phi (docs/paper.rst, section 1)
K0_SCALAR = np.array([[-1.0, 0.1]])
TIMES = np.linspace(0.0, 2.0, 41)  # 40 intervals of 0.05 s


def phi(t):
    """Eq. (70), written out here (not with the module's function)."""
    return sum(0.04 / w * np.sin(w * t) for w in range(1, 9))


def two_noises(t):
    # independent exploration on the two inputs: another time scale and shift
    return np.array([phi(t), phi(1.37 * t + 0.5)])


# Coupled two-joint environment: the learned gain has no zero entries to hide behind.
DAMPING2 = np.array([[0.02, 0.005], [0.005, 0.01]])
STIFFNESS2 = np.array([[1.0, 0.2], [0.2, 3.0]])
Q2, R2 = np.diag([1.0, 3.0]), np.diag([1.0, 0.5])
K0_TWO = np.hstack([-np.eye(2), 0.1 * np.eye(2)])
AMPLITUDES = [[0.2, 0.3], [0.3, -0.1], [-0.1, 0.25]]  # pairwise non-collinear


@pytest.fixture(scope="module")
def scalar_data():
    A, B = environment_matrices(0.01, 1.0, -1.0)
    return linear_system_data(A, B, K0_SCALAR, [0.0, 0.2], TIMES, lambda t: [phi(t)])


@pytest.fixture(scope="module")
def two_joint():
    sol = environment_lqr(DAMPING2, STIFFNESS2, -1.0, Q2, R2)
    assert np.all(np.linalg.eigvals(sol.A - sol.B @ K0_TWO).real < 0)  # K0 stabilizes
    episodes = [linear_system_data(sol.A, sol.B, K0_TWO, [0.0, 0.0, *a], TIMES, two_noises)
                for a in AMPLITUDES]
    return sol, episodes


# -- vectorization and the linear system of eq. (32) ------------------------------------------


def test_half_vectorization_and_kronecker_identities():
    rng = np.random.default_rng(0)
    m, r = 4, 2
    S = rng.standard_normal((m, m))
    P = S + S.T
    x, u, K = rng.standard_normal(m), rng.standard_normal(r), rng.standard_normal((r, m))
    np.testing.assert_array_equal(unhalf_vec(half_vec(P), m), P)
    np.testing.assert_allclose(unhalf_vec(half_vec(P, doubled=True), m, doubled=True), P)
    np.testing.assert_allclose(duplication_matrix(m) @ half_vec(P), P.reshape(-1, order="F"))
    # the paper's xi_bar . P_hat (eq. 29) and the full Kronecker form of the quadratic
    xbar = half_vec(np.outer(x, x))
    assert xbar @ half_vec(P, doubled=True) == pytest.approx(x @ P @ x, rel=1e-12)
    assert np.kron(x, x) @ P.reshape(-1, order="F") == pytest.approx(x @ P @ x, rel=1e-12)
    # x^T K0^T R K x = kron(x, x)^T (I (x) K0^T R) vec(K), u^T R K x = kron(x, u)^T (I (x) R) vec(K)
    K0, R = rng.standard_normal((r, m)), np.diag([1.0, 2.0])
    vecK = K.reshape(-1, order="F")
    assert np.kron(x, x) @ np.kron(np.eye(m), K0.T @ R) @ vecK == pytest.approx(
        x @ K0.T @ R @ K @ x, rel=1e-12)
    assert np.kron(x, u) @ np.kron(np.eye(m), R) @ vecK == pytest.approx(u @ R @ K @ x,
                                                                          rel=1e-12)
    assert half_vec(np.array([[1.0, 2.0], [2.0, 5.0]])).tolist() == [1.0, 2.0, 5.0]
    with pytest.raises(ValueError, match="has 3 entries, got 4"):
        unhalf_vec([1.0, 2.0, 3.0, 4.0], 2)


def test_exploration_noise_is_eq_70():
    t = np.linspace(0.0, 10.0, 101)
    np.testing.assert_allclose(exploration_noise(t), phi(t), rtol=0, atol=1e-15)
    np.testing.assert_allclose(exploration_noise(t, 0.1, 3),
                               sum(0.1 / w * np.sin(w * t) for w in (1, 2, 3)), atol=1e-15)
    with pytest.raises(ValueError, match="terms = 0"):
        exploration_noise(1.0, terms=0)


def test_exact_data_satisfy_eq_32_for_the_true_value_and_gain(scalar_data):
    sol = environment_lqr(0.01, 1.0, -1.0, 1.0, 1.0)
    for K in (K0_SCALAR, sol.K, np.array([[-0.8, 0.3]])):
        closed = sol.A - sol.B @ K
        P_K = solve_continuous_lyapunov(closed.T, -(sol.Q + K.T @ sol.R @ K))
        K_next = np.linalg.solve(sol.R, sol.B.T @ P_K)
        Theta, Xi = iteration_system(*scalar_data, sol.Q, sol.R, K)
        unknowns = np.concatenate((half_vec(P_K), K_next.reshape(-1, order="F")))
        rel = np.linalg.norm(Theta @ unknowns - Xi) / np.linalg.norm(Xi)
        print(f"K = {K.ravel()}: relative residual of eq. (32) {rel:.1e}")
        assert rel < 1e-9


# -- the paper's scalar environment --------------------------------------------------------------


@pytest.mark.parametrize("q", [1.0, 5.0])
def test_scalar_environment_learns_the_lqr_gain(scalar_data, q):
    sol = environment_lqr(0.01, 1.0, -1.0, q, 1.0)
    res = policy_iteration(*scalar_data, sol.Q, sol.R, K0_SCALAR)
    errors = [np.linalg.norm(it.K - sol.K) for it in res.iterations]
    print(f"Q = {q}: ||K_k - K*|| = {np.array2string(np.array(errors), precision=2)}; "
          f"{res.reason} after {res.n_iter}, rank {res.rank}/{res.rank_needed}, "
          f"cond {res.condition:.3g}; K = {res.K.ravel()}, K* = {sol.K.ravel()}")
    assert res.rank == res.rank_needed == 5
    assert res.reason == "converged"
    reached = next(k for k, e in enumerate(errors) if e < 1e-8)
    assert reached < 10
    assert np.linalg.norm(res.K - sol.K) < 1e-8
    assert np.linalg.norm(res.P - sol.P) < 1e-8
    # unpacking an iterate gives (P_k, K_{k+1})
    P_last, K_last = res.iterations[-1]
    assert P_last is res.P and K_last is res.K


def test_iterates_are_kleinmans_and_decrease_monotonically(scalar_data):
    sol = environment_lqr(0.01, 1.0, -1.0, 5.0, 1.0)
    res = policy_iteration(*scalar_data, sol.Q, sol.R, K0_SCALAR, tol=1e-14, max_iter=8)
    scale = np.linalg.norm(sol.P)
    K = K0_SCALAR
    previous = None
    gaps = []
    for it in res.iterations:
        # model-based Kleinman step, independent of the data
        closed = sol.A - sol.B @ K
        assert np.all(np.linalg.eigvals(closed).real < 0), "every K_k stabilizes"
        P_ref = solve_continuous_lyapunov(closed.T, -(sol.Q + K.T @ sol.R @ K))
        np.testing.assert_allclose(it.policy, K, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(it.P, P_ref, rtol=1e-8, atol=1e-8 * scale)
        assert np.linalg.eigvalsh(it.P - sol.P).min() > -1e-9 * scale  # P_k >= P*
        if previous is not None:
            assert np.linalg.eigvalsh(previous - it.P).min() > -1e-9 * scale  # P_k <= P_k-1
        gaps.append(np.linalg.norm(it.P - sol.P))
        previous = it.P
        K = np.linalg.solve(sol.R, sol.B.T @ P_ref)
    print("||P_k - P*|| =", np.array2string(np.array(gaps), precision=2))
    # quadratic convergence while far from rounding: gap_{k+1} <= c gap_k^2
    for g0, g1 in itertools.pairwise(gaps):
        if g1 > 1e-10:
            assert g1 < 50.0 * g0**2


def test_max_iter_is_reported(scalar_data):
    sol = environment_lqr(0.01, 1.0, -1.0, 1.0, 1.0)
    res = policy_iteration(*scalar_data, sol.Q, 1.0, K0_SCALAR, max_iter=2)  # R as a scalar
    assert res.reason == "max_iter" and res.n_iter == 2


# -- two joints -------------------------------------------------------------------------------


def test_two_joints_from_non_collinear_episodes(two_joint):
    sol, episodes = two_joint
    data = concatenate_data(*episodes)
    K_ref, P_ref, _ = ct.lqr(sol.A, sol.B, sol.Q, sol.R)
    res = policy_iteration(*data, sol.Q, sol.R, K0_TWO)
    err = np.linalg.norm(res.K - K_ref)
    print(f"n = 2, {len(episodes)} episodes: rank {res.rank}/{res.rank_needed}, "
          f"cond {res.condition:.3g}, {res.reason} after {res.n_iter}; ||K - K*|| = {err:.1e}")
    assert res.rank == 18 and res.reason == "converged"
    assert err < 1e-8
    assert np.linalg.norm(res.P - P_ref) < 1e-8
    # two episodes leave one quadratic direction of q~_d unexcited: rank 17 of 18
    rank2 = excitation_rank(*concatenate_data(*episodes[:2])[1:])
    print(f"two episodes: rank {rank2} of 18")
    assert rank2 == 17


def test_single_episode_with_proportional_offsets_is_rank_deficient(two_joint):
    sol, episodes = two_joint
    with pytest.raises(RankDeficientDataError) as err:
        policy_iteration(*episodes[0], sol.Q, sol.R, K0_TWO)
    message = str(err.value)
    print(message)
    # xi lies in a 3-dim subspace (q~_1, q~_2, e^-t): 6 quadratic + 3 x 2 input directions
    assert (err.value.rank, err.value.needed) == (12, 18)
    assert "= 12" in message and "= 18" in message and "6 direction(s)" in message
    assert "several episodes" in message and "each joint on its own" in message
    assert isinstance(err.value, ValueError)


def test_learning_each_joint_on_its_own_fixes_it():
    damping, stiffness = np.array([0.01, 0.02]), np.array([1.0, 2.0])
    sol = environment_lqr(damping, stiffness, -1.0, np.diag([1.0, 3.0]), np.diag([1.0, 0.5]))
    data = linear_system_data(sol.A, sol.B, K0_TWO, [0.0, 0.0, 0.2, 0.3], TIMES, two_noises)
    with pytest.raises(RankDeficientDataError):
        policy_iteration(*data, sol.Q, sol.R, K0_TWO)
    m, r = 4, 2
    for j, (c, g, q, rr) in enumerate(zip(damping, stiffness, [1.0, 3.0], [1.0, 0.5])):
        idx = [j, 2 + j]  # xi_j = [q~_j, q~_d,j], u_j
        cols = [a * m + b for a in idx for b in idx]
        sub = IntervalData(data.delta_xixi[:, cols], data.I_xixi[:, cols],
                           data.I_xiu[:, [a * r + j for a in idx]])
        ref = environment_lqr(c, g, -1.0, q, rr)
        res = policy_iteration(*sub, ref.Q, ref.R, K0_SCALAR)
        err = np.linalg.norm(res.K - ref.K)
        print(f"joint {j} alone: rank {res.rank}/{res.rank_needed}, ||K - K*|| = {err:.1e}")
        assert res.rank == 5 and err < 1e-8


def test_nearly_collinear_episodes_warn(two_joint):
    sol, episodes = two_joint
    # almost the first episode's direction: cond(Theta) grows as ~6 / 1e-8
    a = np.array(AMPLITUDES[0]) * [1.0, 1.0 + 1e-8]
    close = linear_system_data(sol.A, sol.B, K0_TWO, [0.0, 0.0, *a], TIMES, two_noises)
    data = concatenate_data(episodes[0], episodes[1], close)
    with pytest.warns(IllConditionedDataWarning, match=r"condition number .* \(above 1e\+08\)"):
        res = policy_iteration(*data, sol.Q, sol.R, K0_TWO)
    print(f"nearly collinear: rank {res.rank}, cond {res.condition:.3g}, "
          f"||K - K*|| = {np.linalg.norm(res.K - sol.K):.1e}")
    assert res.rank == 18 and res.condition > 1e8
    # well-conditioned data do not warn
    with warnings.catch_warnings():
        warnings.simplefilter("error", IllConditionedDataWarning)
        policy_iteration(*concatenate_data(*episodes), sol.Q, sol.R, K0_TWO)


# -- bad input ----------------------------------------------------------------------------------


@pytest.mark.parametrize(("change", "match"), [
    ({"Q": -np.eye(2)}, "Q must be positive semidefinite"),
    ({"R": [[0.0]]}, "R must be positive definite"),
    ({"K0": [[1.0, 0.0, 0.0]]}, r"K0 has shape \(1, 3\).*Q must be 3 x 3"),
    ({"delta_xixi": np.zeros((40, 3))}, r"delta_xixi has shape \(40, 3\).*\(l, 4\)"),
    ({"I_xiu": np.zeros((39, 2))}, "different numbers of rows"),
    ({"I_xixi": np.full((40, 4), np.nan)}, "non-finite"),
    ({"max_iter": 0}, "max_iter = 0"),
])
def test_bad_arguments_raise(scalar_data, change, match):
    sol = environment_lqr(0.01, 1.0, -1.0, 1.0, 1.0)
    args = {"delta_xixi": scalar_data.delta_xixi, "I_xixi": scalar_data.I_xixi,
            "I_xiu": scalar_data.I_xiu, "Q": sol.Q, "R": sol.R, "K0": K0_SCALAR, **change}
    kwargs = {k: args.pop(k) for k in ("max_iter",) if k in args}
    with pytest.raises(ValueError, match=match):
        policy_iteration(*args.values(), **kwargs)


def test_too_few_intervals_says_how_many_are_needed(scalar_data):
    sol = environment_lqr(0.01, 1.0, -1.0, 1.0, 1.0)
    short = IntervalData(*(a[:3] for a in scalar_data))
    with pytest.raises(RankDeficientDataError, match="collect at least 5") as err:
        policy_iteration(*short, sol.Q, sol.R, K0_SCALAR)
    print(err.value)
    assert (err.value.rank, err.value.needed) == (3, 5)
