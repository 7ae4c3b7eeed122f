"""Tutorial: learning the optimal admittance from data.

Runs Algorithm 1 of the paper with the ADP learner block: first on the
environment alone (Section IV-A), where it is checked against
python-control's LQR and its convergence per iteration is plotted (the
paper's Figs. 7 and 11), then on the Table I arm in contact, where the
interaction torque comes from the momentum observer and the learned gain
switches the admittance online.  Saves ``learning_admittance.png`` and
``learning_in_contact.png`` in the current directory and checks its own
numbers with ``assert``.

Run it with ``python learning_admittance.py``; it takes about ten seconds.
"""

import matplotlib

matplotlib.use("Agg")  # draw into files; no display needed

import control as ct
import matplotlib.pyplot as plt
import numpy as np

from admittance.analysis.adp import policy_iteration
from admittance.analysis.adp_studies import environment_diagram, learn_in_contact, paper_K0
from admittance.diagrams import simulate

# -- 1. The optimum, from the model --------------------------------------------------
# The environment C_E q~' + G_E q~ = -u (u: the torque it applies to the robot) with
# the desired offset q~_d' = -q~_d, in the state xi = [q~; q~_d] (docs/paper.rst, sections 1-2).
C_E, G_E, U = 0.01, 1.0, -1.0
A = np.array([[-G_E / C_E, 0.0], [0.0, U]])
B = np.array([[-1.0 / C_E], [0.0]])
optimum = {}
for Q in (1.0, 5.0):
    Qbar = Q * np.array([[1.0, -1.0], [-1.0, 1.0]])  # (q~ - q~_d)^T Q (q~ - q~_d), eq. 35
    K_star, P_star, _ = ct.lqr(A, B, Qbar, 1.0)
    optimum[Q] = (np.asarray(K_star), np.asarray(P_star))
    print(f"Q = {Q:g}: K* = {optimum[Q][0].round(6)}  (paper: K1 = "
          f"{'-0.4142' if Q == 1 else '-1.4495'})")

# -- 2. Learning it from data ----------------------------------------------------------
# The environment runs under the behaviour policy u = -K0 xi + phi (K0 = [-1, 0.1],
# phi of eq. 70) from xi(0) = [0, 0.2]; the learner integrates kron(xi, xi) and
# kron(xi, u) over 40 intervals of 0.05 s, stores one row per interval, and at
# t = 2 s runs the policy iteration and outputs the learned K.
K0 = paper_K0(1)
learned = {}
for Q in (1.0, 5.0):
    diagram, learner = environment_diagram(C_E, G_E, K0, Q, 1.0, amplitude=0.2,
                                           interval=0.05, intervals=40)
    result = simulate(diagram, 2.0, dt=5e-4)
    K = result["learner.K"][-1]
    learned[Q] = (learner, result)
    error = np.linalg.norm(K - optimum[Q][0])
    print(f"Q = {Q:g}: learned K = {K.round(6)}, ||K - K*|| = {error:.1e} "
          f"(the paper: about {'1e-2' if Q == 1 else '8e-2'})")
    assert error < 1e-8
    # before the data are complete the learner outputs K0
    assert np.all(result["learner.K"][result.t < 2.0] == K0)

# -- 3. Convergence per iteration ------------------------------------------------------
# The learner keeps its data; re-running the policy iteration on them gives every
# iterate K_k, P_k (the block only keeps the last).
histories = {}
for Q, (learner, result) in learned.items():
    data = learner.data(result.states["learner:discrete"][-1])[0]
    Qbar, R, K0g = learner.group_weights(0)
    iterations = policy_iteration(*data, Qbar, R, K0g).iterations
    K_star, P_star = optimum[Q]
    histories[Q] = (np.array([np.linalg.norm(it.K - K_star) for it in iterations]),
                    np.array([np.linalg.norm(it.P - P_star) for it in iterations]))
    print(f"Q = {Q:g}: ||K_k - K*|| = " + ", ".join(f"{e:.1e}" for e in histories[Q][0]))
    assert histories[Q][0][3] < 1e-8  # four iterations: quadratic convergence

# The paper prints P12, P22 ten and a hundred times smaller: its tables scale
# the second state by ten (docs/paper.rst, section 4).  Shown for comparison only.
S = np.diag([1.0, 0.1])
print("P* (Q = 1) in the paper's scaling S P* S:\n", (S @ optimum[1.0][1] @ S).round(7))

fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.4), constrained_layout=True)
for Q, (k_err, p_err) in histories.items():
    steps = np.arange(1, len(k_err) + 1)
    axes[0].semilogy(steps, k_err, "o-", label=f"Q = {Q:g}")
    axes[1].semilogy(steps, p_err, "o-", label=f"Q = {Q:g}")
for ax, what in zip(axes, ("||K_k - K*||", "||P_k - P*||")):
    ax.axhline(1e-2, color="gray", ls=":", lw=1)
    ax.set_xlabel("iteration k")
    ax.set_ylabel(what)
    ax.legend()
axes[0].set_title("gain (paper Figs. 7, 11: ~1e-2 and 8e-2, dotted)", fontsize=9)
axes[1].set_title("value matrix", fontsize=9)
fig.savefig("learning_admittance.png", dpi=110)

# -- 4. On the arm in contact, through the observer ------------------------------------
# The torque now comes from the momentum observer (w_o = 200 rad/s), whose estimate
# lags the true one by H(s) = w_o^2 / (s^2 + sqrt(2) w_o s + w_o^2).  Two learners read
# the same run: one filters q~ and q~_d through the same H (the default), one does not.
# The desired offset decays five times slower than the paper's (U = -0.2), so that it
# is still there when the gain switches; the learner does not know U, it learns the
# optimum for the trajectory it sees.
study = learn_in_contact(200.0, interval=0.1, intervals=50, start=0.5, settle=1.5,
                         decay=0.2)
print(f"in contact: K* = {study.lqr.K[0].round(4)} (joint 1 row); ||K_j - K*_j|| matched "
      f"{study.errors}, raw {study.errors_raw}")
assert np.all(study.errors < 1e-6) and np.all(study.errors_raw > 1e-4)

res = study.result
fig, axes = plt.subplots(2, 1, figsize=(7.0, 5.0), sharex=True, constrained_layout=True)
axes[0].plot(res.t, res["traj.q_d"][:, 0], label="q_d")
axes[0].plot(res.t, res["adm.q_r"][:, 0], label="q_r (admittance)")
axes[0].plot(res.t, res["robot.q"][:, 0], "--", label="q (robot)")
axes[0].axhline(0.3, color="gray", ls=":", lw=1, label="q0 (environment at rest)")
axes[0].set_ylabel("joint 1 [rad]")
axes[0].legend(fontsize=8)
axes[1].plot(res.t, res["learner.K"][:, 0, 0], label="K1 (joint 1)")
axes[1].plot(res.t, res["learner.K"][:, 0, 2], label="K2 (joint 1)")
axes[1].set_xlabel("t [s]")
axes[1].set_ylabel("policy gain")
axes[1].legend(fontsize=8)
fig.savefig("learning_in_contact.png", dpi=110)
