"""ARE comparison and stability report, against python-control and closed forms."""

import numpy as np
import pytest

from admittance.analysis.are_comparison import compare_with_lqr
from admittance.analysis.lqr import NotStabilizingError, environment_lqr
from admittance.analysis.stability import stability_report

ENV = dict(damping=0.01, stiffness=1.0, U=-1.0, R=1.0)


@pytest.mark.parametrize("Q", [1.0, 5.0])
def test_the_optimum_compares_as_optimal(Q):
    sol = environment_lqr(ENV["damping"], ENV["stiffness"], ENV["U"], Q, ENV["R"])
    cmp = compare_with_lqr(sol.K, sol.P, Q=Q, x0=[0.0, 0.2], **ENV)
    assert cmp.K_error == 0.0 and cmp.P_error == 0.0
    assert cmp.residual < 1e-12
    assert cmp.cost_learned == pytest.approx(cmp.cost_optimal, rel=1e-12)
    # the cost of the optimum from x0 is x0^T P* x0
    assert cmp.cost_optimal == pytest.approx(np.array([0, 0.2]) @ sol.P @ [0, 0.2], rel=1e-9)
    text = cmp.table()
    assert "||K - K*||" in text and "ARE residual" in text


def test_a_perturbed_policy_costs_more_and_an_unstable_one_is_refused():
    sol = environment_lqr(0.01, 1.0, -1.0, 1.0, 1.0)
    for dk in ([0.05, 0.0], [0.0, 0.05], [-0.05, 0.02]):
        cmp = compare_with_lqr(sol.K + np.array([dk]), None, Q=1.0, x0=[0.05, 0.2], **ENV)
        assert cmp.excess_cost > 0
        assert cmp.P_error is None
    # u = -K xi, K1 = 2: A - B K = -G_E/C_E + K1/C_E = +100, unstable
    with pytest.raises(NotStabilizingError):
        compare_with_lqr([[2.0, 0.0]], None, Q=1.0, x0=[0.0, 0.2], **ENV)


def test_stability_report_of_the_paper_setting():
    sol = environment_lqr(0.01, 1.0, -1.0, 1.0, 1.0)
    rep = stability_report(K_learned=sol.K, n_joints=1)
    assert rep.stable
    # K0 = [-1, 0.1] with u = -K0 xi: eigenvalues -200 and U = -1 (docs/paper.rst, section 4)
    np.testing.assert_allclose(np.sort(rep.environment_initial.real), [-200.0, -1.0])
    np.testing.assert_allclose(np.sort(rep.environment_learned.real), np.sort(
        sol.eigenvalues.real))
    # observer at 200 rad/s, Butterworth: real parts -200/sqrt(2)
    np.testing.assert_allclose(rep.observer.real, -200 / np.sqrt(2), rtol=1e-9)
    assert rep.mass_min_eigenvalue > 0 and rep.skew_max_relative < 1e-8
    assert rep.K_minus_half_min == pytest.approx(9.5)
    assert rep.alpha == pytest.approx(3 * 0.5e-3)
    assert "verdict: stable" in rep.lines()[-1]
    assert rep.as_dict()["stable"] is True


def test_stability_report_flags_what_fails():
    weak = stability_report(K_inner=0.4, n_joints=1)
    assert not weak.stable and "each k_i must exceed 1/2" in " ".join(weak.notes)
    unstable = stability_report(K_learned=[[2.0, 0.0]], n_joints=1)
    assert not unstable.stable
    assert np.max(unstable.environment_learned.real) > 0
