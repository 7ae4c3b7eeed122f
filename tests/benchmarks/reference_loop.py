"""Speed of the engine on the reference loop, against python-control and a monolithic RHS.

Run ``python tests/benchmarks/reference_loop.py [--runs N]``.  All three
implementations integrate the same five functions (``reference_model.py``)
with scipy ``solve_ivp`` RK45, rtol 1e-6, atol 1e-8, output every 10 ms, in
this one process; the script prints each median wall time, the evaluations
made, the time per evaluation and the ratios, then the engine's fixed-step
RK4 (1 ms) figure.  The "chained by hand" row is the five block functions
called in order from one RHS, i.e. the blocks' own cost without a framework.
It exits non-zero if any run disagrees with the reference answers
(``q(10)`` within 1e-6; max observer error on [2, 10] s within 1e-6 of
9.9043e-4).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import casadi as ca
import control as ct
import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reference_model as rm

from admittance.blocks import Continuous, Function, Source
from admittance.diagrams import Diagram, simulate


# -- the loop as engine blocks, wrapping the same functions --------------------
class Reference(Source):
    def __init__(self):
        super().__init__("reference")
        self.add_output("q_r", 2, unit="rad")

    def output(self, t, p, xp):
        return rm.reference(t)


class Environment(Function):
    def __init__(self):
        super().__init__("environment")
        self.add_input("q", 2, unit="rad")
        self.add_input("qd", 2, unit="rad/s")
        self.add_output("tau_ext", 2, unit="N m")

    def output(self, t, u, p, xp):
        return rm.environment(u[0], u[1])


class Controller(Function):
    def __init__(self):
        super().__init__("controller")
        for name, unit in (("q_r", "rad"), ("q", "rad"), ("qd", "rad/s"), ("tau_hat", "N m")):
            self.add_input(name, 2, unit=unit)
        self.add_output("tau", 2, unit="N m")

    def output(self, t, u, p, xp):
        return rm.controller(*u)


class Robot(Continuous):
    def __init__(self):
        super().__init__("robot")
        self.add_input("tau", 2, unit="N m")
        self.add_input("tau_ext", 2, unit="N m")
        self.add_output("q", 2, unit="rad", feedthrough=())
        self.add_output("qd", 2, unit="rad/s", feedthrough=())
        self.declare_state(4, rm.X0[:4])

    def output(self, t, x, u, p, xp):
        return x[:2], x[2:]

    def derivative(self, t, x, u, p, xp):
        return rm.robot_deriv(x, u[0], u[1])


class Observer(Continuous):
    def __init__(self):
        super().__init__("observer")
        self.add_input("q", 2, unit="rad")
        self.add_input("qd", 2, unit="rad/s")
        self.add_input("tau", 2, unit="N m")
        self.add_output("tau_hat", 2, unit="N m", feedthrough=())
        self.declare_state(4, 0.0)

    def output(self, t, x, u, p, xp):
        return x[2:]

    def derivative(self, t, x, u, p, xp):
        return rm.observer_deriv(x, u[0], u[1], u[2])


def build_engine_diagram() -> Diagram:
    d = Diagram("reference_loop")
    ref, env, ctrl, rob, obs = d.add(Reference(), Environment(), Controller(), Robot(),
                                     Observer())
    d.connect(ref.outputs.q_r, ctrl.inputs.q_r)
    for sink in (env, ctrl, obs):
        d.connect(rob.outputs.q, sink.inputs.q)
        d.connect(rob.outputs.qd, sink.inputs.qd)
    d.connect(obs.outputs.tau_hat, ctrl.inputs.tau_hat)
    d.connect(ctrl.outputs.tau, rob.inputs.tau)
    d.connect(ctrl.outputs.tau, obs.inputs.tau)
    d.connect(env.outputs.tau_ext, rob.inputs.tau_ext)
    return d


# -- the three implementations -------------------------------------------------
def run_engine(built, solver="adaptive", backend="numeric", jit=False):
    if solver == "cvodes":
        res = simulate(built, rm.T_END, solver="cvodes", backend="compiled", rtol=rm.RTOL,
                       atol=rm.ATOL, log_dt=0.01)
        return (res.t, res["robot.q"], res["robot.qd"], res["observer.tau_hat"], 0)
    if solver == "adaptive":
        res = simulate(built, rm.T_END, solver="adaptive", method="RK45", rtol=rm.RTOL,
                       atol=rm.ATOL, log_dt=0.01)
    else:
        res = simulate(built, rm.T_END, solver="rk4", dt=1e-3, log_every=10, backend=backend,
                       jit=jit)
    return (res.t, res["robot.q"], res["robot.qd"], res["observer.tau_hat"],
            res.meta["n_evaluations"])


def run_monolithic(rhs=rm.monolithic_rhs):
    sol = solve_ivp(rhs, (0.0, rm.T_END), rm.X0, method="RK45", rtol=rm.RTOL,
                    atol=rm.ATOL, t_eval=rm.T_OUT)
    return sol.t, sol.y[0:2].T, sol.y[2:4].T, sol.y[6:8].T, sol.nfev


CONTROL_CALLS = [0]  # evaluations of python-control's closed loop (counted in the robot)


def vec(name):
    return [f"{name}[0]", f"{name}[1]"]


def build_control():
    ref = ct.nlsys(None, lambda t, x, u, p: rm.reference(t), inputs=0, outputs=vec("qr"),
                   name="reference")
    env = ct.nlsys(None, lambda t, x, u, p: rm.environment(u[0:2], u[2:4]),
                   inputs=vec("q") + vec("qd"), outputs=vec("tau_ext"), name="environment")
    ctrl = ct.nlsys(None, lambda t, x, u, p: rm.controller(u[0:2], u[2:4], u[4:6], u[6:8]),
                    inputs=vec("qr") + vec("q") + vec("qd") + vec("tau_hat"),
                    outputs=vec("tau"), name="controller")
    def robot_upd(t, x, u, p):
        CONTROL_CALLS[0] += 1
        return rm.robot_deriv(x, u[0:2], u[2:4])

    robot = ct.nlsys(robot_upd, None,
                     states=vec("q") + vec("qd"), inputs=vec("tau") + vec("tau_ext"),
                     outputs=vec("q") + vec("qd"), name="robot")
    obs = ct.nlsys(lambda t, x, u, p: rm.observer_deriv(x, u[0:2], u[2:4], u[4:6]),
                   lambda t, x, u, p: x[2:4], states=vec("p_hat") + vec("tau_hat_s"),
                   inputs=vec("q") + vec("qd") + vec("tau"), outputs=vec("tau_hat"),
                   name="observer")
    return ct.interconnect([ref, env, ctrl, robot, obs], inputs=[],
                           outputs=vec("q") + vec("qd") + vec("tau_hat"), name="closed_loop")


def run_control(sys_):
    x0 = np.zeros(sys_.nstates)
    x0[sys_.state_labels.index("robot_q[0]")] = rm.X0[0]
    x0[sys_.state_labels.index("robot_q[1]")] = rm.X0[1]
    CONTROL_CALLS[0] = 0
    resp = ct.input_output_response(sys_, rm.T_OUT, 0, x0, solve_ivp_method="RK45",
                                    solve_ivp_kwargs=dict(rtol=rm.RTOL, atol=rm.ATOL))
    y = resp.outputs.T
    return resp.time, y[:, 0:2], y[:, 2:4], y[:, 4:6], CONTROL_CALLS[0]


# -- the same ODE written by hand in CasADi (the reference table's limit rows) ----
def casadi_ode():
    """The monolithic RHS as one CasADi SX expression, as ``peers/b_casadi.py`` writes it."""
    x, t = ca.SX.sym("x", 8), ca.SX.sym("t")
    q1, q2, qd1, qd2 = x[0], x[1], x[2], x[3]
    c2, s2 = ca.cos(q2), ca.sin(q2)
    m11, m12, m22 = rm.A1 + 2 * rm.A2 * c2, rm.A3 + rm.A2 * c2, rm.A3
    h = -rm.A2 * s2
    c11, c12, c21, c22 = h * qd2, h * (qd1 + qd2), -h * qd1, 0.0
    c12q = ca.cos(q1 + q2)
    g1, g2 = rm.G1C * ca.cos(q1) + rm.G2C * c12q, rm.G2C * c12q
    te1, te2 = rm.CE * qd1 + rm.GE * (q1 - rm.Q0[0]), rm.CE * qd2 + rm.GE * (q2 - rm.Q0[1])
    e = ca.exp(-t)
    tau1 = g1 + rm.KP * (0.3 + 0.2 * e - q1) - rm.KD * qd1 + x[6]
    tau2 = g2 + rm.KP * (0.3 * e - q2) - rm.KD * qd2 + x[7]
    b1 = tau1 - (c11 * qd1 + c12 * qd2) - g1 - te1
    b2 = tau2 - (c21 * qd1 + c22 * qd2) - g2 - te2
    det = m11 * m22 - m12 * m12
    r1 = m11 * qd1 + m12 * qd2 - x[4]
    r2 = m12 * qd1 + m22 * qd2 - x[5]
    u1 = tau1 + (c11 * qd1 + c21 * qd2) - g1
    u2 = tau2 + (c12 * qd1 + c22 * qd2) - g2
    xdot = ca.vertcat(qd1, qd2, (m22 * b1 - m12 * b2) / det, (-m12 * b1 + m11 * b2) / det,
                      u1 - x[6] + rm.L1 * r1, u2 - x[7] + rm.L1 * r2, rm.L2 * r1, rm.L2 * r2)
    return x, t, xdot


def hand_written_rk4(jit_dir, n=10000, h=1e-3):
    """RK4 1 ms, the step mapaccum'ed over all steps, JIT-compiled with CasADi's
    'shell' compiler (gcc -O3 -march=native), as in the reference table."""
    x, t, xdot = casadi_ode()
    f = ca.Function("f", [x, t], [xdot])
    k1 = f(x, t)
    k2 = f(x + h / 2 * k1, t + h / 2)
    k3 = f(x + h / 2 * k2, t + h / 2)
    k4 = f(x + h * k3, t + h)
    step = ca.Function("step", [x, t], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    xs, ts = ca.MX.sym("x0", 8), ca.MX.sym("t", 1, n)
    cwd = os.getcwd()
    os.chdir(jit_dir)  # CasADi writes its jit temporaries to the working directory
    try:
        sim = ca.Function("simj", [xs, ts], [step.mapaccum("sim", n)(xs, ts)],
                          {"jit": True, "compiler": "shell", "jit_temp_suffix": False,
                           "jit_name": "hand_rk4",
                           "jit_options": {"flags": ["-O3", "-march=native"],
                                           "directory": str(jit_dir)}})
    finally:
        os.chdir(cwd)
    grid = (np.arange(n) * h).reshape(1, -1)

    def run():
        X = np.hstack((rm.X0[:, None], np.asarray(sim(rm.X0, grid)))).T
        return np.linspace(0, rm.T_END, n + 1), X[:, 0:2], X[:, 2:4], X[:, 6:8], 4 * n
    return run


def hand_written_cvodes():
    """CVODES BDF, rtol 1e-6 / atol 1e-8, on the 10 ms output grid."""
    x, t, xdot = casadi_ode()
    F = ca.integrator("F", "cvodes", {"x": x, "t": t, "ode": xdot}, 0.0, rm.T_OUT[1:].tolist(),
                      {"abstol": rm.ATOL, "reltol": rm.RTOL, "max_num_steps": 100000})

    def run():
        X = np.hstack((rm.X0[:, None], np.asarray(F(x0=rm.X0)["xf"]))).T
        return rm.T_OUT, X[:, 0:2], X[:, 2:4], X[:, 6:8], int(F.stats().get("nfevals", 0))
    return run


def timed(fn, runs):
    out = fn()  # warm-up
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def check(name, out):
    q_final, err = rm.metrics(*out[:4])
    dq = float(np.max(np.abs(q_final - rm.Q_FINAL)))
    de = abs(err - rm.MAX_OBS_ERR_2_10)
    ok = dq < 1e-6 and de < 1e-6
    print(f"  {name:34s} |q(10) - ref| = {dq:.1e}, max obs err [2,10] = {err:.5e} "
          f"({'agrees' if ok else 'DISAGREES'})")
    return ok


def main(argv=None):
    # casadi notes once that numpy functions met casadi symbols (the model's np.cos)
    warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7, help="timed runs per implementation")
    args = ap.parse_args(argv)
    built = build_engine_diagram().build()
    csys = build_control()
    jit_dir = tempfile.TemporaryDirectory(prefix="hand-written-jit-")
    hand = {"rk4": hand_written_rk4(jit_dir.name), "bdf": hand_written_cvodes()}
    rows = []
    for name, fn in (("monolithic numpy RHS, RK45", run_monolithic),
                     ("block functions chained by hand", lambda: run_monolithic(rm.chained_rhs)),
                     ("python-control interconnect, RK45", lambda: run_control(csys)),
                     ("admittance engine, RK45", lambda: run_engine(built)),
                     ("admittance engine, RK4 1 ms", lambda: run_engine(built, "rk4")),
                     ("compiled backend, RK4 1 ms", lambda: run_engine(built, "rk4", "compiled")),
                     ("compiled + JIT, RK4 1 ms",
                      lambda: run_engine(built, "rk4", "compiled", jit=True)),
                     ("compiled, CVODES BDF", lambda: run_engine(built, "cvodes")),
                     ("hand-written CasADi, RK4 1 ms, JIT", lambda: hand["rk4"]()),
                     ("hand-written CasADi, CVODES BDF", lambda: hand["bdf"]())):
        med, out = timed(fn, args.runs)
        rows.append((name, med, out))
    del fn
    hand.clear()  # CasADi deletes its jit temporaries with the function, before the folder
    base, ctl = rows[0][1], rows[2][1]
    print(f"reference loop, 10 s simulated, median of {args.runs} runs "
          f"(numpy {np.__version__}, python-control {ct.__version__}, casadi {ca.__version__})")
    print(f"  {'implementation':36s} {'median':>10s} {'evals':>7s} {'us/eval':>8s} "
          f"{'/monolithic':>11s} {'/control':>9s}")
    for name, med, out in rows:
        per_eval = f"{med / out[4] * 1e6:8.1f}" if out[4] else f"{'-':>8s}"
        print(f"  {name:36s} {med * 1e3:8.2f} ms {out[4] or '-':>7} {per_eval} "
              f"{med / base:11.4f} {med / ctl:9.5f}")
    print("  (compiled rows: the first, untimed run traces and compiles; the diagram's "
          "compiled functions are cached on it, the C library on disk)")
    ok = all([check(name, out) for name, _, out in rows])
    t = {name: med for name, med, _ in rows}
    engine, chained = rows[3], rows[1]
    print(f"engine / python-control (RK45): {engine[1] / ctl:.3f}  (goal: <= 0.5)")
    overhead = (engine[1] - chained[1]) / engine[2][4] * 1e6
    print(f"engine overhead above the bare block functions: {overhead:.1f} us per evaluation")
    jit, hand = t["compiled + JIT, RK4 1 ms"], t["hand-written CasADi, RK4 1 ms, JIT"]
    print(f"python-control / compiled + JIT: {ctl / jit:.0f}x  (goal: >= 200x)")
    print(f"compiled + JIT / hand-written JIT: {jit / hand:.2f}  (goal: <= 2)")
    bdf, hand_b = t["compiled, CVODES BDF"], t["hand-written CasADi, CVODES BDF"]
    print(f"compiled CVODES / hand-written CVODES: {bdf / hand_b:.2f}  (goal: <= 3)")
    jit_dir.cleanup()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
