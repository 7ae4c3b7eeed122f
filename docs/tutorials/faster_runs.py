"""Faster runs: the compiled backend, C code, a stiff solver and batches of copies."""
import shutil
import time
import warnings

import matplotlib

matplotlib.use("Agg")
import math

import matplotlib.pyplot as plt
import numpy as np

from admittance.analysis.examples import arm_in_contact
from admittance.blocks import Function, Integrator
from admittance.diagrams import Diagram, simulate, simulate_batch
from admittance.diagrams.compiled import BackendWarning

# casadi notes once that numpy functions met its symbols; tracing relies on it
warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")

# -- 1. The same diagram on both backends
built = arm_in_contact().build()  # build once: the compiled functions are cached on it
t0 = time.perf_counter()
numeric = simulate(built, 5.0, dt=1e-3, log_every=10)
t_numeric = time.perf_counter() - t0
traced = simulate(built, 5.0, dt=1e-3, log_every=10, backend="compiled")  # traces
t0 = time.perf_counter()
compiled = simulate(built, 5.0, dt=1e-3, log_every=10, backend="compiled")
t_compiled = time.perf_counter() - t0
diff = max(float(np.max(np.abs(numeric[k] - compiled[k]))) for k in numeric)
print(f"numeric {t_numeric:.2f} s, compiled {t_compiled:.3f} s "
      f"(traced in {traced.meta['compile_time']:.3f} s), largest difference {diff:.1e}")
assert compiled.meta["backend"] == "compiled" and diff < 1e-9

# -- 2. Compiled to C
# jit=True writes the RK4 step and its loops as C, compiles them once per
# machine and caches the library (see admittance.diagrams.codegen).
if shutil.which("cc") or shutil.which("gcc"):
    first = simulate(built, 5.0, dt=1e-3, log_every=10, backend="compiled", jit=True)
    t0 = time.perf_counter()
    in_c = simulate(built, 5.0, dt=1e-3, log_every=10, backend="compiled", jit=True)
    t_c = time.perf_counter() - t0
    print(f"in C: {t_c:.3f} s; library {first.meta['library']} "
          f"({'from the cache' if first.meta['library_cached'] else 'compiled now'})")
    assert max(float(np.max(np.abs(in_c[k] - numeric[k]))) for k in numeric) < 1e-9

# -- 3. A stiff solver
# The arm's loop is stiff (eigenvalues from about -1000 to -5): CVODES with
# CasADi's exact Jacobian takes a few hundred steps where RK4 takes 5000.
stiff = simulate(built, 5.0, solver="cvodes", backend="compiled", rtol=1e-8, atol=1e-10,
                 log_dt=0.01)
err = float(np.max(np.abs(stiff["robot.q"][-1] - numeric["robot.q"][-1])))
print(f"CVODES vs RK4 at t = 5 s: {err:.1e} rad")
assert err < 1e-6

# -- 4. A batch of copies in one call
stiffness = np.linspace(0.2, 10.0, 16)
runs = simulate_batch(built, 2.0, params=[{"environment.stiffness": k} for k in stiffness],
                      log_every=10)
force = [float(np.abs(r["environment.tau_ext"][-1]).max()) for r in runs]
one = simulate(built, 2.0, log_every=10, params={"environment.stiffness": stiffness[5]})
assert np.allclose(runs[5]["robot.q"], one["robot.q"], rtol=0, atol=1e-12)

fig, ax = plt.subplots(figsize=(6, 3.5))
ax.plot(stiffness, force, "o-")
ax.set_xlabel("environment stiffness G_E [N m/rad]")
ax.set_ylabel("max |tau_ext(2 s)| [N m]")
ax.set_title("16 environments, one simulate_batch call")
ax.grid(True, alpha=0.3)
fig.tight_layout()
fig.savefig("faster_runs.png", dpi=100)


# -- 5. What cannot be traced
class PythonMath(Function):
    """Uses math.exp on its input: fine with numbers, meaningless on CasADi symbols."""

    def __init__(self):
        super().__init__("python_math")
        self.add_input("u", ())
        self.add_output("y", ())

    def output(self, t, u, p, xp):
        return math.exp(-float(u[0]))


d = Diagram("untraceable")  # acc' = exp(-acc): acc(t) = log(1 + t)
f, acc = d.add(PythonMath(), Integrator(name="acc"))
d.connect(acc.outputs.y, f.inputs.u)
d.connect(f.outputs.y, acc.inputs.u)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always", BackendWarning)
    res = simulate(d, 1.0, backend="compiled")
print(caught[0].message)
assert res.meta["backend"] == "numeric" and "python_math" in str(caught[0].message)
assert abs(float(res["acc.y"][-1]) - math.log(2.0)) < 1e-10
# -- end
