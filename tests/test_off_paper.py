"""Off the paper: scenarios the schema accepts run on the default settings, or are refused
before they run, naming the key."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from admittance.analysis.preflight import (
    acceleration_budget,
    admittance_loop_poles,
    check_runnable,
    choose_bandwidth,
    preflight,
)
from admittance.analysis.reproduce import quick_scenario, run_learning, value_tag
from admittance.analysis.scenario import ScenarioError, default_scenario, parse_scenario


def test_the_paper_scenario_keeps_its_numerics():
    w, why = choose_bandwidth(default_scenario())
    assert w == 10.0 and "paper" in why
    pf = check_runnable(default_scenario())
    assert pf.ok and pf.dt == 1e-3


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


def test_acceleration_budget_matches_what_was_seen_at_1ms():
    """At 1 ms the paper's K0 start-up (~57 rad/s^2 at 10 rad/s) held and the Q = 0.5 K*
    reference start-up (~109 rad/s^2) diverged: the budget lies between."""
    budget = acceleration_budget(default_scenario())
    assert 57.0 < budget < 109.0
    # halving the step doubles it
    halved = acceleration_budget(parse_scenario({"solver": {"dt": 5e-4, "log_every": 20}}))
    assert halved == pytest.approx(2 * budget)


def test_non_integer_weights_run_quick():
    """The issue's first crash: Q = 0.5 (and 0.05) named a diagram 'fig2_Q0.5'."""
    s = quick_scenario(parse_scenario({"cost": {"Q": [0.5, 0.05]}}))
    for Q in s.q_list():
        study = run_learning(s, Q)
        print(f"Q = {Q}: ||K - K*|| = {study.K_error:.3g}")
        assert study.K_error < 1e-6


box = st.fixed_dictionaries({
    "damping": st.floats(np.log(0.005), np.log(0.5)).map(np.exp),
    "stiffness": st.floats(0.0, 10.0),
    "rest": st.lists(st.floats(-0.4, 0.4), min_size=2, max_size=2),
    "amplitude": st.lists(st.floats(0.05, 0.3), min_size=2, max_size=2),
    "signs": st.lists(st.sampled_from([-1.0, 1.0]), min_size=2, max_size=2),
    "decay": st.floats(0.3, 3.2),
    "Q": st.floats(np.log(0.1), np.log(10.0)).map(np.exp),
    "R": st.floats(np.log(0.1), np.log(10.0)).map(np.exp),
})


@pytest.mark.slow
@settings(max_examples=4, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(box)
def test_random_scenarios_in_the_box_learn_K_star(p):
    """Table I arm, quick runs, every numerical setting at its default."""
    data = {"environment": {"damping": float(p["damping"]), "stiffness": p["stiffness"],
                            "rest": p["rest"]},
            "desired": {"amplitude": [a * s for a, s in zip(p["amplitude"], p["signs"])],
                        "decay": p["decay"]},
            "cost": {"Q": float(p["Q"]), "R": float(p["R"])}}
    s = quick_scenario(parse_scenario(data))
    assert preflight(s).ok
    study = run_learning(s, s.q_list()[0])
    print(f"{data}: ||K - K*|| = {study.K_error:.3g}")
    assert study.K_error < 1e-6
