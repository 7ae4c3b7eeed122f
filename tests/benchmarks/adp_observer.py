"""How close the ADP outer loop gets to ``K*``, and what limits it: a script, not a test.

Run ``python tests/benchmarks/adp_observer.py [--quick]``.  It prints
``||K - K*||`` for

1. the environment alone (Section IV-A, 40 intervals of 0.05 s from
   ``xi(0) = [0, 0.2]``) at three RK4 steps, with the data starting at
   ``t = 0`` (the paper's) and at ``t = 0.2 s``: the limit is the
   integration of the fast start-up transient under ``K0`` (eigenvalue
   -200), fourth order in the step;
2. the Table I arm in contact, the torque estimated by the momentum observer
   at ``w_o`` = 200 and 2000 rad/s, learned from the raw estimate and with
   observer-matched filtering (the default): the raw error is the
   observer's lag, about ``0.9 / w_o`` per joint, whatever the step; the
   matched error is the integration's, and the start-up transient's when
   the data start before the observer has converged;
3. the excitation: the exploration amplitude divided by 10, which raises
   the condition number of the least-squares problem.

Each row says what limits it.  ``--quick`` runs shorter data sets (about
a minute instead of several).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from admittance.analysis.adp import policy_iteration
from admittance.analysis.adp_studies import learn_environment, learn_in_contact


def _condition(study, name: str) -> float:
    learner = study.diagram[name]
    xd = study.result.states[f"{name}:discrete"][-1]
    conds = []
    for g, data in enumerate(learner.data(xd)):
        Qbar, R, K0 = learner.group_weights(g)
        conds.append(policy_iteration(*data, Qbar, R, K0).condition)
    return max(conds)


def environment_rows() -> None:
    print("1. Environment alone, Q = 1 and 5, 40 x 0.05 s, paper K0 and exploration")
    print(f"   {'Q':>3} {'start':>6} {'dt':>8} {'||K - K*||':>11}  limit")
    for Q in (1.0, 5.0):
        for start in (0.0, 0.2):
            errors = []
            for dt in (1e-3, 5e-4, 2.5e-4):
                e = learn_environment(Q, dt=dt, start=start).error
                errors.append(e)
                ratio = "" if len(errors) == 1 else f"(x{errors[-2] / e:.1f} per halving)"
                print(f"   {Q:3g} {start:6.2f} {dt:8.1e} {e:11.2e}  RK4 step {ratio}")
    print("   The paper reports about 1e-2 (Q = 1) and 8e-2 (Q = 5).")


def contact_rows(quick: bool) -> None:
    intervals, interval = (50, 0.1) if quick else (100, 0.1)
    print(f"\n2. Table I arm in contact, observer at w_o, {intervals} x {interval} s from "
          "t = 0.5 s (except where noted)")
    print(f"   {'w_o':>6} {'dt':>8} {'start':>6} {'raw joint 1, 2':>22} {'raw x w_o':>11} "
          f"{'matched joint 1, 2':>22}  limit")
    cases = [(200.0, 1e-3, 0.5), (200.0, 5e-4, 0.5), (200.0, 1e-3, 0.05), (2000.0, 5e-4, 0.5)]
    if quick:
        cases = [cases[0], cases[2], cases[3]]
    for w_o, dt, start in cases:
        t0 = time.perf_counter()
        s = learn_in_contact(w_o, dt=dt, interval=interval, intervals=intervals, start=start)
        wall = time.perf_counter() - t0
        # what is left of the observer's start-up error (tau_hat(0) = 0) at the first
        # boundary: its poles have real part -w_o / sqrt(2)
        left = np.exp(-w_o * start / np.sqrt(2.0))
        if left > 1e-10:
            limit = f"matched: start-up transient ({left:.0e} of it left at the start)"
        else:
            limit = "matched: RK4 step; raw: observer lag"
        print(f"   {w_o:6g} {dt:8.1e} {start:6.2f} {s.errors_raw[0]:10.2e} "
              f"{s.errors_raw[1]:10.2e} {np.max(s.errors_raw) * w_o:11.2f} "
              f"{s.errors[0]:10.2e} {s.errors[1]:10.2e}  {limit} ({wall:.0f} s)")
    print("   Raw: ||K - K*|| x w_o is about constant (docs/paper.rst: 0.9), whatever the step:"
          " the lag of tau_hat behind tau_ext.  Matched: the lag cancels; what remains is the"
          " integration (about 16x per halved step until round-off) or, with data that start"
          " too early, the observer's start-up transient, which the filter cannot match"
          " (the filter and the observer start from different errors).")


def excitation_rows(quick: bool) -> None:
    intervals = 50 if quick else 100
    print(f"\n3. Excitation: exploration amplitude scaled, w_o = 200, {intervals} x 0.1 s")
    print(f"   {'scale':>6} {'matched max':>12} {'raw max':>10} {'condition':>10}")
    for scale in (1.0, 0.1):
        amplitudes = scale * 0.04 / np.arange(1.0, 9.0)
        s = learn_in_contact(200.0, intervals=intervals, params={"phi.amplitudes": amplitudes})
        cond = _condition(s, "learner")
        print(f"   {scale:6g} {np.max(s.errors):12.2e} {np.max(s.errors_raw):10.2e} "
              f"{cond:10.1e}")
    print("   Less exploration raises the condition number of Theta_k tenfold but also "
          "shrinks the fast motion whose RK4 error dominates the matched data, so the matched "
          "error does not grow here; the raw error stays the lag's.")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter data sets")
    args = parser.parse_args()
    t0 = time.perf_counter()
    environment_rows()
    contact_rows(args.quick)
    excitation_rows(args.quick)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
