"""The ADP learner block on the environment alone and on the arm with the observer.

References: python-control's ``lqr`` for ``K*`` (built here from ``C_E``,
``G_E``, ``U`` by hand, docs/paper.rst, sections 1-2), scipy-integrated data
(``linear_system_data``, DOP853 at rtol 1e-12) for the learner's rows,
``analysis.adp.exploration_noise`` for eq. (70), a scipy integration of
``H(s)`` for the matched filter.  Numbers from docs/paper.rst (sections 5
and 8): on the environment alone ``||K - K*||`` about 3.5e-9 (Q = 1) and 8e-9
(Q = 5) at RK4 0.5 ms, about 16 times more at 1 ms; one trajectory with
``n = 2`` coupled gives rank 12 of 18; with the observer the raw estimate
leaves about ``0.9 / w_o`` per joint and the matched filter removes it.
"""

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from admittance.analysis.adp import exploration_noise, linear_system_data, policy_iteration
from admittance.analysis.adp_studies import (
    environment_diagram,
    learn_environment,
    learn_in_contact,
    paper_K0,
)
from admittance.blocks import BlockError, Constant, Signal, SimulationError, evaluate_block
from admittance.blocks.adp_learner import ADPLearner, PolicyState
from admittance.blocks.exploration import ExplorationNoise
from admittance.blocks.observer import bandwidth_gain
from admittance.diagrams import Diagram, simulate


def _lqr(damping, stiffness, decay, Q, R=1.0):
    C, G = np.atleast_2d(damping), np.atleast_2d(stiffness)
    n = C.shape[0]
    Ci = np.linalg.inv(C)
    A = np.block([[-Ci @ G, np.zeros((n, n))], [np.zeros((n, n)), -decay * np.eye(n)]])
    B = np.vstack([-Ci, np.zeros((n, n))])
    Qn = np.atleast_2d(Q) * np.eye(n)
    K, P, _ = ct.lqr(A, B, np.block([[Qn, -Qn], [-Qn, Qn]]), R * np.eye(n))
    return A, B, np.asarray(K), np.asarray(P)


# -- exploration --------------------------------------------------------------------------


def test_exploration_noise_is_eq_70_and_configurable():
    t = np.linspace(0.0, 7.0, 141)
    block = ExplorationNoise()
    ours = np.array([evaluate_block(block, t=s)["phi"][0] for s in t])
    ref = exploration_noise(t)
    print(f"eq. (70): max |block - exploration_noise| = {np.max(np.abs(ours - ref)):.1e}")
    np.testing.assert_allclose(ours, ref, atol=1e-15)
    custom = ExplorationNoise(2, frequencies=[3.0, 7.0], amplitudes=[0.1, 0.02],
                              phases=[[0.0, 0.0], [0.5, 1.0]])
    v = evaluate_block(custom, t=0.4)["phi"]
    np.testing.assert_allclose(v, [0.1 * np.sin(1.2) + 0.02 * np.sin(2.8),
                                   0.1 * np.sin(1.7) + 0.02 * np.sin(3.8)], rtol=1e-14)
    half = ExplorationNoise(amplitude=0.02, terms=3)
    assert evaluate_block(half, t=1.1)["phi"][0] == pytest.approx(
        exploration_noise(1.1, amplitude=0.02, terms=3), abs=1e-16)
    for kwargs, match in (({"terms": 0}, "terms"), ({"frequencies": [-1.0]}, "frequencies"),
                          ({"amplitudes": [1.0, 2.0], "frequencies": [1.0]}, "amplitudes"),
                          ({"phases": np.zeros((3, 8))}, "phases"), ({"n": 0}, "'n'")):
        with pytest.raises(BlockError, match=match):
            ExplorationNoise(**kwargs)


# -- the environment alone ----------------------------------------------------------------


def test_rows_match_scipy_integrated_data_and_the_gain_switches_at_the_last_boundary():
    K0 = paper_K0(1)
    d, learner = environment_diagram(0.01, 1.0, K0, 1.0, 1.0)
    res = simulate(d, 2.0, dt=5e-4)
    rows = learner.data(res.states["learner:discrete"][-1])[0]
    A, B, _, _ = _lqr(0.01, 1.0, 1.0, 1.0)
    ref = linear_system_data(A, B, K0, [0.0, 0.2], np.linspace(0.0, 2.0, 41),
                             lambda t: [exploration_noise(t)])
    rel = [np.max(np.abs(a - b)) / np.max(np.abs(b)) for a, b in zip(rows, ref)]
    print(f"learner rows vs solve_ivp data: relative errors delta {rel[0]:.1e}, "
          f"I_xixi {rel[1]:.1e}, I_xiu {rel[2]:.1e}")
    assert max(rel) < 1e-7
    np.testing.assert_allclose(res.events["learner"], np.linspace(0.0, 2.0, 41), atol=1e-12)
    before, after = res["learner.K"][res.t < 2.0], res["learner.K"][-1]
    assert np.all(before == K0) and np.all(res["learner.learned"][res.t < 2.0] == 0)
    assert res["learner.learned"][-1] == 1 and not np.allclose(after, K0)


@pytest.mark.parametrize("Q", [1.0, 5.0])
def test_environment_alone_reaches_1e_8_and_the_error_is_fourth_order_in_the_step(Q):
    _, _, K_star, P_star = _lqr(0.01, 1.0, 1.0, Q)
    fine = learn_environment(Q, dt=5e-4)
    coarse = learn_environment(Q, dt=1e-3)
    hist = fine.history[0]
    k_err = [np.linalg.norm(it.K - K_star) for it in hist.iterations]
    p_err = [np.linalg.norm(it.P - P_star) for it in hist.iterations]
    ratio = coarse.error / fine.error
    print(f"Q = {Q}: learned K {fine.K.round(7)}, K* {K_star.round(7)}; ||K - K*|| = "
          f"{fine.error:.2e} at 0.5 ms, {coarse.error:.2e} at 1 ms (ratio {ratio:.1f}); "
          f"{hist.n_iter} iterations ({hist.reason}); ||K_k - K*|| per iteration "
          + " ".join(f"{e:.1e}" for e in k_err) + "; ||P_k - P*|| "
          + " ".join(f"{e:.1e}" for e in p_err) + "; the paper reports ~1e-2 / 8e-2")
    assert fine.error < 1e-8
    assert np.linalg.norm(fine.K - K_star) == pytest.approx(fine.error)
    # within 10 iterations: the first iterate that is already below 1e-8
    assert min(k for k, e in enumerate(k_err) if e < 1e-8) < 10
    assert p_err[-1] < 1e-7  # P* ~ 0.3: limited by the same data
    # RK4 on the start-up transient (eigenvalue -200 under K0): fourth order
    assert 10.0 < ratio < 20.0


def test_two_joints_decoupled_learn_each_joint():
    damping, stiffness = np.array([0.01, 0.02]), np.array([1.0, 2.0])
    study = learn_environment(1.0, damping=damping, stiffness=stiffness,
                              amplitudes=([0.2, 0.3],), dt=5e-4)
    _, _, K_star, _ = _lqr(np.diag(damping), np.diag(stiffness), 1.0, 1.0)
    err = np.linalg.norm(study.K - K_star)
    print(f"n = 2 decoupled: K =\n{study.K.round(6)}\nK* (python-control) =\n"
          f"{K_star.round(6)}\n||K - K*|| = {err:.1e}, per joint {study.errors}")
    assert err < 1e-8
    assert [h.rank for h in study.history] == [5, 5]


def test_two_joints_coupled_need_several_episodes():
    damping = np.array([[0.012, 0.002], [0.002, 0.008]])
    stiffness = np.array([[1.0, 0.3], [0.3, 0.8]])
    with pytest.raises(SimulationError, match=r"rank\(\[I_xixi, I_xiu\]\) = 12.*18") as info:
        learn_environment(1.0, damping=damping, stiffness=stiffness,
                          amplitudes=([0.2, 0.1],), decoupled=False, dt=1e-3)
    message = str(info.value)
    print(f"one episode: {message[:160]}...")
    assert "decoupled=True" in message and "3 episodes" in message
    study = learn_environment(1.0, damping=damping, stiffness=stiffness,
                              amplitudes=([0.2, 0.1], [-0.1, 0.25], [0.15, -0.2]),
                              decoupled=False, dt=5e-4)
    _, _, K_star, _ = _lqr(damping, stiffness, 1.0, 1.0)
    err = np.linalg.norm(study.K - K_star)
    hist = study.history[0]
    print(f"n = 2 coupled, 3 episodes: ||K - K*|| = {err:.1e} (rank {hist.rank} of "
          f"{hist.rank_needed}, condition {hist.condition:.1e}, {hist.n_iter} iterations)")
    assert hist.rank == 18
    assert study.learner.unpack(study.results[-1].states["learner:discrete"][-1])[
        "episodes"] == 3
    # integration-limited like the scalar case, with faster modes (eig. up to -330)
    assert err < 1e-5


# -- the matched filter and the observer --------------------------------------------------


def test_the_matched_filter_is_the_observer_transfer():
    gain = bandwidth_gain(1, 50.0)
    # no learning within the run (u = 0 would be rank deficient): 100 intervals > 1 s
    learner = ADPLearner(paper_K0(1), 1.0, 1.0, 0.1, 100, observer=gain, name="learner")
    d = Diagram("filter")
    def signal(t):
        return np.array([np.sin(3 * t) + 0.5 * np.sin(20 * t),
                         np.sin(3 * t + 1) + 0.5 * np.sin(20 * t + 2)])

    src = d.add(Signal(signal, name="xi"))
    d.add(learner, Constant([0.0], name="u"))
    d.connect(src.outputs.y, learner.inputs.xi)
    d.connect("u.y", "learner.u")
    res = simulate(d, 1.0, dt=1e-4)
    H = ct.tf2ss(ct.tf([2500.0], [1.0, np.sqrt(2) * 50.0, 2500.0]))  # -L2/(s^2+L1 s-L2)
    A, B, C = (np.asarray(M) for M in (H.A, H.B, H.C))
    ref = []
    for j in range(2):
        def rhs(t, z, j=j):
            return A @ z + B[:, 0] * signal(t)[j]
        sol = solve_ivp(rhs, (0.0, 1.0), np.zeros(A.shape[0]), t_eval=res.t, rtol=1e-11,
                        atol=1e-13, method="DOP853")
        ref.append((C @ sol.y)[0])
    err = np.max(np.abs(res["learner.xi_data"] - np.array(ref).T))
    print(f"matched filter vs H(s) integrated by scipy: max error {err:.1e}")
    assert err < 1e-8
    assert ADPLearner(paper_K0(1), 1.0, 1.0, 0.1, 5, observer=gain,
                      match_observer=False).state_shape == (6,)  # raw: no filter states


def test_with_the_observer_matched_filtering_removes_the_lag_error():
    """Table I arm in contact, observer at w_o = 200 rad/s (a shortened study: 50
    intervals of 0.1 s from 0.5 s; tests/benchmarks/adp_observer.py runs the long ones)."""
    w_o = 200.0
    study = learn_in_contact(w_o, interval=0.1, intervals=50, start=0.5, settle=0.05)
    scale = study.errors_raw / (0.9 / w_o)
    print(f"w_o = {w_o:g}: ||K_j - K*_j|| matched {study.errors}, raw {study.errors_raw} "
          f"= {scale.round(2)} x 0.9 / w_o")
    assert np.all(study.errors < 1e-6)
    assert np.all((scale > 0.5) & (scale < 2.0))
    # the admittance switched to the matched learner's gain at the last boundary
    K = study.result["learner.K"]
    assert np.allclose(K[0], paper_K0(2)) and np.allclose(K[-1], study.K)


def test_learner_construction_errors_and_state_helpers():
    K0 = paper_K0(2)
    with pytest.raises(BlockError, match="couples the joints"):
        ADPLearner(K0, [[1.0, 0.2], [0.2, 1.0]], 1.0, 0.05, 10)
    with pytest.raises(BlockError, match=r"\(n, 2n\)"):
        ADPLearner([[1.0, 2.0, 3.0]], 1.0, 1.0, 0.05, 10)
    with pytest.raises(BlockError, match="intervals"):
        ADPLearner(K0, 1.0, 1.0, 0.05, 0)
    with pytest.raises(BlockError, match="observer"):
        ADPLearner(K0, 1.0, 1.0, 0.05, 10, observer="fast")
    learner = ADPLearner(K0, 1.0, 1.0, 0.05, 10, observer=(100.0, -5000.0),
                         free_response=False)
    assert learner.state_shape == (8 + 2 * 6,)  # filter (2 per xi entry) + 2 x (4 + 2)
    # data from t = 0: also the 2n mode functions and, per joint, int z xi_g (2n x 2)
    with_modes = ADPLearner(K0, 1.0, 1.0, 0.05, 10, observer=(100.0, -5000.0))
    assert with_modes.state_shape == (8 + 4 + 2 * 6 + 2 * 8,)
    late = ADPLearner(K0, 1.0, 1.0, 0.05, 10, observer=(100.0, -5000.0), start=0.9)
    assert late.state_shape == learner.state_shape  # modes decay as exp(-50 t): 45 > 40
    with pytest.raises(BlockError, match="free_response"):
        ADPLearner(K0, 1.0, 1.0, 0.05, 10, free_response=True)
    with pytest.raises(BlockError, match="start"):
        ADPLearner(K0, 1.0, 1.0, 0.05, 10, start=-1.0)
    assert [list(x) for x, _ in learner.groups] == [[0, 2], [1, 3]]
    xd = learner.initial_discrete.copy()
    xd[learner._layout["started"]] = 1.0
    assert learner.unpack(learner.next_episode(xd))["started"] == 0.0
    assert learner.unpack(xd)["K"].tolist() == K0.tolist()
    st = PolicyState([0.3, 0.0])
    ev = evaluate_block(st, inputs={"q": [0.4, 0.1], "q_d": [0.5, 0.3]})
    np.testing.assert_allclose(ev["xi"], [0.1, 0.1, 0.2, 0.3], atol=1e-15)


def test_data_from_t0_learn_the_exact_gain_once_the_free_response_is_removed():
    """Learning from t = 0, during the observer's start-up transient (tau_hat(0) = 0 while
    the arm already presses on the environment): with the free response projected out
    the gain is exact to RK4's error; the same data without the projection are off by
    ~0.1 (the issue measured 0.41 with 100 intervals)."""
    from admittance.analysis.lqr import environment_lqr
    from admittance.analysis.scenario import parse_scenario
    from admittance.diagrams.fig2 import fig2_diagram

    s = parse_scenario({"learning": {"start": 0.0, "intervals": 20, "interval": 0.05},
                        "cost": {"Q": 1.0}})
    d = fig2_diagram(s, 1.0)
    learner = d["learner"]
    res = simulate(d, 1.0 + 1e-9, dt=1e-3, log_every=50)
    xd = res.states["learner:discrete"][-1]
    K_star = environment_lqr(0.01, 1.0, -np.eye(2), 1.0, 1.0, n=2).K

    def assemble(runs):
        K = np.zeros_like(K_star)
        for (xi_idx, u_idx), r in zip(learner.groups, runs):
            K[np.ix_(u_idx, xi_idx)] = r.K
        return K

    runs = learner.policy_iterations(xd)
    exact = np.linalg.norm(assemble(runs) - K_star)
    raw = [policy_iteration(*data, *learner.group_weights(g))
           for g, data in enumerate(learner.data(xd))]
    spoiled = np.linalg.norm(assemble(raw) - K_star)
    print(f"start = 0: ||K - K*|| = {exact:.3g} (residuals {[r.residual for r in runs]}, "
          f"{runs[0].removed} directions removed); without the projection {spoiled:.3g}")
    assert exact < 1e-6 and max(r.residual for r in runs) < 1e-9
    assert np.allclose(learner.unpack(xd)["K"], assemble(runs), atol=1e-12)  # what it switched to
    assert spoiled > 1e-2 and min(r.residual for r in raw) > 1e-5


def test_nuisance_columns_are_projected_out_exactly():
    """Synthetic: exact data of x' = -x + u plus an unknown multiple of two decaying
    columns in every equation; the projection recovers the LQR gain to rounding."""
    rng = np.random.default_rng(3)
    times = np.linspace(0.0, 3.0, 31)
    dxx, Ixx, Ixu = linear_system_data([[-1.0]], [[1.0]], [[0.3]], [0.0], times,
                                       lambda t: [0.2 * np.sin(2.0 * t) + 0.1 * np.sin(5 * t)])
    N = np.column_stack([np.exp(-3.0 * times[:-1]), times[:-1] * np.exp(-3.0 * times[:-1])])
    spoiled = dxx + N @ rng.normal(size=(2, 1))
    K_star = 2**0.5 - 1
    clean = policy_iteration(spoiled, Ixx, Ixu, 1.0, 1.0, [[0.0]], nuisance=N)
    assert abs(clean.K[0, 0] - K_star) < 1e-9 and clean.removed == 2
    bad = policy_iteration(spoiled, Ixx, Ixu, 1.0, 1.0, [[0.0]])
    assert abs(bad.K[0, 0] - K_star) > 1e-3 and bad.residual > 1e-3
    with pytest.raises(ValueError, match="nuisance"):
        policy_iteration(dxx, Ixx, Ixu, 1.0, 1.0, [[0.0]], nuisance=N[:-1])
