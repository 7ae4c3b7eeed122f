"""simulate_batch against a loop of compiled simulate calls, same process, compile excluded.

    python tests/benchmarks/batch_vs_loop.py [--runs 5]

A mass-spring-damper under a PD-like feedback (a small diagram: the case where
the per-call overhead matters) is run for B copies with different stiffness,
10 s at 1 ms, both ways; prints the median wall times and the ratio
batch / loop for each B.  Goals (engine issue): ratio <= 1.0 for every B,
<= 0.5 from B = 8 on.  Both are warmed up first (tracing and, with --jit,
compiling are excluded).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from admittance.blocks import Gain, Integrator, Sum
from admittance.diagrams import Diagram, simulate, simulate_batch


def oscillator() -> Diagram:
    d = Diagram("msd")
    x, v = Integrator(initial=1.0, name="x"), Integrator(name="v")
    k, c, s = Gain(-4.0, name="k"), Gain(-0.4, name="c"), Sum("++", name="s")
    d.add(x, v, k, c, s)
    d.connect("v.y", "x.u")
    d.connect("x.y", "k.u")
    d.connect("v.y", "c.u")
    d.connect("k.y", "s.u0")
    d.connect("c.y", "s.u1")
    d.connect("s.y", "v.u")
    return d


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--t-final", type=float, default=10.0)
    ap.add_argument("--jit", action="store_true")
    args = ap.parse_args()
    built = oscillator().build()
    print(f"B copies, {args.t_final:g} s at 1 ms, median of {args.runs} (jit={args.jit})")
    print(f"{'B':>4} {'loop [s]':>10} {'batch [s]':>10} {'batch/loop':>10}")
    worst_small, worst_large = 0.0, 0.0
    for B in (1, 3, 8, 30, 100):
        params = [{"k.k": -4.0 - 0.1 * b} for b in range(B)]
        simulate_batch(built, args.t_final, params=params, jit=args.jit)  # warm up
        for p in params[:1]:
            simulate(built, args.t_final, params=p, backend="compiled", jit=args.jit)
        loops, batches = [], []
        for _ in range(args.runs):
            t0 = time.perf_counter()
            ref = [simulate(built, args.t_final, params=p, backend="compiled", jit=args.jit)
                   for p in params]
            loops.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            out = simulate_batch(built, args.t_final, params=params, jit=args.jit)
            batches.append(time.perf_counter() - t0)
        err = max(float(np.max(np.abs(a["x.y"] - b["x.y"]))) for a, b in zip(ref, out))
        lo, ba = statistics.median(loops), statistics.median(batches)
        ratio = ba / lo
        worst_small = max(worst_small, ratio)
        if B >= 8:
            worst_large = max(worst_large, ratio)
        print(f"{B:>4} {lo:>10.4f} {ba:>10.4f} {ratio:>10.3f}   (max |difference| {err:.1e})")
    print(f"worst ratio: {worst_small:.3f} (goal <= 1.0); from 8 copies: {worst_large:.3f} "
          "(goal <= 0.5)")


if __name__ == "__main__":
    main()
