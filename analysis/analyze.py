"""The analysis reports of a scenario: ARE comparison and stability report (``admittance analyze``).

:func:`analyze` runs, for every ``cost.Q`` of a scenario, Algorithm 1 on
the environment alone (:func:`~admittance.analysis.adp_studies.learn_environment`,
no robot: fast) with the scenario's learning settings, compares the learned
``(K, P)`` with python-control's LQR optimum
(:func:`~admittance.analysis.are_comparison.compare_with_lqr`) and builds the
stability report of Fig. 2's loops under the learned policy
(:func:`~admittance.analysis.stability.stability_report`), and prints the
verdict of :func:`~admittance.analysis.preflight.preflight` on the Fig. 2
runs of ``admittance reproduce`` (steps, log size, the admittance loop under
``K0`` and ``K*``).  The same two
reports, for the gains learned in the full closed loop, are in the report
of ``admittance reproduce``.

Examples
--------
>>> from admittance.analysis.analyze import analyze
>>> from admittance.analysis.scenario import parse_scenario
>>> out = analyze(parse_scenario({"cost": {"Q": 1.0}}))
>>> bool(out.entries[0].comparison.K_error < 1e-6), bool(out.entries[0].stability.stable)
(True, True)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .are_comparison import AREComparison, compare_with_lqr
from .preflight import Preflight, preflight
from .scenario import Scenario, default_scenario
from .stability import StabilityReport, stability_report

__all__ = ["Analysis", "AnalysisEntry", "analyze", "joint_blocks", "scenario_are",
           "scenario_stability"]


def joint_blocks(blocks: Sequence[np.ndarray], groups: Sequence[tuple[Any, Any]], n: int,
                 rows: int) -> np.ndarray:
    """Per-joint blocks into one matrix on ``xi = [q~; q~_d]``.

    ``groups`` are the learner's ``(xi indices, u indices)`` per problem
    (:attr:`ADPLearner.groups <admittance.blocks.ADPLearner.groups>`); a
    ``K`` block goes to rows ``u``, columns ``xi`` of an ``(n, 2 n)`` matrix
    (``rows = n``), a ``P`` block to rows and columns ``xi`` of a
    ``(2 n, 2 n)`` one (``rows = 2 n``).  Entries between joints stay zero.

    Examples
    --------
    >>> groups = [([0, 2], [0]), ([1, 3], [1])]
    >>> joint_blocks([np.array([[1.0, 2.0]]), np.array([[3.0, 4.0]])], groups, 2, 2)
    array([[1., 0., 2., 0.],
           [0., 3., 0., 4.]])
    """
    out = np.zeros((rows, 2 * n))
    for M, (xi_idx, u_idx) in zip(blocks, groups):
        out[np.ix_(u_idx if rows == n else xi_idx, xi_idx)] = M
    return out


def scenario_are(scenario: Scenario, Q: float, K: Any, P: Any) -> AREComparison:
    """:func:`compare_with_lqr` for the scenario's environment, priced from
    ``xi(0) = [a; a]`` (the arm starts on the desired trajectory, ``a`` = ``desired.amplitude``)."""
    env, n = scenario["environment"], scenario.n_joints
    a = np.asarray(scenario.get("desired.amplitude"), dtype=float)
    return compare_with_lqr(K, P, damping=np.broadcast_to(env["damping"], (n,)),
                            stiffness=np.broadcast_to(env["stiffness"], (n,)),
                            U=-scenario.get("desired.decay") * np.eye(n), Q=Q * np.eye(n),
                            R=scenario.get("cost.R") * np.eye(n), x0=np.concatenate([a, a]))


def scenario_stability(scenario: Scenario, K_learned: Any = None, *,
                       weight_bounds: Any = (1.0, 1.0, 1.0)) -> StabilityReport:
    """:func:`stability_report` with the scenario's environment, observer, inner-loop
    gains and robot; ``weight_bounds`` are the assumed ``||W*||`` of Theorem 1."""
    from admittance.diagrams.fig2 import scenario_K0, scenario_model

    env, il, n = scenario["environment"], scenario["inner_loop"], scenario.n_joints
    return stability_report(
        K_learned=K_learned, K0=scenario_K0(scenario),
        damping=np.broadcast_to(env["damping"], (n,)),
        stiffness=np.broadcast_to(env["stiffness"], (n,)), decay=scenario.get("desired.decay"),
        observer_bandwidth=scenario.get("observer.bandwidth"), K_inner=il["K"],
        sigma=(il["sigma_M"], il["sigma_C"], il["sigma_G"]), weight_bounds=weight_bounds,
        model=scenario_model(scenario), n_joints=n)


@dataclass
class AnalysisEntry:
    """One ``Q``: the gain learned on the environment alone and the two reports."""

    Q: float
    K: np.ndarray
    P: np.ndarray
    comparison: AREComparison
    stability: StabilityReport


@dataclass
class Analysis:
    """What :func:`analyze` found: one :class:`AnalysisEntry` per ``Q``."""

    scenario: Scenario
    entries: list[AnalysisEntry]
    preflight: Preflight | None = None

    def text(self) -> str:
        """The tables as text, one block per ``Q``, then the pre-flight verdict."""
        out = [f"scenario: {self.scenario.source}"]
        for e in self.entries:
            out += ["", f"== Q = {e.Q:g}, R = {self.scenario.get('cost.R'):g}: ADP on the "
                    "environment alone vs python-control LQR ==", e.comparison.table(), "",
                    "-- stability report --", *e.stability.lines()]
        if self.preflight is not None:
            out += ["", "== pre-flight of 'admittance reproduce' (the Fig. 2 runs) ==",
                    *self.preflight.lines()]
        return "\n".join(out)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready data (``admittance analyze --json``)."""
        return {"scenario": self.scenario.as_dict(), "scenario_source": self.scenario.source,
                "entries": [{"Q": e.Q, "are_comparison": e.comparison.as_dict(),
                             "stability": e.stability.as_dict()} for e in self.entries],
                "preflight": None if self.preflight is None else self.preflight.as_dict()}


def analyze(scenario: Scenario | None = None, *, dt: float = 5e-4) -> Analysis:
    """ARE comparison and stability report for every ``cost.Q`` of a scenario.

    The learning uses ``learning.K0``, ``interval``, ``intervals``,
    ``start`` and ``exploration`` on the environment alone (one RK4 run at
    ``dt``, joint by joint), so the comparison measures the learning
    algorithm on exact data; the stability report takes the learned gain.
    """
    from admittance.blocks import ExplorationNoise
    from admittance.diagrams.fig2 import scenario_K0

    from .adp_studies import learn_environment

    s = scenario or default_scenario()
    n, env, lr = s.n_joints, s["environment"], s["learning"]
    entries = []
    for Q in s.q_list():
        noise = ExplorationNoise(n, amplitude=lr["exploration"],
                                 phases=(np.pi * np.arange(n) / n)[:, None], name="phi")
        study = learn_environment(
            Q, s.get("cost.R"), damping=np.broadcast_to(env["damping"], (n,)),
            stiffness=np.broadcast_to(env["stiffness"], (n,)), decay=s.get("desired.decay"),
            amplitudes=(np.asarray(s.get("desired.amplitude")),), K0=scenario_K0(s),
            interval=lr["interval"], intervals=lr["intervals"], start=lr["start"], dt=dt,
            exploration=noise)
        groups = study.learner.groups
        P = joint_blocks([h.P for h in study.history], groups, n, 2 * n)
        entries.append(AnalysisEntry(Q, study.K, P, scenario_are(s, Q, study.K, P),
                                     scenario_stability(s, study.K)))
    return Analysis(s, entries, preflight(s))
