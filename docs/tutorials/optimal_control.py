"""Optimal control with the arm: a diagram's CasADi function in casadi.Opti, checked by
simulating the optimized torque in the diagram."""
import time

import matplotlib

matplotlib.use("Agg")
import casadi as ca
import matplotlib.pyplot as plt
import numpy as np

from admittance.blocks import ArmModel, ArmParameters, Constant, Robot, Signal
from admittance.diagrams import Diagram, simulate, state_names, to_casadi

# -- 1. The arm as a diagram, and as a CasADi function
# The Table I arm in free space (no contact torque), driven by a torque source.
# The source is a Constant zero: as an input point of to_casadi, the function's
# input u is added to it, so u *is* the torque.
model = ArmModel(ArmParameters.table1())
q_start, q_goal = np.array([0.3, 0.0]), np.array([1.2, -0.6])


def arm_diagram(torque):
    d = Diagram("arm")
    d.add(Robot(model, q0=q_start, name="robot"), torque)
    d.connect("torque.y", "robot.tau")
    d.fix_input("robot.tau_ext", [0.0, 0.0])
    return d


d = arm_diagram(Constant(np.zeros(2), name="torque"))
f = to_casadi(d, inputs="torque.y", outputs="robot.x")
print(f)                               # arm:(t,x[4],u[2],p[0])->(xdot[4],y[2])
print(state_names(d))                  # robot.q[0], robot.q[1], robot.qd[0], robot.qd[1]

# -- 2. A minimum-effort transfer in casadi.Opti
# Move from rest at q_start to rest at q_goal in T = 1 s with |tau| <= 25 N m and
# the joints within +-2 rad, minimizing the integral of |tau|^2.
# Multiple shooting: N intervals, the torque constant on each, RK4 with M
# substeps of the diagram's own right-hand side between the nodes.
T, N, M = 1.0, 40, 8
h = T / N / M
opti = ca.Opti()
X = opti.variable(4, N + 1)
U = opti.variable(2, N)


def rk4(x, u, t):
    def rhs(tt, xx):
        return f(tt, xx, u, ca.DM.zeros(0, 1))[0]

    for m in range(M):
        tm = t + m * h
        k1 = rhs(tm, x)
        k2 = rhs(tm + h / 2, x + h / 2 * k1)
        k3 = rhs(tm + h / 2, x + h / 2 * k2)
        k4 = rhs(tm + h, x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


for k in range(N):
    opti.subject_to(X[:, k + 1] == rk4(X[:, k], U[:, k], k * T / N))
opti.subject_to(X[:, 0] == np.concatenate([q_start, [0.0, 0.0]]))
opti.subject_to(X[:, N] == np.concatenate([q_goal, [0.0, 0.0]]))
opti.subject_to(opti.bounded(-25.0, U, 25.0))
opti.subject_to(opti.bounded(-2.0, X[:2, :], 2.0))
opti.minimize(ca.sumsqr(U) * T / N)
for k in range(N + 1):  # a straight line in joint space as the first guess
    opti.set_initial(X[:2, k], q_start + (q_goal - q_start) * k / N)
opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes"})
start = time.perf_counter()
sol = opti.solve()
print(f"casadi.Opti: {opti.stats()['iter_count']} ipopt iterations in "
      f"{time.perf_counter() - start:.2f} s, cost {sol.value(opti.f):.4f}")
X_opt, U_opt = sol.value(X), sol.value(U)

# -- 3. The optimized torque, simulated in the diagram
# The torque source becomes a piecewise-constant Signal that jumps at the nodes
# (declared, so RK4 ends a step there): at the same step h, the simulation
# repeats the optimizer's integration exactly.
nodes = np.linspace(0.0, T, N + 1)


def torque_at(t):
    k = min(max(int(np.searchsorted(nodes, t, side="right")) - 1, 0), N - 1)
    return U_opt[:, k]


played = arm_diagram(Signal(torque_at, shape=(2,), jumps=nodes[1:-1], name="torque"))
res = simulate(played, T, dt=h)
at_nodes = np.searchsorted(res.t, nodes - 1e-12)
x_sim = np.hstack([res["robot.q"], res["robot.qd"]])[at_nodes].T
gap = np.max(np.abs(x_sim - X_opt))
print(f"simulated vs optimized states at the {N + 1} nodes: {gap:.1e}")
assert gap < 1e-9
# a ten times finer step: the transcription's own discretization error, O(h^4)
fine = simulate(played, T, dt=h / 10)
end_error = np.max(np.abs(np.concatenate([fine["robot.q"][-1] - q_goal,
                                          fine["robot.qd"][-1]])))
print(f"final state with a 10x finer step: {end_error:.1e} from the goal")
assert end_error < 1e-3

# -- 4. The transfer
fig, axes = plt.subplots(1, 3, figsize=(11, 3.4))
for j, color in enumerate(("C0", "C1")):
    axes[0].plot(res.t, res["robot.q"][:, j], color=color, label=f"q{j + 1} (simulated)")
    axes[0].plot(nodes, X_opt[j], "o", color=color, ms=3, mfc="none",
                 label=f"q{j + 1} (Opti nodes)")
    axes[1].step(nodes, np.append(U_opt[j], U_opt[j, -1]), where="post", color=color,
                 label=f"tau{j + 1}")
axes[0].set_xlabel("t [s]")
axes[0].set_ylabel("joint angle [rad]")
axes[0].legend(fontsize="small")
axes[1].set_xlabel("t [s]")
axes[1].set_ylabel("torque [N m]")
axes[1].legend(fontsize="small")
axes[2].plot(res["robot.x"][:, 0], res["robot.x"][:, 1])
axes[2].plot(*res["robot.x"][[0, -1]].T, "ko", ms=4)
axes[2].set_xlabel("x [m]")
axes[2].set_ylabel("y [m]")
axes[2].set_aspect("equal", adjustable="datalim")
axes[2].set_title("end effector")
fig.tight_layout()
fig.savefig("optimal_control.png", dpi=90)
# -- end
