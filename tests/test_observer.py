"""Tests of the generalized-momentum observer (paper eqs. 10-23).

Tolerances
----------
* The closed forms of the gain (``L1 = sqrt(2) w_o``, ``L2 = -w_o^2`` from
  ``lqe`` with ``Q_tau / R_c = w_o^4``; the scalar filter ARE solved by hand)
  are checked to 1e-9 relative: the Riccati solver is accurate to ~1e-12.
* With the observer's model equal to the plant's and no noise, the
  estimation error obeys the linear error dynamics exactly, whatever the arm
  does.  RK4 at ``w_o dt <= 0.05`` integrates it to ~1e-7 relative, so the
  measured decay rate, the steady-state offset and the response to a
  sinusoid must match the prediction of the gain well inside the 5 % asked
  for (measured: ~1e-6).
* Noise: the RMS error is a statistic of a finite record (~4000 samples, a
  correlation time of 7-30 ms): about 5-10 % sampling scatter, so the
  measured RMS must lie within 25 % of the exact stationary value computed
  from the ZOH discretization of the noise-to-estimate filter.
"""

from __future__ import annotations

import casadi as ca
import control as ct
import numpy as np
import pytest
from scipy.linalg import solve_continuous_are, solve_discrete_lyapunov

from admittance.blocks import (
    ArmModel,
    ArmParameters,
    BlockError,
    Constant,
    PDGravity,
    Robot,
    Signal,
    Sine,
    Sum,
    ZeroOrderHold,
    evaluate_block,
)
from admittance.blocks.evaluate import block_parameters
from admittance.blocks.namespaces import casadi_xp
from admittance.blocks.observer import (
    DEFAULT_BANDWIDTH,
    MomentumObserver,
    ObserverGain,
    bandwidth_gain,
    gain_from_matrices,
    observer_gain,
    observer_transfer,
)
from admittance.diagrams import Diagram, simulate

# The CasADi array namespace: what the compiled backend hands the blocks.
CASADI_XP = casadi_xp
Q_START = np.array([0.4, 0.6])


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel(ArmParameters.table1())


def observed_arm(arm, tau_ext_source, observers, *, moving=True, qd_noise=None, dt=1e-3,
                 q0=Q_START):
    """Table I arm under PD + gravity (plus a sinusoidal feed-forward that keeps it moving),
    loaded by ``tau_ext_source``; every observer reads ``tau``, ``q`` and ``qd`` (plus a
    held noise sequence when given, one per observer)."""
    d = Diagram("observed_arm")
    d.add(Robot(arm, q0=q0, name="robot"))
    # lightly damped while it is to move, well damped when it is to settle
    d.add(PDGravity(arm, kp=30.0, kd=3.0 if moving else 10.0, name="ctrl"))
    d.add(Constant(Q_START + 0.2, unit="rad", name="q_d"), Constant(np.zeros(2), name="qd_d"))
    d.connect("q_d.y", "ctrl.q_d")
    d.connect("qd_d.y", "ctrl.qd_d")
    if moving:
        d.add(Sine([1.5, 0.6], frequency=[7.0, 11.0], unit="N m", name="wiggle"))
        d.connect("wiggle.y", "ctrl.tau_ff")
    d.connect("robot.q", "ctrl.q")
    d.connect("robot.qd", "ctrl.qd")
    d.connect("ctrl.tau", "robot.tau")
    d.add(tau_ext_source)
    d.connect(f"{tau_ext_source.name}.y", "robot.tau_ext")
    for k, obs in enumerate(observers):
        d.add(obs)
        d.connect("ctrl.tau", f"{obs.name}.tau")
        d.connect("robot.q", f"{obs.name}.q")
        if qd_noise is None or qd_noise[k] is None:
            d.connect("robot.qd", f"{obs.name}.qd")
            continue
        seq = qd_noise[k]
        # Independent samples, one per step: the hold reads the sequence exactly at t_k.
        d.add(Signal(lambda t, seq=seq: seq[round(t / dt)], shape=2, name=f"seq{k}"),
              ZeroOrderHold(dt, 2, unit="rad/s", name=f"hold{k}"),
              Sum("++", 2, unit="rad/s", name=f"noisy{k}"))
        d.connect(f"seq{k}.y", f"hold{k}.u")
        d.connect("robot.qd", f"noisy{k}.u0")
        d.connect(f"hold{k}.y", f"noisy{k}.u1")
        d.connect(f"noisy{k}.y", f"{obs.name}.qd")
    return d


# -- the gain --------------------------------------------------------------------------------


@pytest.mark.parametrize("w_o", [50.0, 200.0, 2000.0])
def test_lqe_gain_is_the_butterworth_closed_form(w_o):
    g = bandwidth_gain(2, w_o)
    print(f"w_o = {w_o}: L1 = {np.diag(g.L1)}, L2 = {np.diag(g.L2)}, eig = {g.eigenvalues}")
    np.testing.assert_allclose(g.L1, np.sqrt(2) * w_o * np.eye(2), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(g.L2, -w_o**2 * np.eye(2), rtol=1e-9, atol=1e-9 * w_o**2)
    np.testing.assert_allclose(g.decay_rate, w_o / np.sqrt(2), rtol=1e-9)
    # L = P C^T R^-1 with P the filter ARE solution (eqs. 20-21), checked with scipy
    A_c, C_c = np.array([[0.0, -1.0], [0.0, 0.0]]), np.array([[1.0, 0.0]])
    P = solve_continuous_are(A_c.T, C_c.T, np.diag([0.0, w_o**4]), np.eye(1))
    np.testing.assert_allclose(g.L[[0, 2], 0], (P @ C_c.T).ravel(), rtol=1e-9)


def test_general_covariances_and_torque_model():
    Q_tau, R_c, a = np.diag([3e6, 1e5]), np.diag([2.0, 0.5]), np.array([-20.0, -5.0])
    g = observer_gain(2, Q_tau, R_c, A_tau=a)
    for j in range(2):  # decoupled: each joint's 2-state filter ARE, solved by scipy
        A_c = np.array([[0.0, -1.0], [0.0, a[j]]])
        P = solve_continuous_are(A_c.T, np.array([[1.0], [0.0]]), np.diag([0.0, Q_tau[j, j]]),
                                 np.array([[R_c[j, j]]]))
        L = P[:, 0] / R_c[j, j]
        np.testing.assert_allclose([g.L1[j, j], g.L2[j, j]], L, rtol=1e-9)
    assert np.all(g.eigenvalues.real < 0)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(g.error_matrix)),
                               g.eigenvalues, rtol=1e-12)


def test_transfer_function_matches_the_closed_form():
    g = gain_from_matrices(50.0, -2500.0, n=2)
    H = observer_transfer(g, joint=1)
    ss = observer_transfer(g)
    for w in (0.0, 10.0, 50.0, 300.0):
        s = 1j * w
        closed = 2500.0 / (s**2 + 50.0 * s + 2500.0)
        np.testing.assert_allclose(complex(H(s)), closed, rtol=1e-12)
        np.testing.assert_allclose(ss(s), closed * np.eye(2), rtol=1e-12, atol=1e-14)
    # eigenvalues of A_c - L C_c are the poles of H
    np.testing.assert_allclose(np.sort_complex(ss.poles()), g.eigenvalues, rtol=1e-9)


@pytest.mark.parametrize(("call", "match"), [
    (lambda: observer_gain(2, -1.0, 1.0), "Q_tau must be positive definite"),
    (lambda: observer_gain(2, [1e6, 0.0], 1.0), "Q_tau must be positive definite"),
    (lambda: observer_gain(2, 1e6, 0.0), "R_c must be positive definite"),
    (lambda: observer_gain(2, 1e6, [[1.0, 2.0], [2.0, 1.0]]), "R_c must be positive definite"),
    (lambda: observer_gain(2, 1e6, [[1.0, 0.1], [0.0, 1.0]]), "R_c must be symmetric"),
    (lambda: observer_gain(2, 1e6, 1.0, A_tau=[-1.0, 0.5]), "A_tau must be zero .* or Hurwitz"),
    (lambda: observer_gain(2, np.ones(3), 1.0), r"Q_tau has shape \(3,\)"),
    (lambda: observer_gain(0, 1.0, 1.0), "n = 0 must be a positive integer"),
    (lambda: observer_gain(2, np.nan, 1.0), "non-finite"),
    (lambda: bandwidth_gain(2, -5.0), "w_o = -5.0 must be a positive"),
    (lambda: gain_from_matrices(50.0, 2500.0), "error dynamics .* are not stable"),
    (lambda: gain_from_matrices([1.0, 2.0], 1.0, n=3), "different numbers of joints"),
])
def test_invalid_tunings_raise(call, match):
    with pytest.raises(ValueError, match=match) as err:
        call()
    print(err.value)


def test_block_construction_errors(arm):
    one = ArmModel(ArmParameters([1.0], [0.3], [0.15], [0.01]))
    with pytest.raises(BlockError, match="gain' is for 1 joints but the model has 2"):
        MomentumObserver(arm, bandwidth_gain(1, 100.0), name="obs")
    with pytest.raises(BlockError, match="must be an ObserverGain"):
        MomentumObserver(arm, np.ones((4, 2)), name="obs")
    with pytest.raises(BlockError, match="block 'obs'.*w_o = 0.0"):
        MomentumObserver.from_bandwidth(0.0, arm, name="obs")
    obs = MomentumObserver(arm, name="obs")
    with pytest.raises(BlockError, match="'model' has 1 joints"):
        block_parameters(obs, {"model": one})


# -- the block -------------------------------------------------------------------------------


def test_block_ports_defaults_and_reference_gain(arm):
    obs = MomentumObserver(arm)
    assert list(obs.inputs) == ["tau", "q", "qd"]
    assert list(obs.outputs) == ["tau_hat", "p_hat"]
    assert all(port.feedthrough == () for port in obs.outputs.values())
    np.testing.assert_allclose(obs.gain.L1, bandwidth_gain(2, DEFAULT_BANDWIDTH).L1)
    assert isinstance(MomentumObserver.from_bandwidth(80.0, arm).gain, ObserverGain)
    # the hand-written observer of the reference loop, term by term (eqs. 17, 19)
    obs = MomentumObserver(arm, gain_from_matrices(50.0, -2500.0, n=2))
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, qd, tau, z = (rng.uniform(-2, 2, k) for k in (2, 2, 2, 4))
        ev = evaluate_block(obs, inputs={"tau": tau, "q": q, "qd": qd}, state=z)
        r = arm.M(q) @ qd - z[:2]
        u = tau + arm.C(q, qd).T @ qd - arm.G(q)
        ref = np.concatenate((u - z[2:] + 50.0 * r, -2500.0 * r))
        np.testing.assert_allclose(ev.derivative, ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(ev["tau_hat"], z[2:])
        np.testing.assert_array_equal(ev["p_hat"], z[:2])


def test_casadi_trace_matches_numpy(arm):
    obs = MomentumObserver(arm, observer_gain(2, [1e8, 4e8], [1.0, 2.0], A_tau=[-3.0, -1.0]))
    p = block_parameters(obs)
    x, tau, q, qd = (ca.MX.sym(s, k) for s, k in (("x", 4), ("tau", 2), ("q", 2), ("qd", 2)))
    outs = obs.output(0.0, x, (tau, q, qd), p, CASADI_XP)
    der = obs.derivative(0.0, x, (tau, q, qd), p, CASADI_XP)
    traced = ca.Function("observer", [x, tau, q, qd], [*outs, der])
    rng = np.random.default_rng(1)
    for _ in range(5):
        xv, tv, qv, qdv = (rng.uniform(-2, 2, k) for k in (4, 2, 2, 2))
        num = evaluate_block(obs, inputs={"tau": tv, "q": qv, "qd": qdv}, state=xv)
        for sym, ref in zip(traced(xv, tv, qv, qdv), [*num.outputs.values(), num.derivative]):
            np.testing.assert_allclose(sym.full().ravel(), ref, rtol=1e-12, atol=1e-9)


# -- convergence on the moving arm -------------------------------------------------------------


def test_constant_torque_error_decays_at_the_predicted_rate(arm):
    tau_ext = np.array([0.5, -0.3])
    butter = MomentumObserver.from_bandwidth(200.0, arm, name="butter")
    # a negative A_tau with a low Q_tau / R_c gives two real error poles (-33.5, -298.1)
    real = MomentumObserver(arm, observer_gain(2, 100.0**4, 1.0, A_tau=-300.0), name="real")
    d = observed_arm(arm, Constant(tau_ext, unit="N m", name="load"), [butter, real])
    res = simulate(d, 0.4, dt=1e-4)
    t = res.t

    # Butterworth pair sigma +- j omega: e(t + 2 pi / omega) = exp(2 pi sigma / omega) e(t)
    sigma, omega = butter.gain.eigenvalues[0].real, abs(butter.gain.eigenvalues[0].imag)
    period = round(2 * np.pi / omega / 1e-4)
    err = res["butter.tau_hat"] - tau_ext
    sel = np.arange(50, 450)  # 5 ms to 45 ms: above the solver's error floor
    for j in range(2):
        e0, e1 = err[sel, j], err[sel + period, j]
        ok = np.abs(e0) > 1e-3 * np.max(np.abs(e0))  # away from zero crossings
        ratio = np.median(np.log(np.abs(e1[ok] / e0[ok])))
        rate = -ratio / (t[period] - t[0])
        print(f"Butterworth joint {j}: measured decay rate {rate:.4f}/s, predicted "
              f"{butter.gain.decay_rate:.4f}/s")
        assert rate == pytest.approx(butter.gain.decay_rate, rel=0.05)
        assert rate == pytest.approx(-sigma, rel=1e-3)  # in fact far closer than 5 %

    # real poles: the error settles to the offset (H(0) - 1) tau_ext, then decays as exp(-33.5 t)
    g = real.gain
    l1, l2, a = g.L1[0, 0], g.L2[0, 0], g.A_tau[0, 0]
    dc = -l2 / (-a * l1 - l2)  # H(0), closed form
    e_inf = (dc - 1.0) * tau_ext
    err = res["real.tau_hat"] - tau_ext
    np.testing.assert_allclose(err[-1], e_inf, rtol=1e-4)
    late = (t > 0.08) & (t < 0.3)
    for j in range(2):
        slope = np.polyfit(t[late], np.log(np.abs(err[late, j] - e_inf[j])), 1)[0]
        print(f"real poles joint {j}: measured rate {-slope:.4f}/s, predicted "
              f"{g.decay_rate:.4f}/s; offset {err[-1, j]:.6f} (predicted {e_inf[j]:.6f})")
        assert -slope == pytest.approx(g.decay_rate, rel=0.05)
    # the arm really moved: the Coriolis and gravity terms of eq. 17 were exercised
    assert np.ptp(res["robot.qd"], axis=0).min() > 0.5


def test_sinusoidal_torque_amplitude_and_phase_follow_H(arm):
    amp, w = np.array([0.5, 0.3]), 40.0
    obs = MomentumObserver(arm, name="obs")  # default tuning, w_o = 200 rad/s
    d = observed_arm(arm, Sine(amp, frequency=w, unit="N m", name="load"), [obs])
    res = simulate(d, 0.5, dt=2e-4)
    t = res.t
    err = res["obs.tau_hat"] - res["load.y"]
    # after the transient (>= 25 decay times), fit e = a sin(w t) + b cos(w t) over 2 periods
    sel = t >= t[-1] - 4 * np.pi / w - 1e-9
    basis = np.column_stack([np.sin(w * t[sel]), np.cos(w * t[sel])])
    H = complex(observer_transfer(obs.gain, joint=0)(1j * w))
    predicted = H - 1.0  # error phasor per unit amplitude: e = Im{(H - 1) A e^{jwt}}
    for j in range(2):
        (a, b), *_ = np.linalg.lstsq(basis, err[sel, j], rcond=None)
        measured = complex(a, b) / amp[j]
        print(f"joint {j}: error amplitude {abs(measured):.6f} (H predicts "
              f"{abs(predicted):.6f}), phase {np.angle(measured):.6f} rad "
              f"({np.angle(predicted):.6f})")
        assert abs(measured - predicted) < 0.05 * abs(predicted)
        assert abs(measured) == pytest.approx(abs(predicted), rel=0.05)
        assert np.angle(measured) == pytest.approx(np.angle(predicted), rel=0.05)
        # and the estimate itself: amplitude |H| A, phase of H
        est = np.linalg.lstsq(basis, res["obs.tau_hat"][sel, j], rcond=None)[0] / amp[j]
        assert abs(complex(*est) - H) < 0.05 * abs(H - 1.0)


# -- measurement noise -------------------------------------------------------------------------


def _stationary_rms(gain, M, sigma, dt):
    """Exact stationary RMS of tau_hat's noise for white qd noise of std sigma held per
    step: the noise on p is M n; it reaches tau_hat through L2 s / (s^2 + L1 s - L2)."""
    l1, l2 = gain.L1[0, 0], gain.L2[0, 0]
    Tv = ct.ss(ct.tf([l2, 0.0], [1.0, l1, -l2]))
    Td = ct.c2d(Tv, dt, method="zoh")  # exact for a piecewise-constant input
    X = solve_discrete_lyapunov(Td.A, Td.B @ Td.B.T)
    var = float((Td.C @ X @ Td.C.T)[0, 0])  # per unit input variance
    return sigma * np.sqrt(var * np.diag(M @ M.T))


def test_qd_noise_raises_the_rms_error_and_a_lower_bandwidth_lowers_it(arm):
    dt, t_final, sigmas, bands = 1e-3, 3.0, [1e-3, 4e-3], [200.0, 50.0]
    rng = np.random.default_rng(7)
    steps = round(t_final / dt) + 2
    observers, noises = [], []
    for k, sigma in enumerate(sigmas):
        seq = rng.standard_normal((steps, 2)) * sigma
        for w_o in bands:
            observers.append(MomentumObserver.from_bandwidth(w_o, arm, name=f"obs{k}_{int(w_o)}"))
            noises.append(seq)
    load = np.array([0.5, -0.3])
    rest = Q_START + 0.2 - load / 30.0  # where the PD spring (kp = 30) balances the load
    d = observed_arm(arm, Constant(load, unit="N m", name="load"), observers, moving=False,
                     qd_noise=noises, dt=dt, q0=rest)
    res = simulate(d, t_final, dt=dt)
    late = res.t >= 0.5
    M = arm.M(res["robot.q"][-1])
    print("arm motion after 0.5 s:", np.ptp(res["robot.q"][late], axis=0), "rad")
    assert np.ptp(res["robot.q"][late], axis=0).max() < 1e-9  # the arm is at rest
    rms = {}
    for k, sigma in enumerate(sigmas):
        for w_o in bands:
            obs = f"obs{k}_{int(w_o)}"
            err = res[f"{obs}.tau_hat"][late] - load
            rms[sigma, w_o] = np.sqrt(np.mean(err**2, axis=0))
            pred = _stationary_rms(bandwidth_gain(2, w_o), M, sigma, dt)
            print(f"sigma {sigma:.0e} rad/s, w_o {w_o:5.0f} rad/s: RMS error "
                  f"{np.array2string(rms[sigma, w_o], precision=4)} N m, predicted "
                  f"{np.array2string(pred, precision=4)}")
            np.testing.assert_allclose(rms[sigma, w_o], pred, rtol=0.25)
    for w_o in bands:  # grows with the noise (in proportion: the map is linear) ...
        assert np.all(rms[sigmas[0], w_o] < rms[sigmas[1], w_o])
    for sigma in sigmas:  # ... and shrinks with the bandwidth (about as w_o^1.5)
        assert np.all(rms[sigma, 50.0] < 0.25 * rms[sigma, 200.0])


def test_compiled_backend_gives_the_numeric_result(arm):
    obs = MomentumObserver(arm, observer_gain(2, 1e8, 1.0, A_tau=-3.0), name="obs")
    d = observed_arm(arm, Sine([0.5, 0.3], frequency=40.0, unit="N m", name="load"), [obs])
    a = simulate(d, 0.1, dt=1e-4)
    b = simulate(d, 0.1, dt=1e-4, backend="compiled")
    assert b.meta["backend"] == "compiled"
    diff = max(np.abs(a[f"obs.{port}"] - b[f"obs.{port}"]).max() for port in ("tau_hat", "p_hat"))
    print(f"numeric vs compiled observer: max difference {diff:.1e}")
    assert diff < 1e-12
