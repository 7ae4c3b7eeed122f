"""The paper's Fig. 2 as a diagram: wiring, re-wiring, drawing, and the loop learning K*."""

import control as ct
import numpy as np
import pytest

from admittance.analysis.scenario import parse_scenario
from admittance.blocks import (
    ADPLearner,
    CartesianWall,
    ComputedTorque,
    Gain,
    JointDampingStiffness,
    MomentumObserver,
    PolicyAdmittance,
    RBFController,
    Robot,
)
from admittance.diagrams import draw_diagram, simulate, to_dot
from admittance.diagrams.fig2 import FIG2_WIRES, fig2_diagram, rbf_layers, scenario_model

#: A short learning run: 20 intervals of 0.05 s from 0.3 s (rank 5 of 5 per joint).
SHORT = {"learning": {"intervals": 20, "interval": 0.05, "start": 0.3}}


def per_joint_lqr(damping, stiffness, decay, Q, R):
    """python-control's LQR of one joint of eq. 5 with the exosystem, built here."""
    A = np.array([[-stiffness / damping, 0.0], [0.0, -decay]])
    B = np.array([[-1.0 / damping], [0.0]])
    Qbar = Q * np.array([[1.0, -1.0], [-1.0, 1.0]])
    K, P, _ = ct.lqr(A, B, Qbar, np.array([[R]]))
    return np.asarray(K), np.asarray(P)


def test_every_arrow_of_fig2_is_a_typed_wire():
    d = fig2_diagram()
    assert set(d.connections) == set(FIG2_WIRES)
    kinds = {"robot": Robot, "environment": JointDampingStiffness, "observer": MomentumObserver,
             "admittance": PolicyAdmittance, "controller": RBFController,
             "learner": ADPLearner, "u": Gain}
    for name, cls in kinds.items():
        assert isinstance(d[name], cls), name
    # the learner sees the observer's gains (matched filtering) and the scenario's weights
    assert "L1" in d["learner"].params and float(d["learner"].params["R"][0, 0]) == 1.0
    # the RBF bases span the tracking start and the contact region
    zq, _ = rbf_layers()
    np.testing.assert_allclose(zq.centres.min(axis=0), [0.3, -2.6])
    np.testing.assert_allclose(zq.centres.max(axis=0), [2.6, 0.3])
    d.build()  # shapes and units agree


def test_fixed_policy_has_no_outer_loop_and_realizes_K():
    K = np.array([[-0.5, 0.0, 0.3, 0.0], [0.0, -0.5, 0.0, 0.3]])
    d = fig2_diagram(inner_loop="computed_torque", learn=False, K=K)
    assert not {"learner", "xi", "u", "exploration"} & set(d.blocks)
    assert isinstance(d["controller"], ComputedTorque)
    np.testing.assert_allclose(d["admittance"].inputs["K"].default, K)
    with pytest.raises(ValueError, match="only allowed with learn=False"):
        fig2_diagram(K=K)
    with pytest.raises(ValueError, match="inner_loop = 'pid'"):
        fig2_diagram(inner_loop="pid")


def test_the_environment_block_can_be_swapped():
    model = scenario_model()
    # the end effector starts at y = 0.239 m (q = q_d(0) = [0.5, 0.3]): 4 mm into the wall
    wall = CartesianWall(wall=0.235, k=200.0, c=2.0, model=model, name="wall")
    d = fig2_diagram(environment=wall, inner_loop="computed_torque", learn=False)
    assert ("robot.q", "wall.q") in d.connections and ("wall.tau_ext", "robot.tau_ext") in \
        d.connections and "environment" not in d.blocks
    res = simulate(d, 0.3, dt=1e-3, log_every=10)
    # out of contact or in, the observer's estimate follows the wall's torque
    err = np.abs(res["observer.tau_hat"] - res["wall.tau_ext"])[res.t > 0.1].max()
    print(f"wall: max |tau_ext| = {np.abs(res['wall.tau_ext']).max():.3g} N m, "
          f"observer error after 0.1 s {err:.2e}")
    assert np.abs(res["wall.tau_ext"]).max() > 0.1   # in contact
    assert err < 0.05 * np.abs(res["wall.tau_ext"]).max()
    with pytest.raises(ValueError, match="must have inputs 'q', 'qd' and an output 'tau_ext'"):
        fig2_diagram(environment=Gain(1.0, shape=2, name="bad"))


def test_the_diagram_draws_itself(tmp_path):
    d = fig2_diagram()
    text = to_dot(d)
    for name in d.blocks:
        assert f'"{name}" [label=' in text
    assert '"learner":o_K:e -> "admittance":i_K:w;' in text
    path = tmp_path / "fig2.png"
    assert draw_diagram(d, path, engine="matplotlib") == "matplotlib"
    assert path.read_bytes()[:4] == b"\x89PNG" and path.stat().st_size > 10_000


def test_fig2_closed_loop_learns_the_lqr_gain_of_another_environment():
    """Computed-torque inner loop, a stiffer and more damped environment, Q = 2, R = 0.5:
    the gain the learner switches the admittance to is python-control's, per joint."""
    s = parse_scenario({**SHORT, "environment": {"damping": 0.05, "stiffness": 2.0},
                        "cost": {"Q": 2.0, "R": 0.5}})
    d = fig2_diagram(s, inner_loop="computed_torque")
    res = simulate(d, 1.4, dt=1e-3, log_every=10)
    K_ref, _ = per_joint_lqr(0.05, 2.0, 1.0, 2.0, 0.5)
    K = res["learner.K"][-1]
    for j in range(2):
        err = np.linalg.norm(K[j, [j, 2 + j]] - K_ref[0])
        print(f"joint {j + 1}: K = {K[j, [j, 2 + j]]}, python-control {K_ref[0]}, error {err:.1e}")
        assert err < 1e-6
    assert res["learner.learned"][-1] == 1.0 and np.allclose(res["learner.K"][0][:, :2],
                                                             -np.eye(2))
