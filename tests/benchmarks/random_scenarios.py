"""Random scenarios off the paper: does the study run and learn K* on its default settings?

Draws ``--points`` scenarios from the box of the off-the-paper issue (damping
0.005-0.5 log-uniform, stiffness 0-10, rest within +-0.4 rad, amplitude
0.05-0.3 rad of either sign, decay 0.3-3.2, ``Q`` and ``R`` 0.1-10
log-uniform), alternating the Table I arm and a 3-link arm, and runs on each
the shortened study (:func:`admittance.analysis.reproduce.quick_scenario`:
learning run with the ``K*`` reference, and tracking) with every numerical
setting left at its default.  Prints one line per point and the pass fraction
(ran, and ``||K - K*||_F < 1e-6`` against python-control), the worst error and
the wall time.  Each line also gives the automatic admittance bandwidth and the
smallest RK4 factor of the RBF adaptation over the runs' transients
(:func:`admittance.analysis.preflight.adaptation_factor`; "auto" keeps it >= 1.25).

    python tests/benchmarks/random_scenarios.py --points 50 --seed 1
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np

from admittance.analysis.preflight import adaptation_factor, resolve_numerics
from admittance.analysis.reproduce import quick_scenario, run_learning, run_tracking
from admittance.analysis.scenario import ScenarioError, parse_scenario

THREE_LINK = {"masses": [2.0, 1.5, 1.0], "lengths": [0.3, 0.25, 0.2],
              "inertias": [0.03, 0.02, 0.01]}


def random_point(rng: np.random.Generator, n: int) -> dict:
    """One scenario (a dict for :func:`parse_scenario`) from the box, ``n`` = 2 or 3 joints."""
    d = {"environment": {"damping": float(np.exp(rng.uniform(np.log(0.005), np.log(0.5)))),
                         "stiffness": float(rng.uniform(0.0, 10.0)),
                         "rest": rng.uniform(-0.4, 0.4, n).tolist()},
         "desired": {"amplitude": (rng.uniform(0.05, 0.3, n) * rng.choice([-1, 1], n)).tolist(),
                     "decay": float(rng.uniform(0.3, 3.2))},
         "cost": {"Q": float(np.exp(rng.uniform(np.log(0.1), np.log(10.0)))),
                  "R": float(np.exp(rng.uniform(np.log(0.1), np.log(10.0))))}}
    if n == 3:
        d["robot"] = dict(THREE_LINK, q0=rng.uniform(-1.0, 1.0, 3).tolist())
    else:
        d["robot"] = {"q0": rng.uniform(-2.6, 2.6, 2).tolist()}
    return d


def run_point(data: dict) -> dict:
    """The quick study on one scenario: what ran, the gain error, the wall time."""
    out: dict = {"joints": len(data["environment"]["rest"])}
    start = time.perf_counter()
    try:
        s = resolve_numerics(quick_scenario(parse_scenario(data)))
        out["bandwidth"] = s.get("admittance.bandwidth")
        out["factor"] = adaptation_factor(s, out["bandwidth"])[0]
        study = run_learning(s, s.q_list()[0])
        out["K_error"] = study.K_error
        out["residual"] = max(study.residual)
        out["tracking"] = float(max(run_tracking(s).max_error_late))
    except ScenarioError as exc:
        out["refused"] = str(exc)
    except Exception as exc:  # the benchmark reports every failure
        out["failed"] = f"{type(exc).__name__}: {str(exc)[:160]}"
    out["wall"] = time.perf_counter() - start
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=50)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", default=None, help="also write every point's record")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    rng = np.random.default_rng(args.seed)
    records, start = [], time.perf_counter()
    for i in range(args.points):
        data = random_point(rng, 2 if i % 2 == 0 else 3)
        rec = run_point(data)
        rec["scenario"] = data
        records.append(rec)
        status = (f"||K - K*|| = {rec['K_error']:.2e}" if "K_error" in rec
                  else rec.get("refused") or rec.get("failed"))
        print(f"[{i + 1}/{args.points}] {rec['joints']} joints, w = "
              f"{rec.get('bandwidth', float('nan')):.3g} rad/s (RK4 factor "
              f"{rec.get('factor', float('nan')):.3g}): {status} ({rec['wall']:.1f} s)",
              flush=True)
    ok = [r for r in records if r.get("K_error", np.inf) < 1e-6]
    errors = [r["K_error"] for r in records if "K_error" in r]
    print(f"passed {len(ok)}/{len(records)} ({len(ok) / len(records):.0%}); refused "
          f"{sum('refused' in r for r in records)}, failed {sum('failed' in r for r in records)};"
          f" worst ||K - K*|| among runs {max(errors) if errors else float('nan'):.3g}; wall "
          f"{time.perf_counter() - start:.0f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(records, f, indent=1)


if __name__ == "__main__":
    main()
