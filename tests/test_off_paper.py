"""Off the paper: scenarios the schema accepts run on the default settings, or are refused
before they run, naming the key."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from admittance.analysis.preflight import (
    ADAPTATION_MARGIN,
    adaptation_factor,
    admittance_loop_poles,
    admittance_transient,
    check_runnable,
    choose_bandwidth,
    preflight,
    rk4_factor,
    startup_transients,
)
from admittance.analysis.reproduce import (
    _lqr,
    quick_scenario,
    run_learning,
    run_tracking,
    value_tag,
)
from admittance.analysis.scenario import ScenarioError, default_scenario, parse_scenario

#: The 3-link arm of the box (the benchmark's): three masses, lengths and inertias.
THREE_LINK = {"masses": [2.0, 1.5, 1.0], "lengths": [0.3, 0.25, 0.2],
              "inertias": [0.03, 0.02, 0.01]}


def test_the_paper_scenario_keeps_its_numerics():
    w, why = choose_bandwidth(default_scenario())
    assert w == 10.0 and "paper" in why
    pf = check_runnable(default_scenario())
    assert pf.ok and pf.dt == 1e-3
    # its start-ups are the tightest transients, with the margin "auto" asks for
    factors = {tr.label: tr.factor for tr in pf.adaptation}
    assert min(factors.values()) == pytest.approx(1.31, abs=0.01)
    assert min(factors.values()) >= ADAPTATION_MARGIN


def test_loop_poles_against_python_control():
    """The admittance-loop polynomial against the closed loop built by python-control
    from its three transfer functions (filter, observer, environment) in feedback."""
    import control as ct

    K1, w, wo, C, G = -0.3, 7.0, 150.0, 0.02, 3.0
    L1, L2 = 2**0.5 * wo, -wo**2
    s = ct.tf("s")
    loop = (w**2 / (s + w) ** 2) * (-L2 / (s**2 + L1 * s - L2)) * (C * s + G) * (1 / K1)
    ref = np.sort_complex(ct.poles(ct.feedback(1, -loop)))  # 1 - L = 0: positive feedback
    ours = np.sort_complex(admittance_loop_poles(K1, w, L1, L2, C, G))
    np.testing.assert_allclose(ours, ref, rtol=1e-9)


@pytest.mark.parametrize("data,key", [
    ({"solver": {"dt": 1e-12}}, "solver.dt"),
    ({"durations": {"tracking": 1e9}}, "durations.tracking"),
    ({"environment": {"damping": 0.0105, "stiffness": 9.7}, "cost": {"Q": 0.12, "R": 1.14},
      "admittance": {"bandwidth": 10.0}}, "admittance.bandwidth"),
    ({"solver": {"dt": 0.005}, "observer": {"bandwidth": 150.0},
      "admittance": {"bandwidth": 200.0}}, "solver.dt"),
    ({"inner_loop": {"K": 60.0}}, "solver.dt"),   # -K/m alone leaves RK4's region
])
def test_unrunnable_scenarios_are_refused_before_running(data, key):
    with pytest.raises(ScenarioError) as err:
        check_runnable(parse_scenario(data))
    assert err.value.key == key, str(err.value)


@pytest.mark.parametrize("data,key", [
    ({"cost": {"Q": [1.0] * 101}}, "cost.Q"),
    ({"cost": {"Q": [1.0, 2.0, 1.0]}}, "cost.Q"),
    ({"inner_loop": {"q_centres": 99999999999999999999}}, "inner_loop.q_centres"),
    ({"inner_loop": {"q_centres": 20}, "environment": {"rest": [0.0, 0.1, 0.2]},
      "desired": {"amplitude": [0.1, 0.1, 0.1]},
      "robot": {"masses": [1.0] * 3, "lengths": [0.2] * 3, "inertias": [0.01] * 3,
                "q0": [0.0] * 3}}, "inner_loop.q_centres"),
])
def test_the_schema_refuses_oversized_or_repeated_values(data, key):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data)
    assert err.value.key == key


def test_value_tags_are_names_and_distinct():
    values = [0.5, 0.05, 1e-5, 2e6, 1.0, 1.0000000000000002, 2.5e-300]
    tags = [value_tag(v) for v in values]
    assert len(set(tags)) == len(tags)
    assert all(t.replace("_", "a").isalnum() for t in tags)


def test_rk4_factor_on_the_axes():
    assert rk4_factor([2j]) == pytest.approx(2**0.5, rel=1e-9)       # |z| < 2 sqrt(2)
    assert rk4_factor([-1.0]) == pytest.approx(2.7853, abs=1e-4)      # z > -2.785
    assert rk4_factor([-0.5, 3j]) == pytest.approx(2 * 2**0.5 / 3, rel=1e-9)
    assert rk4_factor([]) == 16.0


def test_the_adaptation_rate_collects_every_joint():
    """The controller's own update laws: the networks' torque changes at
    ``-(gamma_M |Z|^2 ||v_dot||^2 + gamma_C |Z_c|^2 ||v||^2 + gamma_G |Z|^2) s``, the norms
    over all joints (the bandwidth rule once took the largest joint instead)."""
    from admittance.blocks import evaluate_block
    from admittance.diagrams.fig2 import inner_loop_controller, rbf_layers

    s = parse_scenario({"robot": dict(THREE_LINK, q0=[0.3, -0.2, 0.5]),
                        "environment": {"rest": [0.1, -0.1, 0.2]},
                        "desired": {"amplitude": [0.1, 0.2, -0.1]}})
    ctrl = inner_loop_controller(s)
    rng = np.random.default_rng(3)
    u = {"q": [0.2, 0.0, 0.3], "qd": rng.normal(size=3), "q_r": rng.normal(0.1, 0.1, 3),
         "qd_r": rng.normal(size=3), "qdd_r": 20 * rng.normal(size=3)}
    ev = evaluate_block(ctrl, inputs=u, state=np.zeros(ctrl.state_shape))
    dM, dC, dG = ctrl.split_weights(ev.derivative)
    zq, zqd = rbf_layers(s)
    Zq, Zc = zq(np.asarray(u["q"])), np.concatenate([zq(np.asarray(u["q"])),
                                                    zqd(np.asarray(u["qd"]))])
    lam = s.get("inner_loop.Lambda")
    e, ed = np.subtract(u["q"], u["q_r"]), np.subtract(u["qd"], u["qd_r"])
    sv, v, vd = ed + lam * e, np.asarray(u["qd_r"]) - lam * e, np.asarray(u["qdd_r"]) - lam * ed
    rate = (dM @ Zq) @ vd + (dC @ Zc) @ v + dG @ Zq
    il = s["inner_loop"]
    A = (il["gamma_M"] * Zq @ Zq * vd @ vd + il["gamma_C"] * Zc @ Zc * v @ v
         + il["gamma_G"] * Zq @ Zq)
    np.testing.assert_allclose(rate, -A * sv, rtol=1e-10)


@pytest.mark.parametrize("data,label", [
    ({}, "K0 start-up"),
    # seed 7 point 10 of the benchmark: a compliant K* on the 3-link arm (it diverged)
    ({"environment": {"damping": 0.19276, "stiffness": 5.13, "rest": [0.18, -0.22, -0.24]},
      "desired": {"amplitude": [-0.14, 0.095, 0.1365], "decay": 1.286},
      "cost": {"Q": 0.3492, "R": 8.018}, "robot": dict(THREE_LINK, q0=[-0.11, 0.96, 0.03]),
      "admittance": {"bandwidth": 0.3}}, "K* (Q = 0.3492) start-up"),
])
def test_the_transient_is_the_computed_torque_loop(data, label):
    """With an ideal inner loop (computed torque, true model) the Fig. 2 loop is the linear
    one of admittance_transient: the reference acceleration agrees to a few percent (the arm
    starts at rest while q_d does not)."""
    from admittance.diagrams import simulate
    from admittance.diagrams.fig2 import fig2_diagram, scenario_K0

    s = parse_scenario(data)
    w = s.get("admittance.bandwidth")
    w = 10.0 if w == "auto" else w
    K = scenario_K0(s) if label.startswith("K0") else _lqr(s, s.q_list()[0]).K
    s_fixed = parse_scenario({**s.as_dict(), "admittance": {"bandwidth": w}})
    res = simulate(fig2_diagram(s_fixed, learn=False, K=K, inner_loop="computed_torque"), 0.3,
                   dt=1e-3, log_every=1)
    tr = admittance_transient(s, K, w)
    sim = np.linalg.norm(res["admittance.qdd_r"], axis=1)
    lin = np.interp(res.t, tr.t, np.linalg.norm(tr.qdd_r, axis=1))
    assert abs(sim.max() - lin.max()) < 0.03 * sim.max()
    assert np.max(np.abs(sim - lin)) < 0.05 * sim.max()


def test_the_factor_predicts_what_was_seen_at_1ms():
    """The paper's scenario at 10 rad/s: its own start-ups hold (factor 1.31); the K*
    start-up of Q = 0.5, which diverged at 10 rad/s before 'auto' existed, is outside
    RK4's region.  Halving solver.dt doubles every factor."""
    s = parse_scenario({"cost": {"Q": [1.0, 0.5]}})
    factors = {tr.label: tr.factor for tr in startup_transients(s, 10.0)}
    assert factors["K0 start-up"] > ADAPTATION_MARGIN
    assert factors["K* (Q = 0.5) start-up"] < 0.7
    halved = parse_scenario({"cost": {"Q": [1.0, 0.5]}, "solver": {"dt": 5e-4,
                                                                     "log_every": 20}})
    f, _ = adaptation_factor(halved, 10.0)
    assert f == pytest.approx(2 * min(factors.values()), rel=1e-4)  # z = lambda dt
    w, why = choose_bandwidth(s)
    assert w < 10.0 and "Q = 0.5" in why
    assert ADAPTATION_MARGIN <= adaptation_factor(s, w)[0] < 1.01 * ADAPTATION_MARGIN


def test_an_explicit_bandwidth_is_used_and_reported():
    pf = preflight(parse_scenario({"cost": {"Q": 0.5}, "admittance": {"bandwidth": 10.0}}))
    assert pf.ok  # reported, not refused: below 1 a run may still hold
    text = "\n".join(pf.lines())
    assert "K* (Q = 0.5) start-up" in text and "below 1" in text


def test_non_integer_weights_run_quick():
    """The issue's first crash: Q = 0.5 (and 0.05) named a diagram 'fig2_Q0.5'."""
    s = quick_scenario(parse_scenario({"cost": {"Q": [0.5, 0.05]}}))
    for Q in s.q_list():
        study = run_learning(s, Q)
        print(f"Q = {Q}: ||K - K*|| = {study.K_error:.3g}")
        assert study.K_error < 1e-6


#: Scenarios of the benchmark (seed 7) whose K* reference run diverged at t = 0.02-0.3 s
#: under the bandwidth rule that took the largest joint's reference acceleration.
DIVERGED_BEFORE = [
    {"environment": {"damping": 0.19276017882705254, "stiffness": 5.130035828222085,
                     "rest": [0.18067953644086976, -0.21886121384228474, -0.24118308160586174]},
     "desired": {"amplitude": [-0.1407817376375879, 0.09485150689178663, 0.13651535977811963],
                 "decay": 1.2861973955204355},
     "cost": {"Q": 0.34917990269633903, "R": 8.018238709637941},
     "robot": dict(THREE_LINK, q0=[-0.11104358070577347, 0.9607895017611789,
                                   0.031045338212541962])},
    {"environment": {"damping": 0.03816228709596998, "stiffness": 6.398232558816624,
                     "rest": [-0.29142839601321624, -0.289569689552836]},
     "desired": {"amplitude": [0.09343035312831795, 0.12083285133956302],
                 "decay": 0.3747947485268385},
     "cost": {"Q": 0.23306563181171733, "R": 0.21384331525544722},
     "robot": {"q0": [-0.13339026920121588, -2.521621551641833]}},
]


@pytest.mark.slow
@pytest.mark.parametrize("data", DIVERGED_BEFORE, ids=["3-link", "Table I"])
def test_scenarios_that_diverged_now_learn_K_star(data):
    s = quick_scenario(parse_scenario(data))
    assert adaptation_factor(s, choose_bandwidth(s)[0])[0] >= ADAPTATION_MARGIN
    study = run_learning(s, s.q_list()[0])            # with the K* reference run
    assert study.K_error < 1e-6
    assert np.all(np.isfinite(study.reference["robot.q"]))


@st.composite
def box(draw):
    """A scenario of the off-the-paper box: the Table I arm (q0 within +-2.6 rad) or the
    3-link arm (q0 within +-1 rad)."""
    n = draw(st.sampled_from([2, 3]))
    joints = st.lists(st.floats(-0.4, 0.4), min_size=n, max_size=n)
    amp = draw(st.lists(st.floats(0.05, 0.3), min_size=n, max_size=n))
    signs = draw(st.lists(st.sampled_from([-1.0, 1.0]), min_size=n, max_size=n))
    log_uniform = st.floats(np.log(0.1), np.log(10.0)).map(lambda x: float(np.exp(x)))
    reach = 2.6 if n == 2 else 1.0
    q0 = draw(st.lists(st.floats(-reach, reach), min_size=n, max_size=n))
    return {"environment": {"damping": draw(st.floats(np.log(0.005), np.log(0.5)).map(
                                lambda x: float(np.exp(x)))),
                            "stiffness": draw(st.floats(0.0, 10.0)), "rest": draw(joints)},
            "desired": {"amplitude": [a * s for a, s in zip(amp, signs)],
                        "decay": draw(st.floats(0.3, 3.2))},
            "cost": {"Q": draw(log_uniform), "R": draw(log_uniform)},
            "robot": {"q0": q0} if n == 2 else dict(THREE_LINK, q0=q0)}


@pytest.mark.slow
@settings(max_examples=8, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(box())
def test_random_scenarios_in_the_box_learn_K_star(data):
    """Both arms, quick runs (learning with the K* reference, then tracking), every
    numerical setting at its default."""
    s = quick_scenario(parse_scenario(data))
    assert check_runnable(s).ok
    study = run_learning(s, s.q_list()[0])
    tracking = run_tracking(s)
    print(f"{data}: ||K - K*|| = {study.K_error:.3g}, tracking "
          f"{tracking.max_error_late.max():.3g} rad")
    assert study.K_error < 1e-6
    assert np.all(np.isfinite(tracking.max_error_late))


@pytest.mark.parametrize("data", [
    {"environment": {"damping": 0.05, "stiffness": 3.0, "rest": [0.1, -0.2]},
     "desired": {"amplitude": [0.15, 0.25], "decay": 0.5}, "cost": {"Q": 2.0, "R": 0.5}},
    {"environment": {"damping": 0.21, "stiffness": 4.9}, "cost": {"Q": 0.41, "R": 0.32}},
    {"learning": {"start": 0.0}},
], ids=["diverged-at-0.0235s", "diverged-at-0.0175s", "start-0"])
def test_the_scenarios_of_the_issue_learn_K_star_on_the_defaults(data):
    # the three failures that opened the off-the-paper issue (measured now on quick runs:
    # 2.8e-8, 1.7e-10, 2.2e-9)
    from admittance.analysis.reproduce import quick_scenario, run_learning

    s = quick_scenario(parse_scenario(data))
    assert run_learning(s, s.q_list()[0]).K_error < 1e-6
