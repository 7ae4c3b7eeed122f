"""A sweep over environments: serial numeric runs against one compiled batch call.

Run ``python tests/benchmarks/sweep_environments.py [--copies B] [--t-final T]``.
The example diagram (Table I arm, PD + gravity, damping-stiffness
environment) is simulated for B environment stiffnesses, RK4 at 1 ms: once
copy by copy with the numeric backend (timed on a few copies and scaled),
once as a single :func:`~admittance.diagrams.simulate_batch` call with the
compiled backend, in CasADi's virtual machine and with ``jit=True``.  It
prints the times, the ratios, and the largest difference between the
answers.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings

import numpy as np

from admittance.analysis.examples import arm_in_contact
from admittance.diagrams import simulate, simulate_batch


def main(argv=None):
    warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--copies", type=int, default=256)
    ap.add_argument("--t-final", type=float, default=2.0)
    ap.add_argument("--serial-sample", type=int, default=4,
                    help="numeric copies actually run (the serial time is scaled from them)")
    args = ap.parse_args(argv)
    built = arm_in_contact().build()
    stiff = np.linspace(0.1, 10.0, args.copies)
    params = [{"environment.stiffness": float(k)} for k in stiff]

    t0 = time.perf_counter()
    runs = simulate_batch(built, args.t_final, params=params)
    batch = time.perf_counter() - t0
    simulate_batch(built, 0.01, params=params[:2], jit=True)  # compile (or load) the library
    t0 = time.perf_counter()
    jit_runs = simulate_batch(built, args.t_final, params=params, jit=True)
    batch_jit = time.perf_counter() - t0
    sample = np.linspace(0, args.copies - 1, args.serial_sample).astype(int)
    t0 = time.perf_counter()
    refs = [simulate(built, args.t_final, params=params[i]) for i in sample]
    serial = (time.perf_counter() - t0) / len(sample) * args.copies
    diff = max(float(np.max(np.abs(r[i]["robot.q"] - ref["robot.q"])))
               for i, ref in zip(sample, refs) for r in (runs, jit_runs))
    print(f"{args.copies} environments, {args.t_final:g} s each, RK4 1 ms")
    print(f"  serial numeric (scaled from {len(sample)} runs): {serial:8.2f} s")
    print(f"  one compiled batch call (incl. tracing):        {batch:8.2f} s "
          f"(tracing {runs[0].meta['compile_time']:.2f} s)")
    print(f"  one batch call, loops compiled to C:            {batch_jit:8.2f} s "
          f"(tracing, loading {jit_runs[0].meta['compile_time']:.2f} s)")
    print(f"  speed-up: {serial / batch:.1f}x (VM), {serial / batch_jit:.1f}x (C); largest "
          f"|q| difference: {diff:.1e} rad")
    return 0 if diff < 1e-9 else 1


if __name__ == "__main__":
    sys.exit(main())
