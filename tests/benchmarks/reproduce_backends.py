"""The whole paper reproduction (``admittance reproduce``'s studies) on each backend.

Run ``python tests/benchmarks/reproduce_backends.py [--skip-numeric]``.  The
default scenario's five simulations (for Q = 1 and Q = 5 the learning run
and the run at K*, 12 s each; the 20 s tracking run), same events, RK4 at
1 ms, are run with the numeric backend, the compiled one in CasADi's
virtual machine and the compiled one in C (``jit=True``).  For each
simulation the script prints the integration time (``meta["wall_time"]``)
and, separately, the time spent tracing and compiling or loading the C
library (``meta["compile_time"]``; run the script twice to see a cache
hit), then the ratios of the totals and the largest difference between
the backends' learned gains and tracking errors.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings

import numpy as np

from admittance.analysis.cli import _with_backend
from admittance.analysis.reproduce import default_scenario, reproduce


def runs(rep):
    for st in rep.learning:
        yield st.result
        yield st.reference
    yield rep.tracking.result


def main(argv=None):
    warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-numeric", action="store_true",
                    help="only the compiled backends (no ratios)")
    args = ap.parse_args(argv)
    base = default_scenario()
    configs = [] if args.skip_numeric else [("numeric", base)]
    configs += [("compiled (VM)", _with_backend(base, "compiled", False)),
                ("compiled + JIT", _with_backend(base, "compiled", True))]
    totals, reps = {}, {}
    for name, scenario in configs:
        t0 = time.perf_counter()
        rep = reproduce(scenario, progress=None)
        wall = time.perf_counter() - t0
        reps[name] = rep
        sim = sum(r.meta["wall_time"] for r in runs(rep))
        compile_ = sum(r.meta.get("compile_time", 0.0) for r in runs(rep))
        totals[name] = (sim, compile_, wall)
        print(f"{name}:")
        for r in runs(rep):
            cached = r.meta.get("library_cached")
            note = "" if cached is None else (" (library from the cache)" if cached
                                              else " (library compiled)")
            print(f"  {r.meta['diagram']:14s} {r.t[-1]:5.1f} s simulated: integration "
                  f"{r.meta['wall_time']:6.2f} s, tracing/compiling "
                  f"{r.meta.get('compile_time', 0.0):6.2f} s{note}")
        print(f"  total: integration {sim:.2f} s, tracing/compiling {compile_:.2f} s, "
              f"reproduce() wall {wall:.2f} s")
    if "numeric" in totals:
        ref = totals["numeric"]
        print("ratios numeric / backend (integration only; with tracing/compiling):")
        for name, (sim, compile_, _) in totals.items():
            if name != "numeric":
                print(f"  {name:16s} {ref[0] / sim:6.1f}x   {ref[0] / (sim + compile_):6.1f}x")
        num = reps["numeric"]
        for name, rep in reps.items():
            dK = max(float(np.max(np.abs(a.K - b.K))) for a, b in zip(rep.learning,
                                                                        num.learning))
            de = float(np.max(np.abs(np.subtract(rep.tracking.max_error_late,
                                                 num.tracking.max_error_late))))
            print(f"  {name:16s} max |K - K_numeric| {dK:.1e}, tracking error "
                  f"difference {de:.1e} rad")
    return 0


if __name__ == "__main__":
    sys.exit(main())
