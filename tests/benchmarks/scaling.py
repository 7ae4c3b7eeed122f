"""How the engine scales: RBF centres (16 to 1024) and arm links (2, 3, 6).

Run ``python tests/benchmarks/scaling.py [--t-final T] [--jit] [--mx]
[--max-centres N]``.  Each row times the same diagram with the numeric
backend and the compiled backend (RK4 at 1 ms, after one untimed run of the
same length that traces the diagram and builds its segment functions), and
prints the wall time per simulated second and the ratio; ``--jit`` adds the
backend compiled to C (with the first run's time, which includes compiling
unless the library is cached), ``--mx`` the matrix graph (``graph="MX"``).
The RBF rows use the tracking diagram (paper trajectory, adaptive
controller) with a square grid of ``q`` centres; the link rows use an
n-link arm under PD + gravity compensation holding a pose.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings

import numpy as np

from admittance.analysis.tracking import tracking_diagram
from admittance.blocks import ArmModel, ArmParameters, Constant, PDGravity, RBFLayer, Robot
from admittance.diagrams import Diagram, simulate


def rbf_diagram(per_joint: int) -> Diagram:
    q_layer = RBFLayer.grid([0.3, -2.6], [2.6, 0.3], per_joint, width_factor=1.5)
    qd_layer = RBFLayer.grid([-6.0, -6.0], [6.0, 6.0], 5, width_factor=1.5)
    return tracking_diagram("adaptive", "paper", q_layer=q_layer, qd_layer=qd_layer)


def arm_diagram(n: int) -> Diagram:
    params = ArmParameters([2.0] * n, [0.2] * n, [0.1] * n, [0.027] * n)
    model = ArmModel(params)
    d = Diagram(f"arm{n}")
    goal = d.add(Constant(np.full(n, 0.2), name="goal"))
    still = d.add(Constant(np.zeros(n), name="still"))
    ctrl = d.add(PDGravity(model, kp=100.0, kd=20.0, name="controller"))
    robot = d.add(Robot(model, q0=np.zeros(n), name="robot"))
    d.connect(goal.outputs.y, ctrl.inputs.q_d)
    d.connect(still.outputs.y, ctrl.inputs.qd_d)
    d.connect(robot.outputs.q, ctrl.inputs.q)
    d.connect(robot.outputs.qd, ctrl.inputs.qd)
    d.connect(ctrl.outputs.tau, robot.inputs.tau)
    d.fix_input(robot.inputs.tau_ext, np.zeros(n))
    return d


def timed(built, t_final, backend, jit=False, graph="SX"):
    t0 = time.perf_counter()
    simulate(built, t_final, backend=backend, log_every=10, jit=jit,  # warm-up: trace, compile
             graph=graph)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = simulate(built, t_final, backend=backend, log_every=10, jit=jit, graph=graph)
    return time.perf_counter() - t0, res, first


def row(label, diagram, t_final, jit, mx):
    built = diagram.build()
    num, a, _ = timed(built, t_final, "numeric")
    comp, b, _ = timed(built, t_final, "compiled")
    diff = max(float(np.max(np.abs(a[k] - b[k]))) for k in ("robot.q", "robot.qd"))
    line = (f"  {label:24s} numeric {num / t_final * 1e3:8.1f} ms/s   compiled "
            f"{comp / t_final * 1e3:7.1f} ms/s ({num / comp:5.1f}x)")
    if mx:
        matrix, m, _ = timed(built, t_final, "compiled", graph="MX")
        diff = max(diff, *(float(np.max(np.abs(a[k] - m[k]))) for k in ("robot.q", "robot.qd")))
        line += f"   MX {matrix / t_final * 1e3:7.1f} ms/s ({num / matrix:5.1f}x)"
    if jit:
        fast, c, first = timed(built, t_final, "compiled", jit=True)
        diff = max(diff, *(float(np.max(np.abs(a[k] - c[k]))) for k in ("robot.q", "robot.qd")))
        line += (f"   + JIT {fast / t_final * 1e3:7.1f} ms/s ({num / fast:5.1f}x, first run "
                 f"{first:.1f} s)")
    print(f"{line}   |dq| {diff:.0e}", flush=True)


def main(argv=None):
    warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=1.0)
    ap.add_argument("--jit", action="store_true", help="also time the compiled backend "
                    "compiled to C (the first run's time includes compiling, unless cached)")
    ap.add_argument("--mx", action="store_true", help="also time the compiled backend on "
                    "CasADi's matrix graph (graph='MX', virtual machine)")
    ap.add_argument("--max-centres", type=int, default=32,
                    help="largest grid per joint in the RBF rows (default 32: 1024 centres)")
    args = ap.parse_args(argv)
    print(f"wall time per simulated second, RK4 1 ms, {args.t_final:g} s runs")
    print(" RBF centres over q (x 25 over qd):")
    for per_joint in (p for p in (4, 8, 16, 32) if p <= args.max_centres):
        row(f"{per_joint}x{per_joint} = {per_joint**2} centres", rbf_diagram(per_joint),
            args.t_final, args.jit, args.mx)
    print(" arm links (PD + gravity):")
    for n in (2, 3, 6):
        row(f"{n} links", arm_diagram(n), args.t_final, args.jit, args.mx)
    return 0


if __name__ == "__main__":
    sys.exit(main())
