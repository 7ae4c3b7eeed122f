"""Linearize Fig. 2 at the learned operating point: eigenvalues against the stability report,
a Bode plot of the admittance loop and its margins."""
import matplotlib

matplotlib.use("Agg")
import control as ct
import matplotlib.pyplot as plt
import numpy as np

from admittance.analysis.adp_studies import environment_diagram
from admittance.analysis.analyze import (
    loop_margins,
    scenario_admittance_loop,
    scenario_stability,
)
from admittance.analysis.lqr import environment_lqr
from admittance.analysis.preflight import admittance_loop_poles
from admittance.analysis.scenario import parse_scenario
from admittance.blocks.observer import bandwidth_gain
from admittance.diagrams import find_operating_point, linearize, simulate, state_names
from admittance.diagrams.fig2 import fig2_diagram, scenario_K0

# -- 1. Learn in the Fig. 2 loop
# The paper's scenario with the computed-torque inner loop and a short learning
# phase (40 intervals of 50 ms), compiled: the learner's discrete state then
# holds the learned gain, and the loop runs on under it.
scenario = parse_scenario({"cost": {"Q": 1.0}, "inner_loop": {"controller": "computed_torque"},
                           "learning": {"intervals": 40, "interval": 0.05}})
d = fig2_diagram(scenario)
t_end = 0.5 + 40 * 0.05 + 1.0
res = simulate(d, t_end, dt=1e-3, log_every=100, backend="compiled")
learner = d["learner"]
xd = {"learner": res.states["learner:discrete"][-1]}
K = learner.unpack(xd["learner"])["K"]
K_star = environment_lqr(0.01, 1.0, -np.eye(2), 1.0, 1.0, n=2).K
print("learned K:\n", K.round(6), f"\n||K - K*|| = {np.linalg.norm(K - K_star):.1e}")
assert learner.unpack(xd["learner"])["learned"] == 1 and np.linalg.norm(K - K_star) < 1e-6

# -- 2. The operating point
# At t = 30 s the desired trajectory has decayed to rest (to e^-30).  The loop's
# equilibrium there, under the learned gain: every derivative zero except those of
# the learner's own states (integrals over the current data interval, which feed
# nothing back), which are held where the run left them.
names = state_names(d)
loop_states = [n for n in names if not n.startswith("learner.")]
x_end = {b: res.states[b][-1] for b in ("admittance", "robot", "observer", "learner")}
op = find_operating_point(d, x0=x_end, t=30.0, xd=xd, state_indices=["learner"],
                          deriv_indices=loop_states)
q = op.states[names.index("robot.q[0]"):names.index("robot.q[0]") + 2]
print(f"operating point found ({op.result.method}): q = {q.round(9)}, "
      f"largest residual {np.max(np.abs(op.result.fun)):.1e}")
assert op.result.success and np.allclose(q, scenario.get("environment.rest"), atol=1e-9)

# -- 3. The whole loop, linearized
# From the observer's estimate (an input point: a perturbation added to tau_hat
# where it is computed) to the joint angles; 32 states, named by block.
G = linearize(d, "observer.tau_hat", "robot.q", x=op, t=30.0, xd=xd)
print(G.nstates, "states:", ", ".join(G.state_labels[:8]), "...")
eig = np.linalg.eigvals(G.A)
report = scenario_stability(scenario, K)
# the observer's error modes (the stability report's A_c - L C_c) are modes of the
# loop, exactly: the observer's error dynamics do not depend on the rest of it.  Each
# is there once per joint in the report; in the loop also once more per joint in the
# learner's matched filter, a copy of the observer's error dynamics
for lam in np.unique(report.observer.round(9)):
    hits = np.sum(np.abs(eig - lam) < 1e-9 * abs(lam))
    print(f"observer mode {lam:.6f}: {np.sum(np.isclose(report.observer, lam))} in the "
          f"report, {hits} loop eigenvalues within 1e-9")
    assert hits == 4
# the data integrals of the learner: pure integrators, 12 zero eigenvalues
print("zero eigenvalues (the learner's integrals):", int(np.sum(np.abs(eig) < 1e-9)))
# the environment under the policy, A - B K in the report, assumes the policy acts on
# the environment directly: linearize that diagram (adp_studies.environment_diagram,
# the environment driven by u = -K xi) and its modes are the report's
ideal, _ = environment_diagram(0.01 * np.ones(2), np.ones(2), K, 1.0, 1.0)
env_eig = np.linalg.eigvals(linearize(ideal, "phi.phi", "env.y", xd={}).A)
env_eig = np.sort(env_eig[np.abs(env_eig) > 1e-9].real)      # without the data integrals
report_env = np.sort(report.environment_learned.real)
print(f"environment under K: report {report_env}, linearized {env_eig}")
assert np.allclose(env_eig, report_env[report_env < -10], rtol=1e-9)  # -1: the exosystem
# in Fig. 2 the admittance filter, the observer and the inner loop realize it: the
# preflight's reduced model (filter and observer, ideal inner loop) gives the slow pair
w_a = 10.0                                      # the scenario's admittance bandwidth
gain = bandwidth_gain(2, scenario.get("observer.bandwidth"))
reduced = admittance_loop_poles(K[0, 0], w_a, float(gain.L1[0, 0]), float(gain.L2[0, 0]),
                                0.01, 1.0)
slow = reduced[np.argmin(np.abs(reduced))]
nearest = eig[np.argmin(np.abs(eig - slow))]
print(f"admittance loop's slow pair: reduced model {slow:.4f}, linearized loop "
      f"{nearest:.4f} ({abs(nearest - slow) / abs(slow):.1e} apart)")
assert abs(nearest - slow) < 1e-2 * abs(slow)
assert np.max(eig.real) < 1e-9                  # stable, up to the held integrals

# -- 4. The admittance loop: Bode plot and margins
# Opened at the admittance's tau_hat input (admittance_loop, linearized from the
# blocks), joint 1 with joint 2's loop closed, in python-control's negative-feedback
# convention (-L: the loop closes with tau_in = +tau_hat)
loops = {label: scenario_admittance_loop(scenario, gain_K)
         for label, gain_K in (("K0", scenario_K0(scenario)), ("learned K", K))}
fig, (ax_mag, ax_phase) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
w = np.geomspace(0.1, 3e3, 600)
for label, L in loops.items():
    m = loop_margins(L, label)
    print("\n".join(m.lines()))
    closed = ct.feedback(L, np.diag([0.0, 1.0]), sign=1)
    L1 = -ct.ss(closed.A, closed.B[:, [0]], closed.C[[0], :], closed.D[0, 0])
    with np.errstate(over="ignore"):  # polynomials evaluated far above the loop's poles
        gm, pm, _, wpc, wgc, _ = ct.stability_margins(L1)
    assert np.isclose(gm, m.gain_margin[0], rtol=1e-9) and gm > 10
    resp = L1(1j * w)
    line, = ax_mag.loglog(w, np.abs(resp), label=f"{label}: gain margin {gm:.1f}")
    ax_phase.semilogx(w, np.degrees(np.unwrap(np.angle(resp))), color=line.get_color())
    ax_mag.plot(wpc, 1 / gm, "o", color=line.get_color(), mfc="none")
ax_mag.axhline(1.0, color="k", lw=0.8)
ax_phase.axhline(-180.0, color="k", lw=0.8)
ax_mag.set_ylabel("|L1(jw)|")
ax_phase.set_ylabel("phase [deg]")
ax_phase.set_xlabel("w [rad/s]")
ax_mag.legend(fontsize="small")
ax_mag.set_title("Admittance loop of joint 1, linearized from the blocks")
for ax in (ax_mag, ax_phase):
    ax.grid(True, which="both", alpha=0.3)
fig.tight_layout()
fig.savefig("linearize_fig2.png", dpi=90)
# -- end
