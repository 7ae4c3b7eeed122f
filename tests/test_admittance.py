"""Admittance models against closed forms, the policy mapping, and the admittance loop's margin.

* ``Admittance.stiffness_only`` (eq. 8 behind a critically damped filter) and
  ``Admittance`` (eq. 7 in joint space) against their closed-form step
  responses and ``scipy.linalg.expm``, with ``q_d`` passing through exactly.
* ``PolicyAdmittance``: at rest, the realized relation between the
  environment's torque, ``q`` and ``q_d`` is the policy ``u = -K xi + phi``
  with ``K`` from python-control's ``lqr``; on the arm with the observer too.
* The loop policy -> reference -> inner loop -> environment -> observer,
  linearized from the blocks, against a hand-built python-control model
  (one-link arm, SISO), and its gain margin on the Table I arm before and
  after switching to ``K*`` (at least 2; docs/paper.rst, section 8: switching
  roughly halves it, 9 at ``w_o = 200``), confirmed in the time domain.
"""

import control as ct
import numpy as np
import pytest
from scipy.linalg import expm

from admittance.analysis.adp_studies import (
    admittance_loop,
    contact_diagram,
    gain_margin,
    paper_K0,
)
from admittance.blocks import (
    ArmModel,
    ArmParameters,
    BlockError,
    Constant,
    DesiredTrajectory,
    JointDampingStiffness,
    SimulationError,
    evaluate_block,
)
from admittance.blocks.admittance import Admittance, PolicyAdmittance
from admittance.diagrams import Diagram, simulate

C_E, G_E = 0.01, 1.0  # Section IV-A


def _lqr_gain(Q, R=1.0, damping=C_E, stiffness=G_E, decay=1.0):
    """K* from python-control directly (docs/paper.rst, sections 1-2)."""
    A = np.array([[-stiffness / damping, 0.0], [0.0, -decay]])
    B = np.array([[-1.0 / damping], [0.0]])
    Qbar = Q * np.array([[1.0, -1.0], [-1.0, 1.0]])
    K, _, _ = ct.lqr(A, B, Qbar, R)
    return np.asarray(K)


def _per_joint(k, n=2):
    """The one-joint gain ``[k1, k2]`` on each of ``n`` decoupled joints, ``(n, 2 n)``."""
    return np.hstack([k[0, 0] * np.eye(n), k[0, 1] * np.eye(n)])


def _open_loop(block, tau_hat, q_d_funcs, t_final, dt=1e-3):
    """The block fed a constant tau_hat and a desired trajectory from callables."""
    d = Diagram("open")
    traj = d.add(DesiredTrajectory(*q_d_funcs, name="traj"))
    tau = d.add(Constant(tau_hat, name="tau"))
    adm = d.add(block)
    for port in ("q_d", "qd_d", "qdd_d"):
        d.connect(traj.outputs[port], adm.inputs[port])
    d.connect(tau.outputs.y, adm.inputs.tau_hat)
    return simulate(d, t_final, dt=dt)


SINE = (lambda t: np.array([0.3 + 0.1 * np.sin(2 * t), -0.2 * np.cos(t)]),
        lambda t: np.array([0.2 * np.cos(2 * t), 0.2 * np.sin(t)]),
        lambda t: np.array([-0.4 * np.sin(2 * t), 0.2 * np.cos(t)]))


def test_stiffness_only_model_is_a_critically_damped_step_response_on_top_of_q_d():
    G, w = np.array([2.0, 5.0]), 20.0
    tau = np.array([0.3, -0.2])
    adm = Admittance.stiffness_only(G, bandwidth=w, name="adm")
    res = _open_loop(adm, tau, SINE, 1.0)
    t = res.t[:, None]
    target = -tau / G  # eq. (8): G_d (q_r - q_d) = -tau_hat
    e = np.exp(-w * t)
    delta = target * (1 - (1 + w * t) * e)
    rate = target * w**2 * t * e
    accel = target * w**2 * (1 - w * t) * e
    q_d = np.array([SINE[0](s) for s in res.t])
    qd_d = np.array([SINE[1](s) for s in res.t])
    qdd_d = np.array([SINE[2](s) for s in res.t])
    errs = [np.max(np.abs(res["adm.q_r"] - (q_d + delta))),
            np.max(np.abs(res["adm.qd_r"] - (qd_d + rate))),
            np.max(np.abs(res["adm.qdd_r"] - (qdd_d + accel)))]
    print(f"stiffness-only vs closed form: max errors q_r {errs[0]:.1e}, qd_r {errs[1]:.1e}, "
          f"qdd_r {errs[2]:.1e}; static deflection {adm.static_deflection(tau)}")
    # RK4 at w dt = 0.02: a global error of order (w dt)^4 = 1.6e-7 of the step times
    # RK4's small constant; each derivative scales with w
    scale = np.max(np.abs(target))
    assert errs[0] < 1e-8 * scale
    assert errs[1] < 1e-8 * w * scale
    assert errs[2] < 1e-8 * w**2 * scale
    np.testing.assert_allclose(adm.static_deflection(tau), target, rtol=1e-14)


def test_full_model_matches_the_underdamped_closed_form_per_joint():
    M, C, G = np.array([0.1, 0.05]), np.array([0.4, 0.1]), np.array([4.0, 2.0])
    tau = np.array([0.2, 0.1])
    res = _open_loop(Admittance(M, C, G, name="adm"), tau, SINE, 2.0)
    wn, zeta = np.sqrt(G / M), C / (2 * np.sqrt(G * M))
    wd = wn * np.sqrt(1 - zeta**2)
    t = res.t[:, None]
    env = np.exp(-zeta * wn * t)
    delta = -tau / G * (1 - env * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta**2)
                                   * np.sin(wd * t)))
    q_d = np.array([SINE[0](s) for s in res.t])
    err = np.max(np.abs(res["adm.q_r"] - q_d - delta))
    print(f"underdamped joints (zeta = {zeta.round(3)}): max |q_r error| {err:.1e}")
    assert np.all(zeta < 1)
    assert err < 1e-10


def test_coupled_full_model_matches_the_matrix_exponential():
    M = np.array([[0.2, 0.05], [0.05, 0.1]])
    C = np.array([[1.0, 0.2], [0.2, 0.6]])
    G = np.array([[6.0, -1.0], [-1.0, 3.0]])
    tau = np.array([0.15, -0.05])
    x0 = np.array([0.01, -0.02, 0.0, 0.1])
    adm = Admittance(M, C, G, initial=x0, name="adm")
    zero = (lambda t: np.zeros(2),) * 3
    res = _open_loop(adm, tau, zero, 1.5)
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Minv @ G, -Minv @ C]])
    b = np.concatenate([np.zeros(2), -Minv @ tau])
    x_inf = -np.linalg.solve(A, b)
    exact = np.array([x_inf + expm(A * s) @ (x0 - x_inf) for s in res.t])
    err_q = np.max(np.abs(res["adm.q_r"] - exact[:, :2]))
    err_qd = np.max(np.abs(res["adm.qd_r"] - exact[:, 2:]))
    accel = (A @ exact.T).T[:, 2:] + b[2:]
    err_qdd = np.max(np.abs(res["adm.qdd_r"] - accel))
    print(f"coupled M_d, C_d, G_d vs expm: max errors {err_q:.1e}, {err_qd:.1e}, {err_qdd:.1e}")
    assert max(err_q, err_qd, err_qdd) < 1e-9


def test_stiffness_model_is_the_policy_admittance_with_K_equal_minus_G_G():
    G = np.diag([2.0, 5.0])
    tau = np.array([0.3, -0.2])
    a = _open_loop(Admittance.stiffness_only(G, 25.0, name="adm"), tau, SINE, 0.5)
    b = _open_loop(PolicyAdmittance(np.hstack([-G, G]), q0=[0.7, -0.4], bandwidth=25.0,
                                    name="adm"), tau, SINE, 0.5)
    diff = max(np.max(np.abs(a[f"adm.{p}"] - b[f"adm.{p}"])) for p in ("q_r", "qd_r", "qdd_r"))
    print(f"stiffness model vs PolicyAdmittance(K = [-G, G]): max difference {diff:.1e}")
    assert diff < 1e-12


@pytest.mark.parametrize("Q", [1.0, 5.0])
def test_at_rest_the_realized_relation_is_the_policy(Q):
    """Environment alone (q = q_r), constant q_d and phi: -tau_ext = -K xi + phi at rest."""
    K = _lqr_gain(Q)
    q0, q_d, phi = 0.3, 0.5, 0.02
    d = Diagram("policy_at_rest")
    traj = d.add(DesiredTrajectory.exosystem(q_d, 0.0, 0.0, name="traj"))
    adm = d.add(PolicyAdmittance(K, q0, bandwidth=30.0, name="adm"))
    env = d.add(JointDampingStiffness(C_E, G_E, q0, n=1, name="env"))
    d.add(Constant([phi], name="phi"))
    for port in ("q_d", "qd_d", "qdd_d"):
        d.connect(traj.outputs[port], adm.inputs[port])
    d.connect(adm.outputs.q_r, env.inputs.q)  # an ideal inner loop: q = q_r
    d.connect(adm.outputs.qd_r, env.inputs.qd)
    d.connect(env.outputs.tau_ext, adm.inputs.tau_hat)
    d.connect("phi.y", "adm.phi")
    res = simulate(d, 2.0, dt=1e-3)
    q = res["adm.q_r"][-1, 0]
    xi = np.array([q - q0, q_d - q0])
    u = -res["env.tau_ext"][-1, 0]  # the torque the environment applies to the robot
    policy = float((-K @ xi)[0] + phi)
    # closed form: G_E q~ = -u and the policy give q~ = (K2 q~_d - phi) / (G_E - K1)
    q_exact = q0 + (K[0, 1] * (q_d - q0) - phi) / (G_E - K[0, 0])
    print(f"Q = {Q}: K* = {K.round(6)}, at rest u = {u:.9f}, -K xi + phi = {policy:.9f}, "
          f"q = {q:.9f} (closed form {q_exact:.9f})")
    assert abs(u - policy) < 1e-10
    assert abs(q - q_exact) < 1e-10
    assert abs(res["adm.qd_r"][-1, 0]) < 1e-10


def test_on_the_arm_with_the_observer_the_relation_settles_to_the_policy():
    """Table I arm, computed torque, observer at 200 rad/s, K* switched in, q_d constant."""
    K = _per_joint(_lqr_gain(1.0))
    # Lambda = 10 (default 2): the tracking error left by the observer's start-up
    # decays as exp(-Lambda t), so the arm is at rest by t = 3 s
    d = contact_diagram(200.0, K0=K, decay=0.0, learners=False, controller=(10.0, 10.0))
    res = simulate(d, 3.0, dt=1e-3, log_every=10)
    q0 = np.array([0.3, 0.0])
    xi = np.concatenate([res["robot.q"][-1] - q0, res["traj.q_d"][-1] - q0])
    u_true, u_est = -res["env.tau_ext"][-1], -res["obs.tau_hat"][-1]
    policy = -K @ xi + res["phi.phi"][-1]
    print(f"arm at t = 3 s: u = {u_true}, u_hat = {u_est}, -K xi + phi = {policy}")
    # not exactly at rest: phi keeps moving (its slowest term, 1 rad/s) -- the
    # relation holds to the lag of the admittance filter and observer on phi'
    assert np.max(np.abs(u_true - policy)) < 5e-3
    # without exploration it is exact at rest
    d = contact_diagram(200.0, K0=K, decay=0.0, learners=False, controller=(10.0, 10.0))
    res = simulate(d, 3.0, dt=1e-3, log_every=10, params={"phi.amplitudes": 0.0})
    xi = np.concatenate([res["robot.q"][-1] - q0, res["traj.q_d"][-1] - q0])
    gap = np.max(np.abs(-res["env.tau_ext"][-1] + K @ xi))
    print(f"without phi: |u + K xi| = {gap:.1e}")
    assert gap < 1e-8


# -- the admittance loop ---------------------------------------------------------------


def _hand_built_loop(K1, M0, w_o=200.0, w_a=30.0, Kc=10.0, Lam=2.0):
    """L(s) = H E F / K1 / (1 - W (H - 1) E), positive feedback (derivation in the notes
    of ``admittance_loop``): F the admittance filter, E the environment, H the
    observer, W the computed-torque error response to a torque error."""
    s = ct.tf("s")
    H = w_o**2 / (s**2 + np.sqrt(2) * w_o * s + w_o**2)
    E = C_E * s + G_E
    F = w_a**2 / (s + w_a) ** 2
    W = 1 / ((M0 * s + Kc) * (s + Lam))
    return ct.minreal(H * E * F * ct.feedback(1, W * (H - 1) * E, sign=1) / K1,
                      verbose=False)


@pytest.mark.parametrize("Q", [None, 1.0, 5.0], ids=["K0", "K*(Q=1)", "K*(Q=5)"])
def test_linearized_blocks_match_the_hand_built_loop_on_a_one_link_arm(Q):
    model = ArmModel(ArmParameters(masses=[2.0], lengths=[0.2], com=[0.1], inertias=[0.027]))
    K = paper_K0(1) if Q is None else _lqr_gain(Q)
    L_blocks = admittance_loop(K, model=model, q0=0.3)
    L_hand = _hand_built_loop(K[0, 0], model.M([0.3])[0, 0])
    w = np.geomspace(0.1, 2e3, 60)
    a = np.array([complex(np.squeeze(L_blocks(1j * x))) for x in w])
    b = np.array([complex(L_hand(1j * x)) for x in w])
    rel = np.max(np.abs(a - b) / np.abs(b))
    gm_hand, _, _, w_pc, _, _ = ct.stability_margins(-L_hand)  # -L: negative feedback
    gm_blocks = gain_margin(L_blocks)
    print(f"K = {K.round(4)}: frequency responses agree to {rel:.1e}; gain margin "
          f"{gm_blocks:.4f} (blocks, sweep) vs {gm_hand:.4f} (python-control) at "
          f"{w_pc:.1f} rad/s")
    assert rel < 1e-6
    assert gm_blocks == pytest.approx(gm_hand, rel=1e-5)


def test_gain_margin_on_the_table1_arm_before_and_after_switching():
    margins = {"K0": gain_margin(admittance_loop(paper_K0(2), q0=[0.3, 0.0]))}
    for Q in (1.0, 5.0):
        K = _per_joint(_lqr_gain(Q))
        margins[f"K*(Q={Q:g})"] = gain_margin(admittance_loop(K, q0=[0.3, 0.0]))
    ratio = margins["K0"] / margins["K*(Q=1)"]
    print("gain margins at w_o = 200 rad/s, admittance 30 rad/s: "
          + ", ".join(f"{k} {v:.2f}" for k, v in margins.items())
          + f"; K0 / K*(Q=1) = {ratio:.2f}")
    assert all(v >= 2.0 for v in margins.values())
    # docs/paper.rst, section 8: switching to K* (Q = 1) roughly halves it, to about 9
    assert 7.0 < margins["K*(Q=1)"] < 12.0
    assert 1.5 < ratio < 3.5


def test_the_margin_holds_in_the_time_domain():
    """Scaling the estimate the admittance sees by k: stable below the margin, not above."""
    K = _per_joint(_lqr_gain(1.0))
    gm = gain_margin(admittance_loop(K, q0=[0.3, 0.0]))
    peaks = {}
    for factor in (0.8, 1.25):
        d = contact_diagram(200.0, K0=K, amplitude=0.01, learners=False,
                            loop_gain=factor * gm)
        try:
            with np.errstate(all="ignore"):  # the unstable run overflows on purpose
                res = simulate(d, 1.5, dt=5e-4, log_every=4, params={"phi.amplitudes": 0.0})
            a = np.abs(res["adm.qdd_r"])
            peaks[factor] = (a[(res.t > 0.2) & (res.t < 0.5)].max(), a[res.t > 1.2].max())
        except SimulationError:  # diverged to overflow
            peaks[factor] = (np.nan, np.inf)
    print(f"margin {gm:.3f}: peak |qdd_r| on [0.2, 0.5] s and after 1.2 s: at 0.8 x margin "
          f"{peaks[0.8][0]:.2e}, {peaks[0.8][1]:.2e}; at 1.25 x margin {peaks[1.25][0]:.2e}, "
          f"{peaks[1.25][1]:.2e}")
    assert peaks[0.8][1] < 0.1 * peaks[0.8][0]  # decays
    assert not peaks[1.25][1] < 1e3  # grows without bound (or overflows)


def test_bad_parameters_are_refused():
    with pytest.raises(BlockError, match="not stable"):
        Admittance(1.0, -1.0, 1.0)
    with pytest.raises(BlockError, match="invertible"):
        Admittance(0.0, 1.0, 1.0)
    with pytest.raises(BlockError, match=r"\(n, 2n\)"):
        PolicyAdmittance([[1.0, 2.0, 3.0]], q0=0.0)
    with pytest.raises(BlockError, match="K1"):
        PolicyAdmittance([[0.0, 1.0]], q0=0.0)
    with pytest.raises(BlockError, match="bandwidth"):
        Admittance.stiffness_only(1.0, bandwidth=0.0)
    with pytest.raises(BlockError, match="different numbers of joints"):
        Admittance([1.0, 1.0], 1.0, [1.0, 1.0, 1.0])
    adm = PolicyAdmittance(paper_K0(1), q0=0.3)
    assert adm.outputs["q_r"].feedthrough == ("q_d",)
    ev = evaluate_block(adm, inputs={"q_d": [0.3], "qd_d": [0.0], "qdd_d": [0.0],
                                     "tau_hat": [0.0], "K": [[0.0, 0.0]]})
    assert np.isnan(ev["qdd_r"]).all()  # a singular K1 at run time: NaN, reported by the engine
