"""Tests of the RBF adaptive inner loop, the computed-torque reference and the tracking analysis.

References and tolerances
-------------------------
* The block (a compiled CasADi graph when evaluated with numpy) is checked
  against eqs. (46), (48), (53), (60) written out entry by entry in plain
  Python (``math.exp``, loops over joints and centres): ``1e-12`` relative,
  a few hundred ulps for sums of ~100 terms; a wrong sign or index is O(1).
* The Lyapunov cancellation (the reason for the update laws' signs) is an
  algebraic identity, checked to ``1e-12``.
* Closed loops against closed forms:
  - learning off, the paper scenario settles where PD without gravity
    compensation balances gravity, ``G(q*) = -K Lambda e``; the decay is
    ``e^{-2 t}`` (``Lambda``) so after 15 s the error is at its equilibrium
    to ~1e-12; checked to 1e-6 relative;
  - adaptive with sigma-modification settles on the floor of
    :func:`~admittance.analysis.tracking.sigma_floor` (neglected terms
    ~1e-3 relative; bound 10 %, the task's);
  - in the late phase of the paper scenario ``v_dot ~ 0`` and ``s v = O(e^2)``,
    so ``W_M`` and ``W_C`` only decay, at the rate ``gamma sigma``: their
    norms fall by ``1 - exp(-gamma sigma T)`` over ``T`` s (checked to 5 %);
  - computed torque with the exact model: ``s`` and then ``e`` decay
    exponentially, so after 15 s the late error is at rounding level
    (< 1e-9), and after 5 s it is ``|e(0)| exp(-5 Lambda)`` (5 %).
* The moving scenario is checked over 10 s at a 2 ms step (the full 20 s at
  1 ms is the script ``python -m admittance.analysis.tracking``); the 2 ms
  and 1 ms runs are compared here and agree to ~4e-6 rad, three orders below
  the errors asserted.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from admittance.analysis.tracking import (
    DEFAULTS,
    approximation_errors,
    compare_controllers,
    desired_trajectory,
    scenario_layers,
    sigma_floor,
    simulate_tracking,
    tracking_diagram,
)
from admittance.blocks import ArmModel, ArmParameters, BlockError, Robot, evaluate_block
from admittance.blocks.computed_torque import ComputedTorque
from admittance.blocks.evaluate import block_parameters
from admittance.blocks.rbf import RBFLayer
from admittance.blocks.rbf_controller import RBFController
from admittance.diagrams import Diagram, simulate

INPUTS = ("q", "qd", "q_r", "qd_r", "qdd_r", "tau_hat")


@pytest.fixture(scope="module")
def model() -> ArmModel:
    return ArmModel(ArmParameters.table1())


@pytest.fixture(scope="module")
def small() -> RBFController:
    """A controller with a small basis (9 + 4 centres), cheap to check by hand."""
    return RBFController(RBFLayer.grid([0.0, -1.0], [1.0, 0.5], 3, width_factor=1.3),
                         RBFLayer.grid([-2.0, -2.0], [2.0, 2.0], 2),
                         K=[7.0, 4.0], Lambda=[1.5, 3.0], gamma_M=2.0, gamma_C=3.0,
                         gamma_G=50.0, sigma_M=0.1, sigma_C=0.2, sigma_G=0.3, name="small")


def random_point(ctrl, seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 0.7, ctrl.state_shape)
    u = {k: rng.uniform(-1.0, 1.0, 2) for k in INPUTS}
    return x, u


def reference(ctrl, x, u):
    """Eqs. (46), (48), (53), (60) entry by entry, with the sign of docs/paper.rst, section 3."""
    p = ctrl.params
    n, zq_l, zqd_l = 2, p["q_layer"], p["qd_layer"]

    def basis(layer, th):
        return [math.exp(-sum(((th[d] - c[d]) / w[d]) ** 2 for d in range(n)))
                for c, w in zip(layer.centres, layer.widths)]

    q, qd, qr, qdr, qddr, th = (list(u[k]) for k in INPUTS)
    K, lam = p["K"], p["Lambda"]
    e = [q[i] - qr[i] for i in range(n)]
    ed = [qd[i] - qdr[i] for i in range(n)]
    s = [ed[i] + lam[i] * e[i] for i in range(n)]
    v = [qdr[i] - lam[i] * e[i] for i in range(n)]
    vd = [qddr[i] - lam[i] * ed[i] for i in range(n)]
    zq = basis(zq_l, q)
    zc = zq + basis(zqd_l, qd)
    nq, nc = len(zq), len(zc)
    a, b = n * n * nq, n * n * (nq + nc)
    WM = [[[x[(i * n + j) * nq + k] for k in range(nq)] for j in range(n)] for i in range(n)]
    WC = [[[x[a + (i * n + j) * nc + k] for k in range(nc)] for j in range(n)]
          for i in range(n)]
    WG = [[x[b + i * nq + k] for k in range(nq)] for i in range(n)]
    M = [[sum(WM[i][j][k] * zq[k] for k in range(nq)) for j in range(n)] for i in range(n)]
    C = [[sum(WC[i][j][k] * zc[k] for k in range(nc)) for j in range(n)] for i in range(n)]
    G = [sum(WG[i][k] * zq[k] for k in range(nq)) for i in range(n)]
    tau = [sum(M[i][j] * vd[j] + C[i][j] * v[j] for j in range(n)) + G[i] + th[i] - K[i] * s[i]
           for i in range(n)]
    dM = [-p["gamma_M"] * (zq[k] * vd[j] * s[i] + p["sigma_M"] * WM[i][j][k])
          for i in range(n) for j in range(n) for k in range(nq)]
    dC = [-p["gamma_C"] * (zc[k] * v[j] * s[i] + p["sigma_C"] * WC[i][j][k])
          for i in range(n) for j in range(n) for k in range(nc)]
    dG = [-p["gamma_G"] * (zq[k] * s[i] + p["sigma_G"] * WG[i][k])
          for i in range(n) for k in range(nq)]
    norms = [math.sqrt(sum(w * w for w in x[lo:hi])) for lo, hi in ((0, a), (a, b),
                                                                      (b, len(x)))]
    return {"tau": tau, "M_hat": M, "C_hat": C, "G_hat": G, "s": s,
            "weight_norms": norms}, dM + dC + dG


# -- the block alone -------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_block_matches_the_paper_equations(small, seed):
    x, u = random_point(small, seed)
    ev = evaluate_block(small, inputs=u, state=x)
    want, dx = reference(small, x, u)
    for port, value in want.items():
        np.testing.assert_allclose(ev[port], value, rtol=1e-12, atol=1e-13, err_msg=port)
    np.testing.assert_allclose(ev.derivative, dx, rtol=1e-12, atol=1e-13)
    print(f"seed {seed}: tau = {ev['tau']}, max |dx| = {np.abs(ev.derivative).max():.3g}")


def test_casadi_trace_equals_numpy(small):
    x, u = random_point(small, 5)
    p = block_parameters(small)
    for sym in (ca.SX, ca.MX):
        X = sym.sym("x", small.state_shape[0])
        U = tuple(sym.sym(k, 2) for k in INPUTS)
        out = small.output(0.0, X, U, p, ca)
        f = ca.Function("f", [X, *U], [*out, small.derivative(0.0, X, U, p, ca)])
        got = f(x, *(u[k] for k in INPUTS))
        ev = evaluate_block(small, inputs=u, state=x)
        for port, value in zip(small.outputs, got[:-1]):
            np.testing.assert_allclose(np.array(value).reshape(ev[port].shape), ev[port],
                                       rtol=1e-13, atol=1e-14, err_msg=port)
        np.testing.assert_allclose(np.array(got[-1]).ravel(), ev.derivative, rtol=1e-13,
                                   atol=1e-14)


def test_feedthrough_is_declared_and_true(small):
    declared = {k: small.outputs[k].feedthrough for k in small.outputs}
    assert declared == {"tau": None, "M_hat": ("q",), "C_hat": ("q", "qd"), "G_hat": ("q",),
                        "s": ("q", "qd", "q_r", "qd_r"), "weight_norms": ()}
    x, u = random_point(small, 7)
    base = evaluate_block(small, inputs=u, state=x)
    for name in INPUTS:
        moved = evaluate_block(small, inputs={**u, name: u[name] + 0.3}, state=x)
        for port, ft in declared.items():
            depends = ft is None or name in ft
            changed = not np.array_equal(moved[port], base[port])
            assert changed == depends, f"{port} vs input {name}"


def test_lyapunov_cancellation(small):
    # V_dot contains -s^T W~^T Z xi - tr(W~^T Q W_hat_dot) per network (xi = v_dot, v, 1).
    # With sigma = 0 the update laws make each pair cancel for ANY weight error W~.
    x, u = random_point(small, 11)
    p0 = {"sigma_M": 0.0, "sigma_C": 0.0, "sigma_G": 0.0}
    dW = evaluate_block(small, inputs=u, state=x, params=p0).derivative
    rng = np.random.default_rng(12)
    Wt = rng.normal(size=small.state_shape)
    dM, dC, dG = small.split_weights(dW)
    tM, tC, tG = small.split_weights(Wt)
    pr = small.params
    lam = pr["Lambda"]
    s = u["qd"] - u["qd_r"] + lam * (u["q"] - u["q_r"])
    v = u["qd_r"] - lam * (u["q"] - u["q_r"])
    vd = u["qdd_r"] - lam * (u["qd"] - u["qd_r"])
    zq = pr["q_layer"](u["q"])
    zc = np.concatenate([zq, pr["qd_layer"](u["qd"])])
    for tw, dw, z, xi, g in ((tM, dM, zq, vd, pr["gamma_M"]), (tC, dC, zc, v, pr["gamma_C"])):
        coupling = s @ (tw @ z) @ xi          # s^T (W~^T Z) xi
        update = np.sum(tw * dw) / g          # tr(W~^T Q W_hat_dot), Q = 1 / gamma
        assert abs(coupling + update) < 1e-12 * max(1.0, abs(coupling))
    coupling = s @ (tG @ zq)
    assert abs(coupling + np.sum(tG * dG) / pr["gamma_G"]) < 1e-12 * max(1.0, abs(coupling))
    # sigma adds exactly -gamma sigma W_hat
    d_sigma = evaluate_block(small, inputs=u, state=x).derivative - dW
    gains = np.concatenate([np.full(s_, -pr[f"gamma_{k}"] * pr[f"sigma_{k}"])
                            for s_, k in zip(small._sizes, "MCG")])
    np.testing.assert_allclose(d_sigma, gains * x, rtol=1e-12, atol=1e-14)


def test_tau_hat_is_added_and_defaults_to_zero(small):
    x, u = random_point(small, 3)
    with_hat = evaluate_block(small, inputs=u, state=x)["tau"]
    u0 = {k: v for k, v in u.items() if k != "tau_hat"}
    without = evaluate_block(small, inputs=u0, state=x)["tau"]
    np.testing.assert_allclose(with_hat - without, u["tau_hat"], rtol=1e-13, atol=1e-14)


def test_split_weights_round_trip(small):
    x, _ = random_point(small, 4)
    WM, WC, WG = small.split_weights(x)
    assert WM.shape == (2, 2, 9) and WC.shape == (2, 2, 13) and WG.shape == (2, 9)
    np.testing.assert_array_equal(np.concatenate([WM.ravel(), WC.ravel(), WG.ravel()]), x)
    assert small.split_weights(np.tile(x, (5, 1)))[0].shape == (5, 2, 2, 9)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"K": 0.5}, "> 1/2"), ({"K": [10.0, 0.2]}, "> 1/2"), ({"K": [1, 2, 3]}, "per-joint"),
    ({"Lambda": 0.0}, "> 0"), ({"Lambda": np.nan}, "finite"),
    ({"gamma_G": -1.0}, "adaptation gain"), ({"gamma_M": "fast"}, "real scalar"),
    ({"sigma_C": -1e-3}, "sigma"), ({"sigma_G": np.inf}, "finite"),
    ({"q_layer": "grid"}, "RBFLayer"),
    ({"q_layer": RBFLayer.grid([0, 0, 0], [1, 1, 1], 2)}, "dimension"),
])
def test_bad_parameters_raise(kwargs, match):
    with pytest.raises(BlockError, match=match):
        RBFController(**kwargs)


def test_bad_overrides_raise_at_simulate():
    d = tracking_diagram("adaptive", "paper")
    for params, match in (({"controller.K": 0.1}, "> 1/2"),
                          ({"controller.gamma_C": -2.0}, ">= 0"),
                          ({"controller.q_layer": RBFLayer.grid([0, 0], [1, 1], 3)}, "49")):
        with pytest.raises(BlockError, match=match):
            simulate(d, 0.01, params=params)
    with pytest.raises(BlockError, match="> 0"):
        ComputedTorque(K=-1.0)
    with pytest.raises(ValueError, match="controller"):
        tracking_diagram("pid")
    with pytest.raises(ValueError, match="unknown gains"):
        tracking_diagram("adaptive", Kp=3.0)


def test_computed_torque_gives_the_sliding_dynamics(model):
    # With the exact model, the arm's acceleration under computed torque satisfies
    # M s_dot + C s + K s = tau_hat - tau_ext, eq. (49) with zero model error.
    ct = ComputedTorque(model, K=[6.0, 9.0], Lambda=[2.0, 0.5])
    rng = np.random.default_rng(8)
    for _ in range(5):
        u = {k: rng.uniform(-1, 1, 2) for k in INPUTS}
        tau_ext = rng.uniform(-1, 1, 2)
        tau = evaluate_block(ct, inputs=u)["tau"]
        q, qd = u["q"], u["qd"]
        qdd = model.qdd(q, qd, tau, tau_ext)
        lam = np.array([2.0, 0.5])
        s = qd - u["qd_r"] + lam * (q - u["q_r"])
        sd = qdd - u["qdd_r"] + lam * (qd - u["qd_r"])
        lhs = model.M(q) @ sd + model.C(q, qd) @ s + np.array([6.0, 9.0]) * s
        np.testing.assert_allclose(lhs, u["tau_hat"] - tau_ext, rtol=1e-10, atol=1e-12)


def loaded_loop(model, load, tau_hat):
    d = Diagram("loaded")
    des = d.add(desired_trajectory("paper"))
    ct = d.add(ComputedTorque(model, K=DEFAULTS["K"], Lambda=DEFAULTS["Lambda"], name="controller"))
    robot = d.add(Robot(model, q0=[2.6, -2.6], name="robot"))
    for src, dst in (("q_d", "q_r"), ("qd_d", "qd_r"), ("qdd_d", "qdd_r")):
        d.connect(des.outputs[src], ct.inputs[dst])
    d.connect(robot.outputs.q, ct.inputs.q)
    d.connect(robot.outputs.qd, ct.inputs.qd)
    d.connect(ct.outputs.tau, robot.inputs.tau)
    d.fix_input(robot.inputs.tau_ext, load)
    d.fix_input(ct.inputs.tau_hat, tau_hat)
    return simulate(d, 10.0, dt=2e-3, log_every=5)


def test_tau_hat_sign_against_a_load(model):
    # tau_ext is a load (eq. 4): tau_hat = tau_ext removes it; the opposite sign doubles
    # it: at rest M s_dot + C s + K s = tau_hat - tau_ext gives e = (tau_hat - tau_ext)
    # / (K Lambda) exactly (C(q, 0) = 0).
    load = np.array([1.0, -0.5])
    right = loaded_loop(model, load, load)
    wrong = loaded_loop(model, load, -load)
    e_right = right["robot.q"][-1] - right["desired.q_d"][-1]
    e_wrong = wrong["robot.q"][-1] - wrong["desired.q_d"][-1]
    predicted = -2 * load / (DEFAULTS["K"] * DEFAULTS["Lambda"])
    print(f"load {load} N m: error with tau_hat = tau_ext {e_right}, with -tau_ext {e_wrong} "
          f"(predicted {predicted})")
    assert np.all(np.abs(e_right) < 1e-7)
    np.testing.assert_allclose(e_wrong, predicted, rtol=1e-5)


# -- closed loops ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def paper():
    return compare_controllers("paper", 20.0, dt=1e-3)


def test_paper_scenario(paper, model):
    print(paper.summary())
    e = paper.late_error
    assert np.all(e["adaptive"] < 0.01)
    assert np.all(paper.factor_learning_off >= 10)
    assert np.all(e["computed_torque"] < 1e-9)
    # learning off = PD without gravity compensation: G(q*) = -K Lambda (q* - q_r)
    qr, e_pd = np.array([0.3, 0.0]), np.zeros(2)
    for _ in range(50):
        e_pd = -model.G(qr + e_pd) / (DEFAULTS["K"] * DEFAULTS["Lambda"])
    print(f"learning off: closed-form rest error {np.abs(e_pd)}, simulated {e['learning_off']}")
    np.testing.assert_allclose(e["learning_off"], np.abs(e_pd), rtol=1e-6)
    # tau(0) = -K s(0) with the weights at zero; later torques are smaller
    s0 = np.array([0.2, 0.3]) + DEFAULTS["Lambda"] * (np.array([2.6, -2.6]) - [0.5, 0.3])
    assert math.isclose(paper.peak_torque["adaptive"], DEFAULTS["K"] * np.abs(s0).max(),
                        rel_tol=1e-12)


def test_paper_scenario_sits_on_the_sigma_floor(paper):
    floor = sigma_floor([0.3, 0.0], q_layer=scenario_layers("paper")[0])
    ratio = paper.late_error["adaptive"] / np.abs(floor)
    res = paper.results["adaptive"]
    final = res["robot.q"][-1] - res["desired.q_d"][-1]
    print(f"sigma floor: predicted {floor}, simulated final error {final}, ratio {ratio}")
    assert np.all(np.abs(ratio - 1) < 0.10)
    assert np.all(np.sign(final) == np.sign(floor))   # the arm sags (e has the sign of -G)


def test_paper_scenario_weights_level_off(paper):
    g = DEFAULTS
    decay = 1 - np.exp(-np.array([g["gamma_M"] * g["sigma_M"], g["gamma_C"] * g["sigma_C"]])
                       * paper.window)
    print(f"weight norms {paper.weight_norms}, drift {paper.weight_drift} (M, C predicted "
          f"{decay}), growth {paper.weight_growth}")
    np.testing.assert_allclose(paper.weight_drift[:2], decay, rtol=0.05)
    assert paper.weight_drift[2] < 0.01
    assert np.all(paper.weight_growth <= 1.0 + 1e-9)
    norms = paper.results["adaptive"]["controller.weight_norms"]
    assert np.all(np.isfinite(norms)) and norms.max() < 10.0


def test_paper_scenario_approximation_is_partial(paper):
    # What the docs claim: G_hat ends close to G where the arm rests (it is what holds
    # the arm), the matrices M_hat, C_hat do not approach M, C.
    approx = approximation_errors(paper.results["adaptive"], Lambda=DEFAULTS["Lambda"])
    late = approx.t >= 15.0
    print(f"late relative errors: M {approx.M[late].max():.3f}, C {approx.C[late].max():.3f}, "
          f"G {approx.G[late].max():.4f}, torque {approx.torque[late].max():.4f}")
    assert approx.G[late].max() < 0.02
    assert approx.M[late].min() > 0.3


@pytest.fixture(scope="module")
def moving():
    return compare_controllers("moving", 10.0, dt=2e-3, window=5.0)


def test_moving_scenario(moving):
    print(moving.summary())
    assert np.all(moving.late_error["adaptive"] < 0.01)
    assert np.all(moving.factor_learning_off >= 20)
    # computed torque: s dies within ~0.1 s, then e_dot = -Lambda e, so at the start of
    # the window the error is |e(0)| exp(-Lambda (T - window)) (e(0) = 1.4 rad per joint)
    envelope = 1.4 * np.exp(-DEFAULTS["Lambda"] * (moving.t_final - moving.window))
    np.testing.assert_allclose(moving.late_error["computed_torque"], envelope, rtol=0.05)
    assert moving.peak_torque["adaptive"] < 50.0
    norms = moving.results["adaptive"]["controller.weight_norms"]
    assert np.all(np.isfinite(norms)) and norms.max() < 10.0
    assert np.all(moving.weight_growth < 1.5)


def test_coarse_step_agrees_with_1ms():
    a = simulate_tracking("adaptive", "moving", 2.0, dt=1e-3, log_every=10)
    b = simulate_tracking("adaptive", "moving", 2.0, dt=2e-3, log_every=5)
    diff = np.abs(a["robot.q"] - b["robot.q"]).max()
    print(f"moving scenario, 2 s: max |q(1 ms) - q(2 ms)| = {diff:.2e} rad")
    assert diff < 1e-4


def test_learning_off_basis_does_not_matter():
    full = tracking_diagram("learning_off", "paper", q_layer=scenario_layers("paper")[0],
                            qd_layer=scenario_layers("paper")[1])
    a = simulate(full, 0.3, dt=1e-3)
    b = simulate(tracking_diagram("learning_off", "paper"), 0.3, dt=1e-3)
    np.testing.assert_array_equal(a["robot.q"], b["robot.q"])
    np.testing.assert_array_equal(a["controller.tau"], b["controller.tau"])
    assert np.all(a["controller.weight_norms"] == 0)


def test_the_scenario_defaults_of_the_inner_loop_are_the_controllers():
    # one source of numbers: the controller's DEFAULT_GAINS; the study schema repeats
    # them (scenarios load without the blocks) and must agree
    from admittance.analysis.scenario import default_scenario
    from admittance.analysis.tracking import DEFAULTS
    from admittance.blocks.rbf_controller import DEFAULT_GAINS

    inner = default_scenario()["inner_loop"]
    assert {k: inner[k] for k in DEFAULT_GAINS} == DEFAULT_GAINS
    assert DEFAULTS == DEFAULT_GAINS
