"""Reproduce one figure of the paper: Fig. 6, q_d and q_r while the admittance learns (Q = 1)."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from admittance.analysis.reproduce import quick_scenario, run_learning
from admittance.analysis.scenario import parse_scenario

# -- 1. The scenario
# The paper's Section IV with one weight, shortened like ``admittance reproduce
# --quick``: 20 data intervals of 0.05 s from 0.5 s, then 0.2 s with the
# learned gain.  The full figure comes from ``admittance reproduce``.
scenario = quick_scenario(parse_scenario({"cost": {"Q": 1.0}}))
print({k: scenario.get(f"learning.{k}") for k in ("interval", "intervals", "start")})

# -- 2. The study
# run_learning simulates the Fig. 2 diagram with the learner online, and the same
# diagram with the admittance fixed at python-control's K* (the paper's "LQR" curve).
study = run_learning(scenario, 1.0)
print(f"K learned = {study.K[0, [0, 2]]}, K* = {study.lqr.K[0, [0, 2]]}, "
      f"||K - K*|| = {study.K_error:.1e}")
assert study.K_error < 1e-6

# -- 3. The figure
res, ref = study.result, study.reference
switch = res.t[np.argmax(res["learner.learned"] > 0.5)]
fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
for j, ax in enumerate(axes):
    ax.plot(res.t, res["desired.q_d"][:, j], "k--", label="q_d")
    ax.plot(res.t, res["admittance.q_r"][:, j], label="q_r, proposed (ADP)")
    ax.plot(ref.t, ref["admittance.q_r"][:, j], label="q_r, LQR K*")
    ax.axvline(switch, color="grey", ls=":", label="learned K switched in")
    ax.set_title(f"joint {j + 1}")
    ax.set_xlabel("time [s]")
    ax.grid(True, alpha=0.3)
axes[0].set_ylabel("joint angle [rad]")
axes[0].legend(fontsize="small")
fig.suptitle("Fig. 6: desired and reference trajectories, Q = 1, R = 1")
fig.tight_layout()
fig.savefig("fig06_trajectories.png", dpi=90)
# after the switch both runs realize the same policy: q_r converges to the LQR run's
late = res.t > res.t[-1] - 0.05
gap = np.abs(res["admittance.q_r"][late] - ref["admittance.q_r"][late]).max()
print(f"max |q_r(ADP) - q_r(LQR)| over the last 0.05 s: {gap:.3f} rad")
# -- end
