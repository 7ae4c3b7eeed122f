"""The paper's Section IV, reproduced on a scenario: the three studies, results and report.

:func:`reproduce` runs, on a :class:`~admittance.analysis.scenario.Scenario`,

1. **admittance adaptation** (Figs. 6-13), once per ``cost.Q``: the Fig. 2
   diagram (:func:`admittance.diagrams.fig2.fig2_diagram`) with the ADP
   learner online, and beside it the same diagram with the admittance fixed
   at the LQR optimum ``K*`` (the paper's "LQR" curves);
2. **trajectory tracking** (Figs. 14-20): the RBF inner loop alone from
   ``robot.q0``, weights from zero, tracking the desired trajectory;
3. **torque observer** (Figs. 21-22): the observer's estimate against the
   true interaction torque, over the first ``durations.observer`` seconds
   of the first learning run (the observer is part of Fig. 2; it runs there).

and :func:`write_report` writes ``results.json``, one PNG per figure and a
self-contained ``report.html`` into a folder, all at once
(:class:`~admittance.analysis.report.ReportFolder`): a run that fails leaves
no half-written report.  The command is ``admittance reproduce``.

State order: ``K`` has shape ``(n, 2 n)`` and acts on ``xi = [q~; q~_d]``
(eq. 33, shifted to the rest position); ``P`` is ``(2 n, 2 n)`` in the same
order.  The learner learns joint by joint (the environment is decoupled);
``P`` is assembled from the per-joint ``2 x 2`` blocks, so its cross-joint
entries are zero, as are those of the LQR ``P*``.

Examples
--------
>>> from admittance.analysis.reproduce import quick_scenario
>>> s = quick_scenario()
>>> s.get("learning.intervals"), s.get("durations.tracking")
(20, 2.0)
"""

from __future__ import annotations

import platform
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from admittance.blocks import DesiredTrajectory, Robot
from admittance.diagrams import Diagram, SimulationResult, simulate
from admittance.diagrams.fig2 import fig2_diagram, inner_loop_controller, scenario_model

from .adp import policy_iteration
from .lqr import LQRSolution, environment_lqr, policy_cost
from .scenario import Scenario, default_scenario, parse_scenario

__all__ = ["LearningStudy", "Reproduction", "ReproductionError", "TrackingStudy",
           "quick_scenario", "reproduce", "run_learning", "run_tracking", "tracking_diagram"]

Progress = Callable[[str], None] | None


class ReproductionError(RuntimeError):
    """A study of the reproduction failed; ``step`` says which."""

    def __init__(self, step: str, cause: BaseException):
        self.step = step
        text = str(cause)
        text = text if len(text) <= 400 else text[:400] + " ..."  # state dumps are long
        super().__init__(f"{step} failed: {type(cause).__name__}: {text}")


def quick_scenario(scenario: Scenario | None = None) -> Scenario:
    """A shortened copy of a scenario, for tests and a first look (``--quick``).

    20 learning intervals of 0.05 s from 0.5 s, 0.2 s after learning, 2 s of
    tracking, the observer over the first 1 s.  The learned gain is as
    exact as in the full run (observer-matched data); the tracking study is
    too short for the networks to settle.
    """
    data = (scenario or default_scenario()).as_dict()
    data["learning"].update(intervals=20, interval=0.05, start=0.5)
    data["durations"].update(tracking=2.0, observer=1.0, after_learning=0.2)
    source = getattr(scenario, "source", "<default>")
    return parse_scenario(data, source=f"{source} (quick)")


@contextmanager
def _step(progress: Progress, label: str, wall: dict[str, float]) -> Iterator[None]:
    """Announce a step, print a heartbeat every 15 s while it runs, time it, and
    wrap its failure in :class:`ReproductionError` naming it."""
    start = time.perf_counter()
    done = threading.Event()
    if progress is not None:
        progress(f"{label} ...")

        def beat() -> None:
            while not done.wait(15.0):
                progress(f"    ... still running ({time.perf_counter() - start:.0f} s)")

        threading.Thread(target=beat, daemon=True).start()
    try:
        yield
    except ReproductionError:
        raise
    except Exception as exc:
        raise ReproductionError(label, exc) from exc
    finally:
        done.set()
    wall[label] = time.perf_counter() - start
    if progress is not None:
        progress(f"    done in {wall[label]:.1f} s")


def _simulate(scenario: Scenario, diagram: Diagram, t_final: float) -> SimulationResult:
    sv = scenario["solver"]
    return simulate(diagram, t_final, solver=sv["method"], dt=sv["dt"],
                    log_every=sv["log_every"], log_dt=sv["dt"] * sv["log_every"]
                    if sv["method"] == "adaptive" else None)


# -- the learning study -------------------------------------------------------------------


@dataclass
class LearningStudy:
    """One admittance-adaptation study (Figs. 6-9 for one ``Q``).

    Attributes
    ----------
    Q, R : float
    lqr : LQRSolution
        python-control's optimum for the scenario's environment (``n`` joints).
    K, P : numpy.ndarray
        The gain the learner switched to, ``(n, 2 n)``, and its value matrix.
    iterations : list of dict
        Per step ``k`` of Algorithm 1: ``P`` (``P_k``), ``K`` (``K_{k+1}``,
        improved from ``P_k``), ``K_error`` and ``P_error`` (Frobenius
        distances to ``K*``, ``P*``), ``K_error_joint``, ``P_error_joint``.
    result, reference : SimulationResult
        The learning run and the run with the admittance fixed at ``K*``.
    xi0 : numpy.ndarray
        ``xi(0) = [q~(0); q~_d(0)]`` (the arm starts on the desired trajectory).
    rank, reason : list
        Per joint: rank of the data and why the iteration stopped.
    """

    Q: float
    R: float
    lqr: LQRSolution
    K: np.ndarray
    P: np.ndarray
    iterations: list[dict[str, Any]]
    result: SimulationResult = field(repr=False)
    reference: SimulationResult = field(repr=False)
    xi0: np.ndarray = field(repr=False)
    rank: list[int] = field(default_factory=list)
    reason: list[str] = field(default_factory=list)

    @property
    def K_error(self) -> float:
        """``||K - K*||`` (Frobenius)."""
        return float(np.linalg.norm(self.K - self.lqr.K))

    @property
    def P_error(self) -> float:
        """``||P - P*||`` (Frobenius)."""
        return float(np.linalg.norm(self.P - self.lqr.P))

    def cost(self, K: np.ndarray) -> float:
        """Infinite-horizon cost ``xi0^T P_K xi0`` of ``u = -K xi`` on the environment."""
        s = self.lqr
        return policy_cost(s.A, s.B, s.Q, s.R, K, self.xi0)


def _lqr(scenario: Scenario, Q: float) -> LQRSolution:
    n, env = scenario.n_joints, scenario["environment"]
    return environment_lqr(env["damping"], env["stiffness"],
                           -scenario.get("desired.decay") * np.eye(n), Q,
                           scenario.get("cost.R"), n=n)


def _assemble(blocks: list[np.ndarray], groups: list, n: int, rows: int) -> np.ndarray:
    """Per-joint blocks (indices into ``xi`` and ``u``) into one ``(rows, 2 n)`` matrix."""
    out = np.zeros((rows, 2 * n))
    for M, (xi_idx, u_idx) in zip(blocks, groups):
        out[np.ix_(u_idx if rows == n else xi_idx, xi_idx)] = M
    return out


def run_learning(scenario: Scenario, Q: float, *, reference: bool = True) -> LearningStudy:
    """Run the Fig. 2 diagram with the learner for one ``Q`` (and the ``K*`` reference).

    The run lasts ``learning.start + learning.interval * learning.intervals +
    durations.after_learning``; the learner switches the admittance at the
    last interval boundary.  The policy iteration is re-run on the
    learner's stored data to record every step.
    """
    lr = scenario["learning"]
    t_final = lr["start"] + lr["interval"] * lr["intervals"] + \
        scenario.get("durations.after_learning")
    d = fig2_diagram(scenario, Q, name=f"fig2_Q{Q:g}")
    res = _simulate(scenario, d, t_final)
    learner = d["learner"]
    xd = res.states["learner:discrete"][-1]
    state = learner.unpack(xd)
    if not state["learned"]:
        raise RuntimeError(f"the learner did not learn by t = {res.t[-1]:g} s")
    sol = _lqr(scenario, Q)
    n = scenario.n_joints
    groups = learner.groups
    runs = []
    for g, data in enumerate(learner.data(xd)):
        Qbar, Rg, K0g = learner.group_weights(g)
        runs.append(policy_iteration(*data, Qbar, Rg, K0g))
    iterations = []
    for k in range(max(r.n_iter for r in runs)):
        steps = [r.iterations[min(k, r.n_iter - 1)] for r in runs]
        K = _assemble([s.K for s in steps], groups, n, n)
        P = _assemble([s.P for s in steps], groups, n, 2 * n)
        iterations.append({
            "k": k, "K": K, "P": P,
            "K_error": float(np.linalg.norm(K - sol.K)),
            "P_error": float(np.linalg.norm(P - sol.P)),
            "K_error_joint": [float(np.linalg.norm(K[np.ix_(u, x)] - sol.K[np.ix_(u, x)]))
                              for x, u in groups],
            "P_error_joint": [float(np.linalg.norm(P[np.ix_(x, x)] - sol.P[np.ix_(x, x)]))
                              for x, _ in groups]})
    P = _assemble([r.P for r in runs], groups, n, 2 * n)
    ref = None
    if reference:
        ref = _simulate(scenario, fig2_diagram(scenario, Q, learn=False, K=sol.K,
                                               name=f"fig2_lqr_Q{Q:g}"), t_final)
    amplitude = np.asarray(scenario.get("desired.amplitude"))
    return LearningStudy(float(Q), scenario.get("cost.R"), sol, state["K"], P, iterations,
                         res, ref, np.concatenate([amplitude, amplitude]),
                         [r.rank for r in runs], [r.reason for r in runs])


def running_cost(result: SimulationResult, Q: float, R: float) -> np.ndarray:
    """``int_0^t (q~ - q~_d)^T Q (q~ - q~_d) + u^T R u``, ``u = -tau_ext``, along a run.

    The realized cost of eq. (9) with the true interaction torque (trapezoidal
    rule on the logged samples); summed over the joints.
    """
    e = result["robot.q"] - result["desired.q_d"]
    u = result["environment.tau_ext"]
    rate = Q * np.sum(e * e, axis=1) + R * np.sum(u * u, axis=1)
    out = np.zeros_like(rate)
    out[1:] = np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(result.t))
    return out


# -- the tracking study -------------------------------------------------------------------


def tracking_diagram(scenario: Scenario) -> Diagram:
    """Section IV-B: ``desired -> controller (RBF) -> robot`` from ``robot.q0``, no contact.

    Blocks ``desired``, ``controller``, ``robot`` (the names
    :func:`admittance.analysis.tracking.approximation_errors` reads); the
    controller is always the RBF one (this study is about its networks).
    """
    model = scenario_model(scenario)
    n = model.n
    d = Diagram("tracking")
    des = scenario["desired"]
    d.add(DesiredTrajectory.exosystem(scenario.get("environment.rest"), des["amplitude"],
                                      des["decay"], name="desired"),
          inner_loop_controller(scenario, model, "rbf"),
          Robot(model, q0=scenario.get("robot.q0"), name="robot"))
    for src, dst in (("desired.q_d", "controller.q_r"), ("desired.qd_d", "controller.qd_r"),
                     ("desired.qdd_d", "controller.qdd_r"), ("robot.q", "controller.q"),
                     ("robot.qd", "controller.qd"), ("controller.tau", "robot.tau")):
        d.connect(src, dst)
    d.fix_input("robot.tau_ext", np.zeros(n))
    return d


@dataclass
class TrackingStudy:
    """The tracking run and its numbers (errors in rad)."""

    result: SimulationResult = field(repr=False)
    window: float
    max_error_late: np.ndarray
    approximation: Any = field(repr=False)


def run_tracking(scenario: Scenario) -> TrackingStudy:
    """Run :func:`tracking_diagram` for ``durations.tracking`` seconds."""
    from .tracking import approximation_errors

    T = scenario.get("durations.tracking")
    res = _simulate(scenario, tracking_diagram(scenario), T)
    window = min(5.0, T / 2)
    late = res.t >= T - window - 1e-12
    err = np.abs(res["robot.q"][late] - res["desired.q_d"][late]).max(axis=0)
    approx = approximation_errors(res, model=scenario_model(scenario),
                                  Lambda=scenario.get("inner_loop.Lambda"))
    return TrackingStudy(res, window, err, approx)


# -- everything ---------------------------------------------------------------------------


@dataclass
class Reproduction:
    """What :func:`reproduce` computed (``results`` is what ``results.json`` holds)."""

    scenario: Scenario
    learning: list[LearningStudy]
    tracking: TrackingStudy
    results: dict[str, Any]
    wall: dict[str, float]


def _observer_numbers(scenario: Scenario, res: SimulationResult) -> dict[str, Any]:
    window = min(scenario.get("durations.observer"), float(res.t[-1]))
    mask = res.t <= window + 1e-12
    err = res["observer.tau_hat"][mask] - res["environment.tau_ext"][mask]
    late = mask & (res.t >= min(0.1, window / 2))
    err_late = res["observer.tau_hat"][late] - res["environment.tau_ext"][late]
    return {"window": window, "rms_error": np.sqrt(np.mean(err**2, axis=0)),
            "rms_error_after_0.1s": np.sqrt(np.mean(err_late**2, axis=0)),
            "max_error": np.abs(err).max(axis=0),
            "bandwidth": scenario.get("observer.bandwidth")}


def _learning_json(st: LearningStudy) -> dict[str, Any]:
    def mat(M: np.ndarray) -> list:
        return np.asarray(M).tolist()

    return {"Q": st.Q, "R": st.R,
            "lqr": {"K": mat(st.lqr.K), "P": mat(st.lqr.P),
                    "eigenvalues": [[z.real, z.imag] for z in st.lqr.eigenvalues]},
            "adp": {"K": mat(st.K), "P": mat(st.P), "K_error": st.K_error,
                    "P_error": st.P_error, "rank": st.rank, "reason": st.reason,
                    "iterations": [{k: (mat(v) if isinstance(v, np.ndarray) else v)
                                    for k, v in it.items()} for it in st.iterations]},
            "cost": {"lqr": st.cost(st.lqr.K), "adp": st.cost(st.K), "xi0": st.xi0,
                     "realized_adp_run": float(running_cost(
                         st.result, st.Q, st.R)[-1]),
                     "realized_lqr_run": None if st.reference is None else float(
                         running_cost(st.reference, st.Q, st.R)[-1])},
            "run": {"t_final": float(st.result.t[-1]),
                    "switch_time": float(st.result.t[np.argmax(
                        st.result["learner.learned"] > 0.5)])}}


def reproduce(scenario: Scenario | None = None, *, progress: Progress = print) -> Reproduction:
    """Run the three studies of Section IV on a scenario (default: the paper's).

    Parameters
    ----------
    scenario
        A validated scenario; :func:`quick_scenario` shortens one.
    progress
        Called with one line of text per step (and a heartbeat every 15 s);
        ``None`` for silence.

    Returns
    -------
    Reproduction

    Raises
    ------
    ReproductionError
        A study failed; its ``step`` names it and the cause is chained.
    """
    from admittance.blocks import __version__

    s = scenario or default_scenario()
    wall: dict[str, float] = {}
    start = time.perf_counter()
    qs = s.q_list()
    steps = len(qs) + 1
    learning = []
    for i, Q in enumerate(qs):
        with _step(progress, f"[{i + 1}/{steps}] admittance adaptation, Q = {Q:g}, "
                   f"R = {s.get('cost.R'):g} (learning run and K* reference run)", wall):
            learning.append(run_learning(s, Q))
    with _step(progress, f"[{steps}/{steps}] trajectory tracking from q(0) = "
               f"{s.get('robot.q0')}, {s.get('durations.tracking'):g} s", wall):
        tracking = run_tracking(s)
    total = time.perf_counter() - start
    results = {
        "learning": [_learning_json(st) for st in learning],
        "tracking": {"max_error_last_5s": tracking.max_error_late,
                     "window": tracking.window,
                     "approximation_rms": {k: float(np.sqrt(np.mean(getattr(
                         tracking.approximation, k) ** 2))) for k in ("M", "C", "G", "torque")},
                     "weight_norms_final": tracking.result["controller.weight_norms"][-1]},
        "observer": _observer_numbers(s, learning[0].result),
        "meta": {"version": __version__, "scenario": s.as_dict(), "scenario_source": s.source,
                 "solver": dict(s["solver"]), "wall_time": total, "wall_time_steps": wall,
                 "python": platform.python_version(), "machine": platform.machine()},
    }
    return Reproduction(s, learning, tracking, results, wall)


# -- the report ---------------------------------------------------------------------------

#: What the paper prints in Section IV-A (one joint, ``xi = [q~, q~_d]`` as printed).
PAPER = {
    1.0: {"K_star": [-0.4142, 0.0702], "K_adp": [-0.4173, 0.00904], "K_error": 0.01,
          "P_star": [[0.0041, -0.0007], [-0.0007, 0.0025]],
          "P_adp": [[0.0033, 0.0027], [0.0027, 0.0077]]},
    5.0: {"K_star": [-1.4495, 0.2033], "K_adp": [-1.5374, 0.2063], "K_error": 0.08,
          "P_star": [[0.0145, -0.0020], [-0.0020, 0.0043]],
          "P_adp": [[0.0106, 0.0068], [0.0068, 0.0107]], "cost_lqr": 0.561, "cost_adp": 0.602,
          "torque_7s": -0.35},
}


def _figures(rep: Reproduction) -> list[tuple[str, str, bytes]]:
    """``(file name, caption, png)`` of every reproduced figure, numbered like the paper's."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from .report import figure_png

    s = rep.scenario
    n = s.n_joints
    out: list[tuple[str, str, bytes]] = []

    def joints(title: str, ylabel: str, rows: int = 1) -> tuple[Any, Any]:
        fig, axes = plt.subplots(rows, n, figsize=(5 * n, 3.2 * rows), squeeze=False)
        fig.suptitle(title)
        for ax in axes.flat:
            ax.grid(True, alpha=0.3)
        for ax in axes[-1]:
            ax.set_xlabel("time [s]")
        for ax in axes[:, 0]:
            ax.set_ylabel(ylabel)
        return fig, axes

    def add(number: int | None, stem: str, caption: str, fig: Any) -> None:
        label = f"Fig. {number}" if number is not None else "Extra figure"
        name = f"fig{number:02d}_{stem}.png" if number is not None else f"{stem}.png"
        out.append((name, f"{label}. {caption}", figure_png(fig)))

    for i, st in enumerate(rep.learning):
        first = 6 + 4 * i if i < 2 else None

        def num(k: int, first: int | None = first) -> int | None:
            return None if first is None else first + k

        tag = f"Q = {st.Q:g} and R = {st.R:g}"
        stem = "" if first is not None else f"learning_Q{st.Q:g}_"
        r, ref = st.result, st.reference
        t_switch = r.t[np.argmax(r["learner.learned"] > 0.5)]
        fig, axes = joints(f"Desired trajectory q_d and reference trajectory q_r, {tag}",
                           "joint angle [rad]")
        for j, ax in enumerate(axes[0]):
            ax.plot(r.t, r["desired.q_d"][:, j], "k--", label="q_d")
            ax.plot(r.t, r["admittance.q_r"][:, j], label="q_r (proposed: ADP)")
            ax.plot(ref.t, ref["admittance.q_r"][:, j], label="q_r (LQR K*)")
            ax.axvline(t_switch, color="grey", lw=0.8, ls=":", label="switch to learned K")
            ax.set_title(f"joint {j + 1}")
            ax.legend(fontsize="small")
        add(num(0), stem + "trajectories", f"Desired and reference trajectories, {tag}.", fig)
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
        fig.suptitle(f"Convergence of P_k and K_k to their optimal values, {tag}")
        ks = [it["k"] for it in st.iterations]
        for j in range(n):
            axes[0].semilogy(ks, [it["P_error_joint"][j] for it in st.iterations], "o-",
                             label=f"joint {j + 1}")
            axes[1].semilogy(ks, [it["K_error_joint"][j] for it in st.iterations], "o-",
                             label=f"joint {j + 1}")
        for ax, what in zip(axes, ("||P_k - P*||", "||K_(k+1) - K*||")):
            ax.set_xlabel("iteration k")
            ax.set_ylabel(what)
            ax.grid(True, alpha=0.3, which="both")
            ax.legend(fontsize="small")
        add(num(1), stem + "convergence", f"Convergence of P_k and K_k, {tag} (per joint; "
            "K_(k+1) is the gain improved from P_k).", fig)
        fig, axes = joints(f"Interaction torque, {tag}", "tau_ext [N m]")
        for j, ax in enumerate(axes[0]):
            ax.plot(r.t, r["environment.tau_ext"][:, j], label="proposed (ADP)")
            ax.plot(ref.t, ref["environment.tau_ext"][:, j], label="LQR K*")
            ax.axvline(t_switch, color="grey", lw=0.8, ls=":")
            ax.set_title(f"joint {j + 1}")
            ax.legend(fontsize="small")
        add(num(2), stem + "interaction_torque", f"Interaction torque, {tag}.", fig)
        fig, ax = plt.subplots(figsize=(6, 3.4))
        ax.plot(r.t, running_cost(r, st.Q, st.R), label="proposed (ADP, with exploration)")
        ax.plot(ref.t, running_cost(ref, st.Q, st.R), label="LQR K*")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("accumulated cost")
        ax.set_title(f"Value of the cost function (eq. 9), {tag}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
        add(num(3), stem + "cost", f"Value of the cost function, {tag}.", fig)

    tr = rep.tracking.result
    t = tr.t
    fig, axes = joints("Tracking performance of each joint", "joint angle [rad]")
    for j, ax in enumerate(axes[0]):
        ax.plot(t, tr["robot.q"][:, j], label="q")
        ax.plot(t, tr["desired.q_d"][:, j], "--", label="q_r = q_d")
        ax.set_title(f"joint {j + 1}")
        ax.legend(fontsize="small")
    add(14, "tracking", "Tracking performance of each joint.", fig)
    fig, axes = joints("Tracking error of each joint", "q - q_r [rad]")
    for j, ax in enumerate(axes[0]):
        ax.plot(t, tr["robot.q"][:, j] - tr["desired.q_d"][:, j])
        ax.set_title(f"joint {j + 1}")
    add(15, "tracking_error", "Tracking error of each joint.", fig)
    model = scenario_model(s)
    q, qd = tr["robot.q"], tr["robot.qd"]
    true = {"M": np.array([model.M(a) for a in q]),
            "C": np.array([model.C(a, b) for a, b in zip(q, qd)])}
    for number, key, what in ((16, "M", "M(q)"), (17, "C", "C(q, qd)")):
        fig, axes = plt.subplots(n, n, figsize=(5 * n, 2.8 * n), squeeze=False)
        fig.suptitle(f"Function approximation of the {what} matrix by the RBF network")
        for a in range(n):
            for b in range(n):
                ax = axes[a, b]
                ax.plot(t, true[key][:, a, b], "k", label=f"{key}{a + 1}{b + 1}")
                ax.plot(t, tr[f"controller.{key}_hat"][:, a, b], "--",
                        label=f"W^T Z ({key}_hat{a + 1}{b + 1})")
                ax.grid(True, alpha=0.3)
                ax.legend(fontsize="x-small")
        add(number, f"{key}_approximation", f"Function approximation of {what} by the RBF "
            "network (entries).", fig)
    fig, axes = joints("Function approximation of G(q) by the RBF network", "G [N m]")
    for j, ax in enumerate(axes[0]):
        ax.plot(t, rep.tracking.approximation.G_true[:, j], "k", label=f"G{j + 1}")
        ax.plot(t, tr["controller.G_hat"][:, j], "--", label=f"W^T Z (G_hat{j + 1})")
        ax.legend(fontsize="small")
    add(18, "G_approximation", "Function approximation of G(q) by the RBF network.", fig)
    fig, ax = plt.subplots(figsize=(6, 3.4))
    for k, label in enumerate(("||W_M||", "||W_C||", "||W_G||")):
        ax.plot(t, tr["controller.weight_norms"][:, k], label=label)
    ax.set_xlabel("time [s]")
    ax.set_title("Norm of the weights of the networks")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    add(19, "weight_norms", "Norms of the networks' weights (Frobenius, all joints).", fig)
    fig, axes = joints("Control inputs", "tau [N m]")
    for j, ax in enumerate(axes[0]):
        ax.plot(t, tr["controller.tau"][:, j])
        ax.set_title(f"tau_{j + 1}")
    add(20, "torques", "Control inputs tau_1 and tau_2.", fig)

    ob = rep.learning[0].result
    window = rep.results["observer"]["window"]
    m = ob.t <= window + 1e-12
    fig, axes = joints("Estimated and actual interaction torque", "torque [N m]", rows=2)
    for j in range(n):
        axes[0, j].plot(ob.t[m], ob["environment.tau_ext"][m, j], "k", label="actual tau_ext")
        axes[0, j].plot(ob.t[m], ob["observer.tau_hat"][m, j], "--", label="estimate tau_hat")
        axes[0, j].set_title(f"joint {j + 1}")
        axes[0, j].legend(fontsize="small")
        axes[1, j].plot(ob.t[m], ob["observer.tau_hat"][m, j] - ob["environment.tau_ext"][m, j])
        axes[1, j].set_ylabel("estimation error [N m]")
    add(21, "observer_torque", "Estimated (momentum observer) and actual interaction torque, "
        "and the estimation error (first learning run).", fig)
    fig, axes = joints("Estimated and actual generalized momentum", "p [kg m^2/s]")
    for j, ax in enumerate(axes[0]):
        ax.plot(ob.t[m], ob["robot.p"][m, j], "k", label="actual p = M(q) qd")
        ax.plot(ob.t[m], ob["observer.p_hat"][m, j], "--", label="estimate p_hat")
        ax.legend(fontsize="small")
    add(22, "observer_momentum", "Estimated and actual generalized momentum.", fig)
    return out


def _fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, str):
        return v
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        return f"{float(a):.4g}"
    return np.array2string(a, formatter={"float_kind": lambda x: f"{x:.4g}"}, separator=", ")


def _paper_k2_note(paper: dict) -> str:
    """What the paper's own learned K2 says about its reported error, for one Q."""
    if not paper:
        return ""
    d2 = abs(paper["K_adp"][1] - paper["K_star"][1])
    verdict = "more than" if d2 > paper["K_error"] else "consistent with"
    return (f"the paper's learned K2 ({paper['K_adp'][1]:g}) is {d2:.3g} from its own K*2 "
            f"({paper['K_star'][1]:g}), {verdict} its reported ||K - K*|| of "
            f"{paper['K_error']:g}; ")


def comparison_rows(st: LearningStudy) -> list[list[str]]:
    """The paper's printed numbers beside ours (joint 1, the paper's scalar problem).

    Columns: quantity, paper, ours, ours in the paper's apparent scaling of the
    second state (``10 q~_d``: ``K2 / 10``, ``P12 / 10``, ``P22 / 100``; notes
    section 4), and what explains the difference.
    """
    n = st.K.shape[0]
    idx = [0, n]
    paper = PAPER.get(st.Q, {})
    S = np.diag([1.0, 0.1])
    Ks, Ps = st.lqr.K[0, idx], st.lqr.P[np.ix_(idx, idx)]
    Ka, Pa = st.K[0, idx], st.P[np.ix_(idx, idx)]
    scale = "the paper's second state appears to be 10 q~_d: with S = diag(1, 0.1), " \
        "P_paper = S P S and K2_paper = K2 / 10 (notes section 4). Shown, not tuned to."
    exact = "ours is exact to the integration: the learner's data are filtered through " \
        "the observer's own transfer function, so they satisfy the environment equation " \
        "with tau_hat (notes sections 5 and 8); the paper's error comes from its data."
    rows = [
        ["K*1 (LQR)", _fmt(paper.get("K_star", [None])[0]), _fmt(Ks[0]), _fmt(Ks[0]),
         "match"],
        ["K*2 (LQR)", _fmt(paper.get("K_star", [None, None])[1]), _fmt(Ks[1]),
         _fmt(Ks[1] / 10), scale],
        ["P* (LQR)", _fmt(paper.get("P_star")), _fmt(Ps), _fmt(S @ Ps @ S),
         "P11 matches; P12, P22 only after the scaling: " + scale],
        ["K learned (ADP), K1", _fmt(paper.get("K_adp", [None])[0]), _fmt(Ka[0]),
         _fmt(Ka[0]), exact],
        ["K learned (ADP), K2", _fmt(paper.get("K_adp", [None, None])[1]), _fmt(Ka[1]),
         _fmt(Ka[1] / 10), _paper_k2_note(paper) + exact],
        ["P learned (ADP)", _fmt(paper.get("P_adp")), _fmt(Pa), _fmt(S @ Pa @ S),
         "the paper's P_k has P12 > 0 where P* has P12 < 0; ours equals P* to the "
         "integration error"],
        ["||K - K*||", _fmt(paper.get("K_error")), f"{np.linalg.norm(Ka - Ks):.2e}",
         "—", "about 1e-2 (Q = 1) and 8e-2 (Q = 5) in the paper after 12 iterations; "
         "Kleinman's iteration on consistent data converges in a few (notes section 5). "
         + exact],
    ]
    if "cost_lqr" in paper:
        rows.append(["cost, LQR / ADP", f"{paper['cost_lqr']} / {paper['cost_adp']}",
                     f"{st.cost(st.lqr.K):.4g} / {st.cost(st.K):.4g}", "—",
                     "ours: xi(0)^T P_K xi(0) on the scenario's environment from "
                     "xi(0) = [a; a] (all joints); the paper states neither the initial "
                     "state nor the horizon of its cost, so the numbers are not comparable."])
    if "torque_7s" in paper:
        r = st.result
        k = int(np.argmin(np.abs(r.t - 7.0)))
        ours = r["environment.tau_ext"][k, 0] if r.t[-1] >= 7.0 else None
        t_switch = float(r.t[np.argmax(r["learner.learned"] > 0.5)])
        rows.append(["interaction torque at 7 s [N m]", _fmt(paper["torque_7s"]),
                     _fmt(ours), "—",
                     "q~_d = 0.2 e^-t is 1.8e-4 rad at 7 s, so the optimal policy's "
                     "steady torque there is of the order of K2 q~_d ~ 1e-4 N m; ours at "
                     f"7 s is still the transient of the switch to the learned gain at "
                     f"{t_switch:g} s (through the admittance filter). The paper's -0.35 N m "
                     "is not explained by the environment and trajectory it states, and "
                     "its timeline (when it switched) is not given."])
    return rows


def _png_tag(caption: str, png: bytes) -> str:
    import base64
    import html

    data = base64.b64encode(png).decode()
    return (f"<figure><img alt='{html.escape(caption)}' src='data:image/png;base64,{data}'>"
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def report_html(rep: Reproduction, figures: list[tuple[str, str, bytes]], diagram_png: bytes,
                are: list[Any], stability: list[Any]) -> str:
    """The self-contained page (see :func:`write_report`)."""
    import html

    from .report import html_report, html_table

    s, res = rep.scenario, rep.results
    esc = html.escape
    intro = (f"<p>Scenario <code>{esc(s.source)}</code>; solver {esc(s.get('solver.method'))} "
             f"at dt = {s.get('solver.dt'):g} s; wall time {res['meta']['wall_time']:.1f} s "
             f"(admittance {res['meta']['version']}).  Inner loop of the learning runs: "
             f"{esc(s.get('inner_loop.controller'))}; observer w_o = "
             f"{s.get('observer.bandwidth'):g} rad/s; admittance filter "
             f"{s.get('admittance.bandwidth'):g} rad/s.</p>")
    summary = [[f"Q = {L['Q']:g}", f"{L['adp']['K_error']:.2e}", f"{L['adp']['P_error']:.2e}",
                len(L["adp"]["iterations"]), f"{L['cost']['lqr']:.5g}",
                f"{L['cost']['adp']:.5g}", f"{L['run']['switch_time']:g} s"]
               for L in res["learning"]]
    sections = [
        ("The run", intro + html_table(
            ["study", "||K - K*||", "||P - P*||", "iterations", "cost K*", "cost K learned",
             "switch"], summary) + html_table(
            ["tracking: max |q - q_d| over the last "
             f"{res['tracking']['window']:g} s [rad]", "observer: RMS error of tau_hat over "
             f"the first {res['observer']['window']:g} s [N m]", "after 0.1 s [N m]"],
            [[_fmt(res["tracking"]["max_error_last_5s"]), _fmt(res["observer"]["rms_error"]),
              _fmt(res["observer"]["rms_error_after_0.1s"])]])),
        ("Fig. 2: the diagram that ran", "<p>Every block and wire of the learning runs, drawn "
         "from the diagram itself (<code>admittance.diagrams.fig2.fig2_diagram</code>).</p>"
         + _png_tag("Fig. 2. Control diagram (as built and simulated).", diagram_png)),
    ]
    for st in rep.learning:
        sections.append((f"The paper's numbers beside ours, Q = {st.Q:g}, R = {st.R:g}",
                         "<p>Joint 1 (the paper's scalar problem; joint 2 has the same "
                         "environment and the same K*).</p>" + html_table(
                             ["quantity", "paper (printed)", "ours", "ours, paper's scaling",
                              "why they differ"], comparison_rows(st))))
    notes = ("<div class='note'><p>Choices where the paper is silent: the sign conventions "
             "and the corrected exosystem of the design notes (sections 1-2); the arm starts "
             "on the desired trajectory at rest, the observer from zero; the learner learns "
             "joint by joint with observer-matched filtering; the admittance realizes the "
             "policy through a critically damped filter.  The realized costs of the runs "
             "include the exploration noise and the initial policy K0 before the switch.</p>"
             "</div>")
    sections.append(("Notes", notes))
    for st, cmp, stab in zip(rep.learning, are, stability):
        sections.append((f"ARE comparison, Q = {st.Q:g} (gain learned in the closed loop)",
                         f"<pre>{esc(cmp.table())}</pre>"))
        sections.append((f"Stability report, Q = {st.Q:g}",
                         "<pre>" + esc("\n".join(stab.lines())) + "</pre>"))
    sections.append(("Figures", "".join(_png_tag(c, p) for _, c, p in figures)))
    return html_report("Yang et al. 2018, Section IV: reproduction", sections,
                       subtitle="Neural networks enhanced adaptive admittance control of "
                       "optimized robot-environment interaction")


def write_report(rep: Reproduction, out: Any, *, progress: Progress = print) -> Any:
    """Write ``results.json``, the figures and ``report.html`` into ``out``, all at once.

    The ARE comparison and the stability report of each learned gain are
    computed here and added to ``results.json`` (``learning[i].are_comparison``,
    ``learning[i].stability``).  On any failure nothing is left at ``out``
    (an older report there stays as it was).
    """
    import tempfile
    from pathlib import Path

    from admittance.diagrams import draw_diagram

    from .analyze import scenario_are, scenario_stability
    from .report import ReportFolder

    wall: dict[str, float] = {}
    with _step(progress, f"writing the report into {out}", wall), ReportFolder(out) as folder:
        s = rep.scenario
        bounds = rep.results["tracking"]["weight_norms_final"]
        are = [scenario_are(s, st.Q, st.K, st.P) for st in rep.learning]
        stab = [scenario_stability(s, st.K, weight_bounds=bounds) for st in rep.learning]
        for entry, c, b in zip(rep.results["learning"], are, stab):
            entry["are_comparison"] = c.as_dict()
            entry["stability"] = b.as_dict()
        figures = _figures(rep)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "fig02_diagram.png"
            draw_diagram(fig2_diagram(s, rep.learning[0].Q), path)
            diagram_png = path.read_bytes()
        folder.write_bytes("fig02_diagram.png", diagram_png)
        for name, _, png in figures:
            folder.write_bytes(name, png)
        rep.results["figures"] = ["fig02_diagram.png"] + [name for name, _, _ in figures]
        folder.write_json("results.json", rep.results)
        folder.write_text("report.html", report_html(rep, figures, diagram_png, are, stab))
    return Path(out)
