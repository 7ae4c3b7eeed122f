"""Tutorial: your robot and its environment.

Builds the two-link arm of the paper's Table I, looks at its inertia matrix,
lets it swing freely in a diagram (energy is conserved), then lets it swing
against a damping environment (energy only decreases) and onto a Cartesian
wall.  Saves ``robot_energy.png`` in the current directory and checks its
own results with ``assert``.

Run it with ``python robot_environment.py``; it takes a few seconds.
"""

import matplotlib

matplotlib.use("Agg")  # draw into files; no display needed

import matplotlib.pyplot as plt
import numpy as np

from admittance.blocks import (
    ArmModel,
    ArmParameters,
    CartesianWall,
    JointDampingStiffness,
    Robot,
)
from admittance.diagrams import Diagram, simulate

# -- 1. The arm -----------------------------------------------------------------------
# Table I: m = 2 kg, l = 0.2 m, I = 0.027 kg m^2 per link; centres of mass at
# half length and gravity along -Y (the paper leaves both open: they are parameters).
params = ArmParameters.table1()
model = ArmModel(params)

q = np.array([0.5, 1.0])
np.set_printoptions(precision=4, suppress=True)
print(f"M(q) at q = {q}:")
print(model.M(q))
print(f"G(q) = {model.G(q)} N m, end effector kappa(q) = {model.kappa(q)} m")
assert np.allclose(model.M(q), model.M(q).T) and np.all(np.linalg.eigvalsh(model.M(q)) > 0)


# -- 2. A free swing ------------------------------------------------------------------
# The Robot block integrates M qdd + C qd + G + tau_ext = tau (eq. 4).  With no
# actuator torque and no environment both inputs are fixed at zero.
def energy_of(result):
    """Total and kinetic energy of the arm along a simulation result."""
    q, qd = result["robot.q"], result["robot.qd"]
    E = np.array([model.energy(a, b) for a, b in zip(q, qd)])
    T = np.array([model.kinetic_energy(a, b) for a, b in zip(q, qd)])
    return E, T


q0 = [1.0, 1.5]
free = Diagram("free_swing")
robot = free.add(Robot(model, q0=q0, name="robot"))
free.fix_input(robot.inputs.tau, np.zeros(2))
free.fix_input(robot.inputs.tau_ext, np.zeros(2))
res_free = simulate(free, 5.0, solver="rk4", dt=1e-3)

E_free, T_free = energy_of(res_free)
drift = np.abs(E_free - E_free[0]).max()
print(f"free swing: E(0) = {E_free[0]:.4f} J, largest kinetic energy {T_free.max():.3f} J, "
      f"energy drift {drift:.2e} J ({drift / T_free.max():.1e} of it)")
assert drift < 1e-6 * T_free.max()

# -- 3. A damping environment ---------------------------------------------------------
# tau_ext = C_E qd + G_E (q - q0) is the torque the robot spends on the environment.
# With stiffness 0 it only dissipates: the power qd . tau_ext is never negative.
damped = Diagram("damped_swing")
damped.add(Robot(model, q0=q0, name="robot"),
           JointDampingStiffness(damping=0.05, stiffness=0.0, name="env"))
damped.connect("robot.q", "env.q")
damped.connect("robot.qd", "env.qd")
damped.connect("env.tau_ext", "robot.tau_ext")
damped.fix_input("robot.tau", np.zeros(2))
res_damped = simulate(damped, 5.0, dt=1e-3)

E_damped, _ = energy_of(res_damped)
print(f"damped swing: E {E_damped[0]:.4f} -> {E_damped[-1]:.4f} J, "
      f"largest one-step change {np.diff(E_damped).max():.2e} J")
assert np.all(np.diff(E_damped) < 1e-12)

# -- 4. A wall along Y ------------------------------------------------------------------
# A floor at y = -0.25 m (side=-1: the wall fills y < -0.25), stiffness 2000 N/m and a
# little damping.  The contact force acts only while the end effector is in the floor.
contact = Diagram("floor")
contact.add(Robot(model, q0=[0.0, 0.0], name="robot"),
            CartesianWall(-0.25, k=2000.0, c=2.0, model=model, side=-1, name="floor"))
contact.connect("robot.q", "floor.q")
contact.connect("robot.qd", "floor.qd")
contact.connect("floor.tau_ext", "robot.tau_ext")
contact.fix_input("robot.tau", np.zeros(2))
res_wall = simulate(contact, 5.0, dt=1e-3)

depth = np.maximum(-0.25 - res_wall["robot.x"][:, 1], 0.0)
E_wall = energy_of(res_wall)[0] + 0.5 * 2000.0 * depth**2  # arm + spring energy
touching = depth > 0
print(f"floor: deepest {depth.max() * 1e3:.1f} mm, in contact {touching.mean() * 100:.0f} % "
      f"of the time, largest push {-res_wall['floor.f_ext'][:, 1].min():.1f} N")
assert np.all(res_wall["floor.f_ext"][~touching] == 0.0)
assert E_wall[-1] < E_wall[0]

# -- 5. The figure ------------------------------------------------------------------------
fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
top.plot(res_free.t, E_free, label="free swing")
top.plot(res_damped.t, E_damped, label="damping environment, $C_E = 0.05$")
top.plot(res_wall.t, E_wall, label="floor at $y = -0.25$ m (arm + spring)")
top.set_ylabel("energy [J]")
top.legend(loc="center right", bbox_to_anchor=(1.0, 0.66), fontsize="small")
bottom.semilogy(res_free.t[1:], np.abs(E_free[1:] - E_free[0]))
bottom.set_ylabel(r"free swing $|E(t) - E(0)|$ [J]")
bottom.set_xlabel("time [s]")
fig.suptitle("Table I arm: energy (RK4, 1 ms)")
fig.tight_layout()
fig.savefig("robot_energy.png", dpi=100)
print("saved robot_energy.png")
