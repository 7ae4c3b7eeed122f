"""Tutorial: build and simulate your first diagram.

A cart on a damper, position-controlled by a PD law to a step.  The script
writes a block of its own, wires it with library blocks, simulates, plots,
saves the result, and shows what a wiring mistake looks like.  Run it with
``python first_diagram.py``; it writes ``first_diagram.png`` and
``first_diagram.npz`` into the current folder.
"""

# --- 1. a block of your own ---------------------------------------------------
import matplotlib

matplotlib.use("Agg")  # draw to files, no window needed

import numpy as np

from admittance.blocks import Continuous, Gain, Logger, Step, Sum, WiringError
from admittance.diagrams import Diagram, load_result, simulate


class Cart(Continuous):
    """A mass on a damper: ``m v' = force - b v``, ``x' = v``."""

    def __init__(self, mass, damping, name="cart"):
        super().__init__(name)
        self.add_input("force", unit="N", description="applied force")
        # outputs are the state: they do not depend on the force right now
        self.add_output("position", unit="m", feedthrough=())
        self.add_output("velocity", unit="m/s", feedthrough=())
        self.add_parameter("m", float(mass))
        self.add_parameter("b", float(damping))
        self.declare_state(2, [0.0, 0.0])  # [position, velocity]

    def output(self, t, x, u, p, xp):
        return x[0], x[1]

    def derivative(self, t, x, u, p, xp):
        (force,) = u
        return xp.stack([x[1], (force - p.b * x[1]) / p.m])


# --- 2. wire it with library blocks ---------------------------------------------
d = Diagram("cart_pd")
ref = d.add(Step(0.0, after=1.0, unit="m", name="ref"))  # 1 m from t = 0
err = d.add(Sum("+-", unit="m", name="err"))
kp = d.add(Gain(40.0, unit_in="m", unit_out="N", name="kp"))
kd = d.add(Gain(-8.0, unit_in="m/s", unit_out="N", name="kd"))
force = d.add(Sum("++", unit="N", name="force"))
cart = d.add(Cart(mass=2.0, damping=1.0))
scope = d.add(Logger({"position": (), "force": ()}, name="scope"))

d.connect(ref.outputs.y, err.inputs.u0)
d.connect(cart.outputs.position, err.inputs.u1)
d.connect(err.outputs.y, kp.inputs.u)
d.connect(cart.outputs.velocity, kd.inputs.u)
d.connect(kp.outputs.y, force.inputs.u0)
d.connect("kd.y", "force.u1")  # "block.port" strings work too
d.connect(force.outputs.y, cart.inputs.force)
d.connect(cart.outputs.position, scope.inputs.position)
d.connect(force.outputs.y, scope.inputs.force)

print(d.build().describe())

# --- 3. simulate, check, plot, save -----------------------------------------------
result = simulate(d, 6.0, dt=1e-3)
print(result)
final = result["cart.position"][-1]
print(f"position at t = 6 s: {final:.6f} m")
assert abs(final - 1.0) < 1e-3  # the PD loop settles on the step

# the same loop is linear: compare with its closed-form step response
wn, zeta = np.sqrt(40.0 / 2.0), (1.0 + 8.0) / (2 * np.sqrt(40.0 * 2.0))
t = result.t
wd = wn * np.sqrt(1 - zeta**2)
exact = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
error = np.max(np.abs(result["cart.position"] - exact))
print(f"largest deviation from the analytic step response: {error:.1e} m")
assert error < 1e-6

fig = result.plot("scope", title="PD position control of a cart")
fig.savefig("first_diagram.png", dpi=100)
path = result.save("first_diagram.npz")
assert np.array_equal(load_result(path)["cart.position"], result["cart.position"])

# --- 4. a wiring mistake, and what it tells you ---------------------------------------
try:
    d.connect(cart.outputs.velocity, err.inputs.u1)
except WiringError as exc:
    print("WiringError:", exc)
