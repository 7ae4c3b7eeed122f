"""Tutorial: blocks from plain functions, a Van der Pol loop from callables.

The Van der Pol oscillator ``q'' - mu (1 - q^2) q' + q = 0`` is built as a
loop of two blocks made from functions, without writing a class: an
:class:`~admittance.blocks.ODEBlock` for the harmonic core ``q'' = force - q``
and a :class:`~admittance.blocks.FunctionBlock` for the nonlinear damping
force ``mu (1 - q^2) q'``.  The script checks the loop against scipy's
``solve_ivp`` on the textbook equations, runs it compiled, shows what a
numpy-only function and a shape mistake do, and writes
``callable_blocks.png``.
"""

# --- 1. two blocks from functions --------------------------------------------------
import math
import warnings

import matplotlib

matplotlib.use("Agg")  # draw to files, no window needed

import matplotlib.pyplot as plt
import numpy as np
from scipy.integrate import solve_ivp

from admittance.blocks import BlockError, FunctionBlock, ODEBlock
from admittance.diagrams import Diagram, simulate
from admittance.diagrams.compiled import BackendWarning


def core(t, x, force, xp):
    """x = [q, q']: the harmonic oscillator driven by a force."""
    return xp.stack([x[1], force - x[0]])


def position_and_rate(t, x):
    """The outputs read the state only, so they do not feed through."""
    return x[0], x[1]


def damping(t, q, qd, mu, xp):
    """The Van der Pol force: negative damping for |q| < 1, positive beyond."""
    return mu * (1.0 - q**2) * qd


oscillator = ODEBlock(core, position_and_rate, initial=[2.0, 0.0], inputs={"force": ()},
                      outputs={"q": (), "qd": ()}, name="oscillator")
vdp_force = FunctionBlock(damping, inputs={"q": (), "qd": ()}, params={"mu": 1.0},
                          name="vdp_force")
print(oscillator.outputs["q"].feedthrough)  # (): g(t, x) takes no inputs

# --- 2. wire the loop and check it against solve_ivp ---------------------------------
d = Diagram("van_der_pol")
d.add(oscillator, vdp_force)
d.connect("oscillator.q", "vdp_force.q")
d.connect("oscillator.qd", "vdp_force.qd")
d.connect("vdp_force.y", "oscillator.force")
built = d.build()

result = simulate(built, 20.0, solver="adaptive", rtol=1e-10, atol=1e-12, log_dt=0.01)


def van_der_pol(t, x, mu=1.0):
    return [x[1], mu * (1 - x[0] ** 2) * x[1] - x[0]]


reference = solve_ivp(van_der_pol, (0.0, 20.0), [2.0, 0.0], t_eval=result.t, rtol=1e-12,
                      atol=1e-12, method="DOP853")
error = np.max(np.abs(result["oscillator.q"] - reference.y[0]))
print(f"callable loop vs solve_ivp on the textbook equations: {error:.1e}")
assert error < 1e-7

# --- 3. the same functions, compiled -------------------------------------------------------
# core and damping compute with xp, so they trace into CasADi; mu is a parameter, so
# a sweep over it traces once
warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")
for mu in (0.5, 1.0, 3.0):
    numeric = simulate(built, 20.0, dt=1e-3, params={"vdp_force.mu": mu})
    compiled = simulate(built, 20.0, dt=1e-3, params={"vdp_force.mu": mu}, backend="compiled")
    assert compiled.meta["backend"] == "compiled"
    gap = np.max(np.abs(numeric["oscillator.q"] - compiled["oscillator.q"]))
    print(f"mu = {mu}: numeric vs compiled {gap:.1e}, amplitude "
          f"{np.max(numeric['oscillator.q'][numeric.t > 10]):.4f}")
    assert gap < 1e-12

# --- 4. a numpy-only function falls back to the numeric backend -------------------------
def loop_with(force_block, name):
    """The oscillator closed by another force block."""
    loop = Diagram(name)
    loop.add(ODEBlock(core, position_and_rate, initial=[2.0, 0.0], inputs={"force": ()},
                      outputs={"q": (), "qd": ()}, name="oscillator"), force_block)
    loop.connect("oscillator.q", f"{force_block.name}.q")
    loop.connect("oscillator.qd", f"{force_block.name}.qd")
    loop.connect(f"{force_block.name}.y", "oscillator.force")
    return loop


# math.pow turns a CasADi symbol into a float (NaN): the check against numpy finds it
math_force = FunctionBlock(lambda t, q, qd: (1.0 - math.pow(q, 2)) * qd,
                           inputs={"q": (), "qd": ()}, name="math_force")
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always", BackendWarning)
    fallback = simulate(loop_with(math_force, "vdp_math"), 20.0, dt=1e-3, backend="compiled")
print("BackendWarning:", caught[0].message)
assert fallback.meta["backend"] == "numeric"
mu_one = simulate(built, 20.0, dt=1e-3)
assert np.max(np.abs(fallback["oscillator.q"] - mu_one["oscillator.q"])) < 1e-12

# --- 5. a shape mistake, and what it tells you -------------------------------------------
wrong = FunctionBlock(lambda t, q, qd: np.array([q, qd]), inputs={"q": (), "qd": ()},
                      name="wrong")  # two numbers for a scalar port
try:
    simulate(loop_with(wrong, "vdp_wrong"), 1.0)
except BlockError as exc:
    print("BlockError:", exc)

# --- 6. plot ---------------------------------------------------------------------------
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.5))
ax1.plot(result.t, result["oscillator.q"], label="blocks from callables")
ax1.plot(reference.t, reference.y[0], "--", label="solve_ivp")
ax1.set_xlabel("t [s]")
ax1.set_ylabel("q")
ax1.legend()
ax2.plot(result["oscillator.q"], result["oscillator.qd"])
ax2.set_xlabel("q")
ax2.set_ylabel("q'")
ax2.set_title("limit cycle, mu = 1")
fig.tight_layout()
fig.savefig("callable_blocks.png", dpi=100)
