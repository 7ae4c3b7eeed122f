"""Events and jumps: a bouncing ball and a setpoint step, exact on a fixed step.

Run as a script; every number printed is checked against its closed form.
"""

# --- 1. a bouncing ball from library blocks
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from admittance.blocks import Constant, Gain, Integrator, Step, Sum
from admittance.diagrams import Diagram, simulate

H0, G, E = 10.0, 9.81, 0.8   # drop height (m), gravity (m/s^2), restitution

ball = Diagram("ball")
v = Integrator(initial=0.0, reset="falling", external_initial=True, name="v")
h = Integrator(initial=H0, name="h")
ball.add(Constant(-G, name="g"), v, h, Gain(-E, name="e"))
ball.connect("g.y", "v.u")        # v' = -g
ball.connect("v.y", "h.u")        # h' = v
ball.connect("h.y", "v.reset")    # reset v when h crosses 0 going down ...
ball.connect("v.y", "e.u")
ball.connect("e.y", "v.x0")       # ... to -e times its value just before
# --- 2. simulate it on a coarse fixed step
res = simulate(ball, 8.5, dt=0.01)
t1 = math.sqrt(2 * H0 / G)
exact = [t1]
for k in range(1, 5):
    exact.append(exact[-1] + 2 * E**k * G * t1 / G)
bounces = res.events["v"][:5]
print("bounce times:", np.round(bounces, 6))
print("error against the closed form:", f"{np.max(np.abs(bounces - exact)):.1e} s")
assert np.max(np.abs(bounces - exact)) < 1e-9
# --- 3. a setpoint step under RK4
loop = Diagram("lag")
x, k, s = Integrator(name="x"), Gain(-1.0, name="k"), Sum("++", name="s")
loop.add(Step(0.5037, after=1.0, name="ref"), x, k, s)   # the step is off the 1 ms grid
loop.connect("ref.y", "s.u0")
loop.connect("x.y", "k.u")
loop.connect("k.y", "s.u1")
loop.connect("s.y", "x.u")
lag = simulate(loop, 3.0, dt=1e-3)
closed = np.where(lag.t >= 0.5037, 1 - np.exp(-(lag.t - 0.5037)), 0.0)
err = np.max(np.abs(lag["x.y"] - closed))
print(f"x' = -x + step: max error {err:.1e}")
assert err < 1e-12
# --- 4. plot
fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.2))
a.plot(res.t, res["h.y"])
a.plot(bounces, np.zeros_like(bounces), "o", label="located bounces")
a.set(xlabel="time (s)", ylabel="height (m)", title="bouncing ball, RK4 at 10 ms")
a.legend()
b.plot(lag.t, lag["x.y"], label="RK4, 1 ms")
b.plot(lag.t, closed, "--", label="closed form")
b.set(xlabel="time (s)", ylabel="x", title="first-order lag, step at 0.5037 s")
b.legend()
fig.tight_layout()
fig.savefig("events_and_jumps.png", dpi=100)
