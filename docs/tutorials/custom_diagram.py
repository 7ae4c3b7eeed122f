"""Compose a custom diagram: the paper's Fig. 2 with a Cartesian wall instead of eq. 5."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from admittance.analysis.scenario import parse_scenario
from admittance.blocks import CartesianWall
from admittance.diagrams import draw_diagram, simulate
from admittance.diagrams.fig2 import FIG2_WIRES, fig2_diagram, scenario_model

# -- 1. Fig. 2 as the library builds it
scenario = parse_scenario({"cost": {"Q": 1.0}})
d = fig2_diagram(scenario, inner_loop="computed_torque")
print(sorted(d.blocks))
print(len(d.connections), "wires, e.g.", d.connections[:3])
assert set(d.connections) == set(FIG2_WIRES)

# -- 2. Swap the environment
# The end effector starts at y = 0.239 m (q = q_d(0) = [0.5, 0.3]); a stiff
# wall at y = 0.235 m is 4 mm deep in it.  Any block with inputs q, qd and an
# output tau_ext (the torque the robot spends on it, eq. 4) fits.
model = scenario_model(scenario)
wall = CartesianWall(wall=0.235, k=200.0, c=2.0, model=model, name="wall")
custom = fig2_diagram(scenario, inner_loop="computed_torque", environment=wall,
                      learn=False, name="fig2_wall")
print([w for w in custom.connections if "wall" in w[0] or "wall" in w[1]])
draw_diagram(custom, "custom_diagram_blocks.png")

# -- 3. Run it and look at the observer against the wall's true torque
res = simulate(custom, 2.0, dt=1e-3, log_every=5)
err = np.abs(res["observer.tau_hat"] - res["wall.tau_ext"])[res.t > 0.1].max()
print(f"peak wall force {np.abs(res['wall.f_ext']).max():.3f} N; observer error after 0.1 s "
      f"{err:.2e} N m")
assert np.abs(res["wall.f_ext"]).max() > 0.1          # the arm did touch the wall
assert err < 0.05 * np.abs(res["wall.tau_ext"]).max()

# -- 4. Contact ends at a located instant
# The wall declares the zero crossing of its penetration: the scheduler finds the
# instant the end effector leaves it inside the 1 ms step, and the fixed step ends
# there, where the wall force has its kink.  An error-controlled run agrees.
leave = res.events["wall"][0]
ref = simulate(custom, 0.1, solver="adaptive", method="DOP853", rtol=1e-11, atol=1e-13)
print(f"the end effector leaves the wall at t = {leave:.9f} s "
      f"(DOP853 at rtol 1e-11: {ref.events['wall'][0]:.9f} s)")
assert abs(leave - ref.events["wall"][0]) < 1e-7

fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
for j in range(2):
    axes[0].plot(res.t, res["wall.tau_ext"][:, j], label=f"tau_ext{j + 1} (wall)")
    axes[0].plot(res.t, res["observer.tau_hat"][:, j], "--", label=f"tau_hat{j + 1}")
    axes[1].plot(res.t, res["admittance.q_r"][:, j], label=f"q_r{j + 1}")
    axes[1].plot(res.t, res["desired.q_d"][:, j], ":", label=f"q_d{j + 1}")
axes[0].set_ylabel("torque [N m]")
axes[1].set_ylabel("angle [rad]")
axes[1].set_xlabel("time [s]")
for ax in axes:
    ax.legend(fontsize="small", ncol=2)
    ax.grid(True, alpha=0.3)
fig.tight_layout()
fig.savefig("custom_diagram.png", dpi=90)
# -- end
