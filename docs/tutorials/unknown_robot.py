"""Tutorial: tracking with an unknown robot.

The Table I arm starts at q = [2.6, -2.6] and must follow a desired
trajectory with a controller that knows nothing of its dynamics: the RBF
neural-network inner loop of the paper (eqs. 41-60) learns M, C and G online.
It is compared with the same law with learning switched off and with
computed torque on the true model, on the paper's trajectory and on a moving
one.  Saves ``tracking_comparison.png``, ``weights_and_floor.png`` and
``approximation.png`` in the current directory and checks its own numbers.

To stay well under 30 s it simulates 10 s at a 2 ms RK4 step (the 2 ms and
1 ms runs differ by about 4e-6 rad); the full 20 s at 1 ms are
``python -m admittance.analysis.tracking`` (about 40 s).
"""

import matplotlib

matplotlib.use("Agg")  # draw into files; no display needed

import matplotlib.pyplot as plt
import numpy as np

from admittance.analysis.tracking import (
    CONTROLLERS,
    Q0,
    approximation_errors,
    compare_controllers,
    late_error,
    scenario_layers,
    sigma_floor,
    simulate_tracking,
    tracking_diagram,
)
from admittance.blocks import ArmModel, ArmParameters

T_FINAL, DT, WINDOW = 10.0, 2e-3, 3.0

# -- 1. Three controllers, two trajectories ------------------------------------------
# K = 10, Lambda = 2; RBF: 7 x 7 Gaussians over the box the joints visit, 5 x 5 over
# +-6 rad/s, widths 1.5 spacings; adaptation gains 10 (M, C) and 200 (G); sigma 1e-3.
comparisons = {}
for scenario in ("paper", "moving"):
    cmp = compare_controllers(scenario, T_FINAL, dt=DT, window=WINDOW, log_every=5)
    comparisons[scenario] = cmp
    print(cmp.summary())
    assert np.all(cmp.late_error["adaptive"] < 0.01)
    assert np.all(cmp.factor_learning_off >= (10 if scenario == "paper" else 20))

# -- 2. The sigma floor --------------------------------------------------------------
# At rest, sigma-modification leaves e_i = -G_i / (Lambda_i (K_i + ||Z_q||^2 / sigma)).
q_layer = scenario_layers("paper")[0]
sigmas = np.array([1e-3, 3e-3, 1e-2])
predicted, simulated = [], []
for sigma in sigmas:
    floor = sigma_floor([0.3, 0.0], q_layer=q_layer, sigma_G=sigma)
    if sigma == 1e-3:  # already simulated in section 1
        err = comparisons["paper"].late_error["adaptive"]
    else:
        res = simulate_tracking("adaptive", "paper", 8.0, dt=DT, log_every=5,
                                sigma_M=sigma, sigma_C=sigma, sigma_G=sigma)
        err = late_error(res, 2.0)
    predicted.append(np.abs(floor))
    simulated.append(err)
    print(f"sigma = {sigma:g}: predicted floor {np.abs(floor)}, simulated {err}")
predicted, simulated = np.array(predicted), np.array(simulated)
assert np.all(np.abs(simulated / predicted - 1) < 0.10)

# -- 3. What the networks learnt -----------------------------------------------------
paper = comparisons["paper"].results["adaptive"]
approx = approximation_errors(paper)
late = approx.t >= T_FINAL - WINDOW
print(f"late relative errors: M_hat {approx.M[late].mean():.2f}, C_hat {approx.C[late].mean():.1f}"
      f", G_hat {approx.G[late].mean():.4f}, torque {approx.torque[late].mean():.4f}")
assert approx.G[late].max() < 0.02  # G_hat holds the arm where it rests ...
assert approx.M[late].min() > 0.3  # ... M_hat has not learnt M

# G_hat with the final weights, away from the rest point: the network learnt G where the
# arm needed it, not over the box.
controller = tracking_diagram("adaptive", "paper")["controller"]
W_M, W_C, W_G = controller.split_weights(paper.states["controller"][-1])
model = ArmModel(ArmParameters.table1())
for label, q in (("rest point", [0.3, 0.0]), ("start q(0)", list(Q0)), ("unvisited", [0.3, -2.6])):
    g_hat, g = W_G @ q_layer(np.array(q)), model.G(q)
    rel = np.linalg.norm(g_hat - g) / np.linalg.norm(g)
    print(f"  {label:10s} q = {q}: G_hat = {g_hat.round(3)}, G = {g.round(3)}, "
          f"relative error {rel:.3f}")
    assert (rel < 0.02) if label == "rest point" else (rel > 0.5)

# -- 4. The figures ------------------------------------------------------------------
styles = {"adaptive": "C0", "learning_off": "C3", "computed_torque": "C2"}
fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
for row, (scenario, cmp) in enumerate(comparisons.items()):
    for c in CONTROLLERS:
        r = cmp.results[c]
        e = np.abs(r["robot.q"] - r["desired.q_d"])
        for j, ls in enumerate(("-", "--")):
            axes[row, 0].semilogy(r.t, np.maximum(e[:, j], 1e-10), ls, color=styles[c],
                                  label=f"{c}, joint {j + 1}")
        if c != "learning_off":  # learning off: tau = -K s, the adaptive start-up torque
            for j, ls in enumerate(("-", "--") if c == "adaptive" else (":", ":")):
                axes[row, 1].plot(r.t, r["controller.tau"][:, j], ls, color=styles[c],
                                  lw=1.2, label=f"{c}, tau {j + 1}")
    peak = cmp.peak_torque["adaptive"]
    axes[row, 0].set_ylabel(f"{scenario}: |q - q_d| [rad]")
    axes[row, 1].set_ylabel(f"{scenario}: tau [N m] (start: up to {peak:.0f})")
    axes[row, 1].set_ylim(-15, 15)
    axes[row, 0].set_ylim(1e-10, 10)
axes[0, 0].legend(fontsize=7, ncol=2)
axes[0, 1].legend(fontsize=7)
for ax in axes[1]:
    ax.set_xlabel("t [s]")
fig.tight_layout()
fig.savefig("tracking_comparison.png", dpi=110)

fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
for scenario, ls in (("paper", "-"), ("moving", "--")):
    r = comparisons[scenario].results["adaptive"]
    for k, label in enumerate(("||W_M||", "||W_C||", "||W_G||")):
        a1.plot(r.t, r["controller.weight_norms"][:, k], ls, color=f"C{k}",
                label=f"{label}, {scenario}")
a1.set_xlabel("t [s]")
a1.set_ylabel("weight norm")
a1.legend(fontsize=7)
for j in range(2):
    a2.loglog(sigmas, predicted[:, j], "-", color=f"C{j}", label=f"predicted, joint {j + 1}")
    a2.loglog(sigmas, simulated[:, j], "o", color=f"C{j}", label=f"simulated, joint {j + 1}")
a2.set_xlabel("sigma")
a2.set_ylabel("late |q - q_d| [rad]")
a2.legend(fontsize=7)
fig.tight_layout()
fig.savefig("weights_and_floor.png", dpi=110)

fig, (b1, b2) = plt.subplots(1, 2, figsize=(11, 4))
for j in range(2):
    b1.plot(approx.t, approx.G_true[:, j], color=f"C{j}", label=f"G_{j + 1}(q)")
    b1.plot(approx.t, approx.G_hat[:, j], "--", color=f"C{j}", label=f"W_G^T Z_G, joint {j + 1}")
b1.set_xlabel("t [s]")
b1.set_ylabel("gravity torque [N m]")
b1.legend(fontsize=7)
for name in ("M", "C", "G", "torque"):
    b2.semilogy(approx.t, getattr(approx, name), label=name)
b2.set_xlabel("t [s]")
b2.set_ylabel("relative error")
b2.legend(fontsize=7)
fig.tight_layout()
fig.savefig("approximation.png", dpi=110)
print("wrote tracking_comparison.png, weights_and_floor.png, approximation.png")
