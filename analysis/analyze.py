"""The analysis reports of a scenario: ARE comparison and stability report (``admittance analyze``).

:func:`analyze` runs, for every ``cost.Q`` of a scenario, Algorithm 1 on
the environment alone (:func:`~admittance.analysis.adp_studies.learn_environment`,
no robot: fast) with the scenario's learning settings, compares the learned
``(K, P)`` with python-control's LQR optimum
(:func:`~admittance.analysis.are_comparison.compare_with_lqr`) and builds the
stability report of Fig. 2's loops under the learned policy
(:func:`~admittance.analysis.stability.stability_report`) with python-control's
stability margins of the admittance loop linearized from the blocks
(:func:`loop_margins`), and prints the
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

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np

from .are_comparison import AREComparison, compare_with_lqr
from .preflight import Preflight, preflight
from .scenario import Scenario, default_scenario
from .stability import StabilityReport, stability_report

__all__ = ["Analysis", "AnalysisEntry", "LoopMargins", "analyze", "joint_blocks",
           "loop_margins", "scenario_admittance_loop", "scenario_are", "scenario_stability"]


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


def scenario_admittance_loop(scenario: Scenario, K: Any) -> ct.StateSpace:
    """The scenario's admittance loop under the policy ``K``, linearized from the blocks.

    :func:`~admittance.analysis.adp_studies.admittance_loop` (opened at the
    admittance's ``tau_hat`` input, :func:`~admittance.diagrams.linearize`)
    with the scenario's robot, environment, rest position, observer
    bandwidth, admittance bandwidth (``"auto"`` resolved by
    :func:`~admittance.analysis.preflight.choose_bandwidth`) and inner-loop
    gains, the inner loop being computed torque with the true model (the
    ideal the RBF networks learn).
    """
    from admittance.diagrams.fig2 import scenario_model

    from .adp_studies import admittance_loop
    from .preflight import resolve_numerics

    s = resolve_numerics(scenario)
    env, il, n = s["environment"], s["inner_loop"], s.n_joints
    return admittance_loop(K, w_o=s.get("observer.bandwidth"), model=scenario_model(s),
                           damping=np.broadcast_to(env["damping"], (n,)),
                           stiffness=np.broadcast_to(env["stiffness"], (n,)),
                           q0=np.asarray(env["rest"], dtype=float),
                           bandwidth=float(s.get("admittance.bandwidth")),
                           controller=(il["K"], il["Lambda"]))


@dataclass
class LoopMargins:
    """python-control's :func:`control.stability_margins` of a linearized admittance loop.

    One joint at a time: joint ``j``'s loop ``tau_in[j] -> tau_hat[j]`` with
    the other joints' loops closed, for the positive feedback ``tau_in =
    tau_hat`` (so the margins are those of ``-L_j`` in python-control's
    negative-feedback convention; python-control's choice among several
    crossovers, gain crossovers below :data:`MIN_CROSSOVER` not counted).
    ``inf`` where there is no crossover.

    Attributes
    ----------
    policy : str
        Which gain (``"K0"``, ``"learned"``).
    gain_margin, phase_margin : list of float
        Per joint: the factor and the angle [deg].
    gain_crossover, phase_crossover : list of float
        Per joint: the frequencies [rad/s] where the phase margin (gain
        crossover) and the gain margin (phase crossover) are read.
    uniform_gain_margin : float
        All joints' loops scaled together
        (:func:`~admittance.analysis.adp_studies.gain_margin`).
    """

    policy: str
    gain_margin: list[float]
    phase_margin: list[float]
    gain_crossover: list[float]
    phase_crossover: list[float]
    uniform_gain_margin: float

    def lines(self) -> list[str]:
        """One line per joint."""
        out = []
        for j in range(len(self.gain_margin)):
            gm, pm = self.gain_margin[j], self.phase_margin[j]
            gm_text = (f"gain margin {gm:.4g} at {self.phase_crossover[j]:.4g} rad/s"
                       if np.isfinite(gm) else "gain margin inf (no phase crossover)")
            pm_text = (f"phase margin {pm:.4g} deg at {self.gain_crossover[j]:.4g} rad/s"
                       if np.isfinite(pm) else "phase margin inf (no gain crossover)")
            out.append(f"{self.policy}, joint {j + 1}: {gm_text}, {pm_text}")
        out.append(f"{self.policy}, all joints together: gain margin "
                   f"{_num(self.uniform_gain_margin)}")
        return out

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready (``None`` for an infinite margin)."""
        def clean(v: Any) -> Any:
            if isinstance(v, list):
                return [clean(x) for x in v]
            return float(v) if np.isfinite(v) else None
        return {"policy": self.policy, "gain_margin": clean(self.gain_margin),
                "phase_margin_deg": clean(self.phase_margin),
                "gain_crossover": clean(self.gain_crossover),
                "phase_crossover": clean(self.phase_crossover),
                "uniform_gain_margin": clean(self.uniform_gain_margin)}


#: Gain crossovers below this frequency [rad/s] are not counted: under a policy with
#: ``|K1| = G_E`` the loop's gain at DC is exactly 1, a crossover at ``w -> 0`` that
#: rounding places anywhere below it (or nowhere).
MIN_CROSSOVER = 1e-3


def _num(v: float) -> str:
    return f"{v:.4g}" if np.isfinite(v) else "inf"


def loop_margins(loop: ct.StateSpace, policy: str = "K") -> LoopMargins:
    """:class:`LoopMargins` of a linearized admittance loop (positive feedback
    ``tau_in = tau_hat``), one joint at a time.

    Examples
    --------
    >>> import control as ct
    >>> m = loop_margins(ct.ss(-ct.tf([4.0], [1.0, 2.0, 1.0])), "demo")  # -L = 4 / (s + 1)^2
    >>> round(m.phase_margin[0], 2), m.gain_margin[0], round(m.uniform_gain_margin, 6)
    (60.0, inf, inf)
    """
    from .adp_studies import gain_margin

    n = loop.ninputs
    gm, pm, wgc, wpc = [], [], [], []
    for j in range(n):
        others = np.diag([0.0 if i == j else 1.0 for i in range(n)])
        closed = ct.feedback(loop, others, sign=1) if n > 1 else loop
        siso = ct.ss(closed.A, closed.B[:, [j]], closed.C[[j], :], closed.D[j, j])
        # the polynomial method overflows harmlessly far above the loop's poles
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            GM, PM, _, w180, wc, _ = ct.stability_margins(-siso, returnall=True)
        GM, PM, w180, wc = (np.atleast_1d(np.asarray(v, dtype=float))
                            for v in (GM, PM, w180, wc))
        keep = wc > MIN_CROSSOVER
        PM, wc = PM[keep], wc[keep]
        finite = np.isfinite(GM) & (GM > 0)
        if finite.any():  # python-control's choice: the gain margin closest to 1
            k = int(np.argmin(np.where(finite, np.abs(np.log(np.where(finite, GM, 1.0))),
                                       np.inf)))
            gm.append(float(GM[k]))
            wpc.append(float(w180[k]))
        else:
            gm.append(float("inf"))
            wpc.append(float("inf"))
        if PM.size:
            k = int(np.argmin(np.abs(PM)))
            pm.append(float(PM[k]))
            wgc.append(float(wc[k]))
        else:
            pm.append(float("inf"))
            wgc.append(float("inf"))
    try:
        uniform = gain_margin(loop)
    except ValueError:  # unstable as it is
        uniform = 0.0
    return LoopMargins(policy, gm, pm, wgc, wpc, uniform)


@dataclass
class AnalysisEntry:
    """One ``Q``: the gain learned on the environment alone, the two reports and the
    margins of the linearized admittance loop under ``K0`` and the learned gain."""

    Q: float
    K: np.ndarray
    P: np.ndarray
    comparison: AREComparison
    stability: StabilityReport
    margins: list[LoopMargins] = field(default_factory=list)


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
            if e.margins:
                out += ["", "-- admittance loop, linearized from the blocks (python-control "
                        "stability_margins; computed-torque inner loop) --",
                        *[line for m in e.margins for line in m.lines()]]
        if self.preflight is not None:
            out += ["", "== pre-flight of 'admittance reproduce' (the Fig. 2 runs) ==",
                    *self.preflight.lines()]
        return "\n".join(out)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready data (``admittance analyze --json``)."""
        return {"scenario": self.scenario.as_dict(), "scenario_source": self.scenario.source,
                "entries": [{"Q": e.Q, "are_comparison": e.comparison.as_dict(),
                             "stability": e.stability.as_dict(),
                             "admittance_loop": [m.as_dict() for m in e.margins]}
                            for e in self.entries],
                "preflight": None if self.preflight is None else self.preflight.as_dict()}


def analyze(scenario: Scenario | None = None, *, dt: float = 5e-4) -> Analysis:
    """ARE comparison and stability report for every ``cost.Q`` of a scenario.

    The learning uses ``learning.K0``, ``interval``, ``intervals``,
    ``start`` and ``exploration`` on the environment alone (one RK4 run at
    ``dt``, joint by joint), so the comparison measures the learning
    algorithm on exact data; the stability report takes the learned gain, and
    the admittance loop linearized from the blocks
    (:func:`scenario_admittance_loop`) is given python-control's margins
    under ``K0`` and the learned gain (:func:`loop_margins`).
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
        margins = [loop_margins(scenario_admittance_loop(s, K), label)
                   for label, K in (("K0", scenario_K0(s)), ("learned", study.K))]
        entries.append(AnalysisEntry(Q, study.K, P, scenario_are(s, Q, study.K, P),
                                     scenario_stability(s, study.K), margins))
    return Analysis(s, entries, preflight(s))
