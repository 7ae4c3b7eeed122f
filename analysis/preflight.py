"""Before a study runs: will it hold, how long is it, does its log fit in memory?

:func:`preflight` estimates, from a scenario alone and in milliseconds,

* the **steps** of every simulation of :func:`admittance.analysis.reproduce.reproduce`
  (the learning and ``K*`` reference runs per ``cost.Q``, the tracking run)
  and the **log size** they keep in memory (measured on a few steps of the
  real diagrams, so every logged signal and state is counted);
* the **admittance loop** of Fig. 2 under the initial policy ``K0`` and
  under the optimum ``K*`` (python-control's LQR of the scenario's
  environment): per joint, the policy's admittance filter, the environment
  and the momentum observer, with the inner loop taken as ideal
  (``q = q_r``).  Its characteristic polynomial is::

      K1 (s + w)^2 (s^2 + L1 s - L2) + L2 w^2 (C_E s + G_E) = 0

  (``w`` the admittance bandwidth, ``L1``, ``L2`` the observer's gains,
  ``K1`` the policy's ``q~`` gain; notes in
  :class:`~admittance.blocks.PolicyAdmittance`).  A root in the right
  half-plane means the loop diverges whatever the integrator does.

:func:`check_runnable` raises :class:`~admittance.analysis.scenario.ScenarioError`
naming the scenario key to change when a run cannot finish (more than
:data:`MAX_STEPS` steps, a log over :data:`MAX_LOG_FRACTION` of this
machine's memory) or cannot hold (an unstable admittance loop, a fixed RK4
step outside the stability region of the loop's fastest mode).
``admittance reproduce`` calls it before any simulation and ``admittance
analyze`` prints the same verdict.

What it does not see: the RBF networks' adaptation, whose speed grows with
the square of the reference acceleration during transients (the start-up,
when the observer's estimate rises from zero to the contact torque, and the
switch to the learned gain).  A loop that passes here can still outrun a
fixed RK4 step there; the run then stops with the block and the time.

Examples
--------
>>> from admittance.analysis.preflight import preflight
>>> from admittance.analysis.scenario import default_scenario
>>> pf = preflight(default_scenario())
>>> pf.ok, pf.total_steps
(True, 68000)
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .scenario import Scenario, ScenarioError

__all__ = ["MAX_BANDWIDTH", "MAX_LOG_FRACTION", "MAX_STEPS", "RK4_IMAGINARY", "RK4_STABILITY",
           "LoopPoles", "Preflight", "acceleration_budget", "admittance_loop_poles",
           "check_runnable", "choose_bandwidth", "preflight", "resolve_numerics"]

#: Largest number of integration steps of one run.
MAX_STEPS = 10**8
#: Largest fraction of this machine's memory that the logs of one study may take.
MAX_LOG_FRACTION = 0.5
#: RK4 is stable for a real mode ``lambda`` while ``|lambda| dt < 2.785``; a margin of two.
RK4_STABILITY = 2.785 / 2


def admittance_loop_poles(K1: float, bandwidth: float, L1: float, L2: float, damping: float,
                          stiffness: float) -> np.ndarray:
    """Poles of one joint's admittance loop (module documentation), ideal inner loop.

    Examples
    --------
    The paper's environment under ``K0`` (``K1 = -1``), ``w = 10`` rad/s, the
    observer at 200 rad/s: stable, the slow pair near ``-8 +- 28j``.

    >>> p = admittance_loop_poles(-1.0, 10.0, 200 * 2**0.5, -200.0**2, 0.01, 1.0)
    >>> bool(p.real.max() < 0)
    True
    """
    w = float(bandwidth)
    filt = np.polymul([1.0, w], [1.0, w])
    poly = np.polyadd(K1 * np.polymul(filt, [1.0, L1, -L2]),
                      L2 * w * w * np.array([damping, stiffness]))
    return np.roots(poly)


@dataclass
class LoopPoles:
    """One policy's admittance loop on one joint."""

    policy: str  # "K0" or "K* (Q = ...)"
    joint: int
    K1: float
    poles: np.ndarray

    @property
    def max_real(self) -> float:
        return float(np.max(self.poles.real))

    @property
    def fastest(self) -> float:
        return float(np.max(np.abs(self.poles)))


@dataclass
class Preflight:
    """What :func:`preflight` estimated; :meth:`lines` as text, :attr:`problems` to act on.

    ``problems`` are ``(key, message)`` pairs: the scenario key to change and why.
    """

    steps: dict[str, int]
    log_bytes: int
    memory_bytes: int
    loops: list[LoopPoles]
    dt: float
    problems: list[tuple[str, str]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def total_steps(self) -> int:
        return int(sum(self.steps.values()))

    def lines(self) -> list[str]:
        out = [f"steps: {self.total_steps:,} in {len(self.steps)} runs at dt = {self.dt:g} s "
               f"(largest run {max(self.steps.values()):,}; limit {MAX_STEPS:,} per run)",
               f"logs in memory: {self.log_bytes / 2**20:,.1f} MiB of "
               f"{self.memory_bytes / 2**30:,.1f} GiB"]
        for lp in self.loops:
            out.append(f"admittance loop, {lp.policy}, joint {lp.joint + 1} (K1 = {lp.K1:.4g}):"
                       f" max Re = {lp.max_real:.4g} rad/s, fastest |pole| = "
                       f"{lp.fastest:.4g} rad/s ({lp.fastest * self.dt:.3g} per RK4 step)")
        out += [f"cannot run: [{key}] {msg}" for key, msg in self.problems]
        out.append("pre-flight verdict: " + ("runnable" if self.ok else "NOT runnable"))
        return out

    def as_dict(self) -> dict[str, Any]:
        return {"steps": self.steps, "total_steps": self.total_steps,
                "log_bytes": self.log_bytes, "memory_bytes": self.memory_bytes, "dt": self.dt,
                "loops": [{"policy": lp.policy, "joint": lp.joint, "K1": lp.K1,
                           "max_real": lp.max_real, "fastest": lp.fastest}
                          for lp in self.loops],
                "problems": [{"key": k, "message": m} for k, m in self.problems],
                "runnable": self.ok}


def _memory_bytes() -> int:
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return 8 * 2**30


def _bytes_per_sample(diagram: Any, dt: float) -> int:
    """Bytes one logged sample of ``diagram`` takes, measured on two steps of it (every
    signal and state the result keeps is counted)."""
    from admittance.diagrams import simulate

    res = simulate(diagram, 2 * dt, dt=dt, log_every=1)
    arrays = [res.t, *(res[k] for k in res), *res.states.values()]
    return int(sum(np.asarray(a).nbytes for a in arrays) / len(res.t))


def preflight(scenario: Scenario) -> Preflight:
    """Estimate steps, log size and loop stability of a scenario's study (module docs)."""
    from admittance.blocks.observer import bandwidth_gain
    from admittance.diagrams.fig2 import fig2_diagram, scenario_K0

    from .reproduce import _lqr, learning_time, tracking_diagram

    s = resolve_numerics(scenario)
    sv, n = s["solver"], s.n_joints
    dt = float(sv["dt"])
    problems: list[tuple[str, str]] = []
    steps: dict[str, int] = {}
    t_learn, t_track = learning_time(s), s.get("durations.tracking")
    for Q in s.q_list():
        steps[f"learning Q = {Q:g}"] = steps[f"K* reference Q = {Q:g}"] = \
            int(np.ceil(t_learn / dt))
    steps["tracking"] = int(np.ceil(t_track / dt))
    for run, count in steps.items():
        if count > MAX_STEPS:
            key = "durations.tracking" if run == "tracking" else "learning.intervals"
            problems.append((key if t_learn / dt <= MAX_STEPS or run == "tracking"
                             else "solver.dt",
                             f"the {run} run needs {count:,} RK4 steps of {dt:g} s (more than "
                             f"{MAX_STEPS:,}): shorten it or use a larger solver.dt"))
            break

    memory = _memory_bytes()
    log_bytes = 0
    if not problems:
        every = int(sv["log_every"]) if sv["method"] == "rk4" else 1
        per_learning = _bytes_per_sample(fig2_diagram(s, s.q_list()[0]), dt)
        per_track = _bytes_per_sample(tracking_diagram(s), dt)
        log_bytes = sum((per_track if run == "tracking" else per_learning) * (count // every + 1)
                        for run, count in steps.items())
        if log_bytes > MAX_LOG_FRACTION * memory:
            problems.append(("solver.log_every",
                             f"the runs would log {log_bytes / 2**30:.3g} GiB, more than "
                             f"{MAX_LOG_FRACTION:.0%} of this machine's "
                             f"{memory / 2**30:.3g} GiB: log less often (a larger "
                             "solver.log_every) or shorten the runs"))

    gain = bandwidth_gain(n, s.get("observer.bandwidth"))
    L1, L2 = float(gain.L1[0, 0]), float(gain.L2[0, 0])
    env = s["environment"]
    C = np.broadcast_to(np.asarray(env["damping"], dtype=float), (n,))
    G = np.broadcast_to(np.asarray(env["stiffness"], dtype=float), (n,))
    w = s.get("admittance.bandwidth")
    policies = [("K0", scenario_K0(s))] + [(f"K* (Q = {Q:g})", _lqr(s, Q).K)
                                            for Q in s.q_list()]
    loops = [LoopPoles(label, j, float(K[j, j]),
                       admittance_loop_poles(K[j, j], w, L1, L2, C[j], G[j]))
             for label, K in policies for j in range(n)]
    for lp in loops:
        if lp.max_real >= 0:
            key = "learning.K0" if lp.policy == "K0" else "admittance.bandwidth"
            problems.append((key, f"the admittance loop under {lp.policy} on joint "
                             f"{lp.joint + 1} is unstable (a pole at Re = {lp.max_real:.4g} "
                             f"rad/s with admittance.bandwidth = {w:g}): "
                             + _bandwidth_advice(lp, L1, L2, C[lp.joint], G[lp.joint], w)))
            break
    if sv["method"] == "rk4":
        fastest = max([lp.fastest for lp in loops] + [gain.decay_rate * 2**0.5])
        if fastest * dt > RK4_STABILITY:
            problems.append(("solver.dt", f"the loop's fastest mode, {fastest:.4g} rad/s, "
                             f"takes {fastest * dt:.3g} per RK4 step of {dt:g} s; RK4 needs "
                             f"below {RK4_STABILITY:.3g} (half its stability limit): use "
                             f"solver.dt <= {RK4_STABILITY / fastest:.3g}"))
    return Preflight(steps, int(log_bytes), memory, loops, dt, problems)


def _bandwidth_advice(lp: LoopPoles, L1: float, L2: float, C: float, G: float,
                      w: float) -> str:
    for trial in w * 0.5 ** np.arange(1, 12):
        if admittance_loop_poles(lp.K1, trial, L1, L2, C, G).real.max() < 0:
            return f"admittance.bandwidth = {trial:.3g} keeps it stable"
    return ("no admittance bandwidth down to "
            f"{w * 0.5 ** 11:.2g} rad/s keeps it stable: a faster observer "
            "(observer.bandwidth) or a policy with a larger |K1| (cost.Q, cost.R)")


#: The paper's (and the largest automatic) admittance bandwidth [rad/s].
MAX_BANDWIDTH = 10.0
#: RK4's stability limit on the imaginary axis, ``|lambda| dt < 2 sqrt(2)``.
RK4_IMAGINARY = 2.0 * 2**0.5


def acceleration_budget(scenario: Scenario) -> float:
    """The reference acceleration [rad/s^2] the RBF M-network's adaptation holds at ``solver.dt``.

    With ``W_M_dot = -gamma_M Z v_dot s^T`` and ``M s_dot = ... + W_M^T Z v_dot``,
    the weights and ``s`` form an oscillator of frequency
    ``|v_dot| sqrt(gamma_M |Z|^2 / m)``; RK4 holds it while that times ``dt``
    stays below ``2 sqrt(2)``.  Evaluated with the largest ``|Z(q)|^2`` over
    the network's centres and the smallest eigenvalue ``m`` of ``M(q)`` over
    their box.  (For the paper's arm at 1 ms: 57.6 rad/s^2; its start-up
    under ``K0`` needs 57 at 10 rad/s, and the ``K*`` reference of ``Q = 0.5``,
    which diverged at 10 rad/s, 109.)
    """
    import itertools

    from admittance.diagrams.fig2 import rbf_layers, scenario_model

    zq, _ = rbf_layers(scenario)
    model = scenario_model(scenario)
    centres = zq.centres
    z2 = max(float(np.sum(np.asarray(zq(c)) ** 2)) for c in centres)
    axes = [np.linspace(lo, hi, 5) for lo, hi in zip(centres.min(axis=0), centres.max(axis=0))]
    m_min = min(float(np.linalg.eigvalsh(model.M(np.array(q))).min())
                for q in itertools.product(*axes))
    gamma = scenario.get("inner_loop.gamma_M")
    dt = float(scenario.get("solver.dt"))
    if gamma <= 0:
        return float("inf")
    return RK4_IMAGINARY / dt * float(np.sqrt(m_min / (gamma * z2)))


def choose_bandwidth(scenario: Scenario) -> tuple[float, str]:
    """The admittance bandwidth of ``admittance.bandwidth = "auto"``, and why.

    The largest ``w <= 10`` rad/s such that

    1. the start-up step of every policy (``K0`` and each ``K*``) asks a reference
       acceleration ``w^2 Delta`` within :func:`acceleration_budget`, where
       ``Delta = max(|K1 + K2|, |G_E - K1 - K2|) |a| / |K1|`` per joint is the
       largest distance between the filter's start and the policy's static
       reference while the observer's estimate rises from zero to the contact
       torque ``G_E a`` (``a`` the desired amplitude);
    2. the admittance loop (:func:`admittance_loop_poles`) is stable under every policy
       (halving ``w`` until it is).
    """
    from admittance.blocks.observer import bandwidth_gain
    from admittance.diagrams.fig2 import scenario_K0

    from .reproduce import _lqr

    s, n = scenario, scenario.n_joints
    env = s["environment"]
    C = np.broadcast_to(np.asarray(env["damping"], dtype=float), (n,))
    G = np.broadcast_to(np.asarray(env["stiffness"], dtype=float), (n,))
    a = np.abs(np.asarray(s.get("desired.amplitude"), dtype=float))
    policies = [scenario_K0(s)] + [_lqr(s, Q).K for Q in s.q_list()]
    budget = acceleration_budget(s)
    w, why = MAX_BANDWIDTH, "the paper's 10 rad/s"
    for K in policies:
        for j in range(n):
            K1, K2 = K[j, j], K[j, n + j]
            delta = max(abs(K1 + K2), abs(G[j] - K1 - K2)) * a[j] / abs(K1)
            if delta > 0 and budget / delta < w * w:
                w = float(np.sqrt(budget / delta))
                why = (f"the start-up reference acceleration within {budget:.3g} rad/s^2 "
                       f"(joint {j + 1}, K1 = {K1:.4g})")
    gain = bandwidth_gain(n, s.get("observer.bandwidth"))
    L1, L2 = float(gain.L1[0, 0]), float(gain.L2[0, 0])
    for _ in range(40):
        if all(admittance_loop_poles(K[j, j], w, L1, L2, C[j], G[j]).real.max() < 0
               for K in policies for j in range(n)):
            break
        w, why = w / 2, "a stable admittance loop under K0 and K*"
    return w, why


def resolve_numerics(scenario: Scenario) -> Scenario:
    """The scenario with ``admittance.bandwidth = "auto"`` replaced by :func:`choose_bandwidth`'s
    value (unchanged when it is a number)."""
    from .scenario import parse_scenario

    if scenario.get("admittance.bandwidth") != "auto":
        return scenario
    w, _ = choose_bandwidth(scenario)
    data = scenario.as_dict()
    data["admittance"]["bandwidth"] = w
    return parse_scenario(data, source=scenario.source)


def check_runnable(scenario: Scenario) -> Preflight:
    """:func:`preflight`, raising :class:`ScenarioError` for its first problem."""
    pf = preflight(scenario)
    if pf.problems:
        key, message = pf.problems[0]
        raise ScenarioError(key, message)
    return pf
