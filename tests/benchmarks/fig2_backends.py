"""The paper's Fig. 2 diagram (learning run, Q = 1), numeric against compiled backends.

Run ``python tests/benchmarks/fig2_backends.py [--t-final T] [--jit]``.  The
same built diagram (RBF inner loop, observer, admittance, ADP learner with
its interval events) is simulated with RK4 at 1 ms by the numeric backend
and by the compiled one (after an untimed run that traces it and builds
its segments); the script prints both wall times, the ratio, the largest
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
    args = ap.parse_args(argv)
    built = fig2_diagram(None, 1.0).build()
    t0 = time.perf_counter()
    num = simulate(built, args.t_final, dt=1e-3, log_every=10)
    t_num = time.perf_counter() - t0
    rows = [("numeric", t_num, num)]
    for jit in (False, True) if args.jit else (False,):
        t0 = time.perf_counter()
        simulate(built, args.t_final, dt=1e-3, log_every=10, backend="compiled", jit=jit)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = simulate(built, args.t_final, dt=1e-3, log_every=10, backend="compiled", jit=jit)
        rows.append((f"compiled{' + JIT' if jit else ''} (first run {first:.1f} s)",
                     time.perf_counter() - t0, res))
    print(f"Fig. 2 learning run, Q = 1, {args.t_final:g} s at RK4 1 ms, "
          f"{len(num.events.get('learner', []))} learner events")
    for name, wall, res in rows:
        diff = max(float(np.max(np.abs(res[k] - num[k]))) for k in num)
        print(f"  {name:32s} {wall:7.2f} s   numeric / this {t_num / wall:5.1f}   "
              f"max difference {diff:.1e}   backend {res.meta['backend']}")
    print("  learned K (joint 1):", np.round(num["learner.K"][-1][0], 6))
    return 0


if __name__ == "__main__":
    sys.exit(main())
