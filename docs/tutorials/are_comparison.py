"""Compare a learned admittance policy with python-control's LQR (the ARE comparison)."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from admittance.analysis.adp_studies import learn_environment
from admittance.analysis.are_comparison import compare_with_lqr

# -- 1. Learn on the environment alone
# Section IV-A: C_E = 0.01, G_E = 1, q_d - q0 = 0.2 e^-t (U = -1), Q = 5, R = 1.
# The data start at 0.5 s, after the fast start-up transient under K0 (eigenvalue
# -200), which RK4 at 1 ms integrates to only ~1e-7 (docs/paper.rst, section 8).
study = learn_environment(Q=5.0, R=1.0, damping=0.01, stiffness=1.0, decay=1.0, dt=1e-3,
                          start=0.5)
history = study.history[0]           # the policy iteration, step by step
print(f"learned K = {study.K}, {history.n_iter} iterations ({history.reason})")

# -- 2. Compare with the LQR optimum
cmp = compare_with_lqr(study.K, history.P, damping=0.01, stiffness=1.0, U=-1.0, Q=5.0, R=1.0,
                       x0=[0.2, 0.2])
print(cmp.table())
assert cmp.K_error < 1e-6 and cmp.residual < 1e-6
assert abs(cmp.excess_cost) < 1e-6

# A gain that is 10 % off costs more, and the table says how much:
worse = compare_with_lqr(1.1 * study.K, None, damping=0.01, stiffness=1.0, U=-1.0, Q=5.0,
                         R=1.0, x0=[0.2, 0.2])
print(f"10 % off: ||K - K*|| = {worse.K_error:.3f}, excess cost {100 * worse.excess_cost:.2f} %")
assert worse.excess_cost > 0

# -- 3. Convergence per iteration (the paper's Fig. 11)
K_err = [np.linalg.norm(it.K - cmp.lqr.K) for it in history.iterations]
P_err = [np.linalg.norm(it.P - cmp.lqr.P) for it in history.iterations]
fig, ax = plt.subplots(figsize=(6, 3.5))
ax.semilogy(K_err, "o-", label="||K_(k+1) - K*||")
ax.semilogy(P_err, "s-", label="||P_k - P*||")
ax.set_xlabel("iteration k")
ax.grid(True, which="both", alpha=0.3)
ax.legend()
ax.set_title("Algorithm 1 on the environment alone, Q = 5, R = 1")
fig.tight_layout()
fig.savefig("are_comparison.png", dpi=90)
data = cmp.as_dict()                 # the same numbers as data (JSON-ready)
print(sorted(data))
# -- end
