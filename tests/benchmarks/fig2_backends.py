"""The paper's Fig. 2 diagram (learning run, Q = 1), numeric against compiled backends.

Run ``python tests/benchmarks/fig2_backends.py [--t-final T] [--jit]
[--scenario FILE]``.  ``--scenario`` takes a TOML scenario (default: the
paper's), e.g. the Franka Panda's 7 joints (``[robot] description = "panda"``,
as in ``docs/robots.rst``), whose compiled-to-C run the URDF issue asks to be
at least 20x faster than the numeric one (``--goal 20`` makes the script exit
non-zero when the JIT row is slower than that).  The same built diagram
(RBF inner loop, observer, admittance, ADP learner with its interval events)
is simulated with RK4 (at the scenario's ``solver.dt``, 1 ms for the paper's;
``--dt`` overrides it) by the numeric backend
and by the compiled one (after an untimed run that traces it and builds
its segments); with ``--repeat N`` each backend runs N times in turns and its
fastest run counts.  The script prints the wall times, the ratios, the largest
difference between the two results and the learned gains.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings

import numpy as np

from admittance.diagrams import simulate
from admittance.diagrams.fig2 import fig2_diagram


def main(argv=None):
    warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=12.0,
                    help="simulated time [s]; 12 s is the reproduction's learning run")
    ap.add_argument("--jit", action="store_true", help="also time the JIT-compiled backend")
    ap.add_argument("--scenario", help="scenario TOML file (default: the paper's)")
    ap.add_argument("--dt", type=float, default=None,
                    help="RK4 step [s] (default: the scenario's solver.dt)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="time each backend this many times, in turns, and keep each one's "
                         "fastest (a shared machine's speed drifts within a minute)")
    ap.add_argument("--goal", type=float, default=None,
                    help="exit 1 unless numeric / (compiled + JIT) reaches this ratio")
    args = ap.parse_args(argv)
    scenario = None
    if args.scenario:
        from admittance.analysis.scenario import load_scenario

        scenario = load_scenario(args.scenario)
    Q = float(scenario.get("cost.Q")[0]) if scenario is not None else 1.0
    dt = args.dt or (float(scenario.get("solver.dt")) if scenario is not None else 1e-3)
    built = fig2_diagram(scenario, Q).build()
    n = built.leaf("robot").block.n if hasattr(built.leaf("robot").block, "n") else "?"
    backends = [("numeric", {})] + [
        ("compiled + JIT" if jit else "compiled", {"backend": "compiled", "jit": jit})
        for jit in ((False, True) if args.jit else (False,))]
    first = {}
    for name, opts in backends[1:]:  # traces, and compiles (or loads the cached library)
        t0 = time.perf_counter()
        simulate(built, args.t_final, dt=dt, log_every=10, **opts)
        first[name] = time.perf_counter() - t0
    best = {name: np.inf for name, _ in backends}
    results = {}
    for _ in range(max(1, args.repeat)):  # in turns: a drift in the machine's speed hits all
        for name, opts in backends:
            t0 = time.perf_counter()
            results[name] = simulate(built, args.t_final, dt=dt, log_every=10, **opts)
            best[name] = min(best[name], time.perf_counter() - t0)
    num, t_num = results["numeric"], best["numeric"]
    rows = [(name if name not in first else f"{name} (first run {first[name]:.1f} s)",
             best[name], results[name]) for name, _ in backends]
    print(f"Fig. 2 learning run, {n} joints, Q = {Q:g}, {args.t_final:g} s at RK4 {dt * 1e3:g} ms, "
          f"{len(num.events.get('learner', []))} learner events; fastest of {max(1, args.repeat)}")
    for name, wall, res in rows:
        diff = max(float(np.max(np.abs(res[k] - num[k]))) for k in num)
        print(f"  {name:32s} {wall:7.2f} s   numeric / this {t_num / wall:5.1f}   "
              f"max difference {diff:.1e}   backend {res.meta['backend']}")
    print("  learned K (joint 1):", np.round(num["learner.K"][-1][0], 6))
    if args.goal is not None and args.jit:
        ratio = t_num / rows[-1][1]
        print(f"numeric / compiled + JIT: {ratio:.1f}x (goal: >= {args.goal:g}x)")
        return 0 if ratio >= args.goal else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
