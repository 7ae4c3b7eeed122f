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

* the **RBF inner loop's adaptation** through every start and switch of the
  runs (:func:`startup_transients`): the admittance loop's transient is
  computed exactly with an ideal inner loop, and the networks' fastest modes
  (:func:`adaptation_modes`), which grow with the reference acceleration,
  are checked against RK4's stability region at ``solver.dt``
  (:func:`rk4_factor`).  ``admittance.bandwidth = "auto"``
  (:func:`choose_bandwidth`) keeps them :data:`ADAPTATION_MARGIN` inside it.

:func:`check_runnable` raises :class:`~admittance.analysis.scenario.ScenarioError`
naming the scenario key to change when a run cannot finish (more than
:data:`MAX_STEPS` steps, a log over :data:`MAX_LOG_FRACTION` of this
machine's memory) or cannot hold (an unstable admittance loop, a fixed RK4
step outside the stability region of the loop's fastest mode or of the RBF
inner loop's own modes).  ``admittance reproduce`` calls it before any
simulation and ``admittance analyze`` prints the same verdict.

What it does not refuse: a number written for ``admittance.bandwidth`` whose
start-up adaptation leaves RK4's region (factor below 1) is reported, not
refused -- there the run may diverge (the Fig. 2 runs of the random-scenario
benchmark diverged at factors 0.71 to 0.96 and held at 0.78 and 0.93).  Nor
does it model the inner loop's tracking error: the admittance loop is
checked with ``q = q_r``.

Examples
--------
>>> from admittance.analysis.preflight import preflight
>>> from admittance.analysis.scenario import default_scenario
>>> pf = preflight(default_scenario())
>>> pf.ok, pf.total_steps
(True, 68000)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .scenario import Scenario, ScenarioError

__all__ = ["ADAPTATION_MARGIN", "MAX_BANDWIDTH", "MAX_LOG_FRACTION", "MAX_STEPS", "RK4_STABILITY",
           "TRANSIENT_WINDOW", "LoopPoles", "Preflight", "Transient", "adaptation_factor",
           "adaptation_modes", "admittance_loop_poles", "admittance_transient",
           "check_runnable", "choose_bandwidth", "preflight", "resolve_numerics", "rk4_factor",
           "startup_transients"]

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
    adaptation: list[Transient] = field(default_factory=list)
    inner_loop_factor: float = float("inf")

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
        if np.isfinite(self.inner_loop_factor):
            out.append(f"RBF inner loop without reference motion (K and the G network at the "
                       f"runs' poses): RK4 factor {self.inner_loop_factor:.3g} (needs >= 1)")
        for tr in self.adaptation:
            note = "" if tr.factor >= 1 else (
                " -- below 1: RK4 at solver.dt may not hold it (admittance.bandwidth = 'auto' "
                f"keeps >= {ADAPTATION_MARGIN:g})")
            out.append(f"RBF adaptation, {tr.label}: peak reference acceleration "
                       f"{tr.peak_acceleration:.3g} rad/s^2, RK4 factor {tr.factor:.3g}{note}")
        out += [f"cannot run: [{key}] {msg}" for key, msg in self.problems]
        out.append("pre-flight verdict: " + ("runnable" if self.ok else "NOT runnable"))
        return out

    def as_dict(self) -> dict[str, Any]:
        return {"steps": self.steps, "total_steps": self.total_steps,
                "log_bytes": self.log_bytes, "memory_bytes": self.memory_bytes, "dt": self.dt,
                "loops": [{"policy": lp.policy, "joint": lp.joint, "K1": lp.K1,
                           "max_real": lp.max_real, "fastest": lp.fastest}
                          for lp in self.loops],
                "inner_loop_factor": self.inner_loop_factor,
                "adaptation": [{"transient": tr.label, "peak_acceleration": tr.peak_acceleration,
                                "factor": tr.factor} for tr in self.adaptation],
                "problems": [{"key": k, "message": m} for k, m in self.problems],
                "runnable": self.ok}


def _memory_bytes() -> int:
    from admittance.diagrams.simulator import total_memory

    return total_memory() or 8 * 2**30  # not POSIX: assume a small machine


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

    from .reproduce import _lqr, learning_time, scenario_tracking_diagram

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
        per_track = _bytes_per_sample(scenario_tracking_diagram(s), dt)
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
    adaptation: list[Transient] = []
    floor = float("inf")
    if sv["method"] == "rk4":
        loop = _Loop(s)
        floor = loop.floor_factor()
        if floor < 1 and not any(key == "solver.dt" for key, _ in problems):
            problems.append(("solver.dt", f"the RBF inner loop's own modes (inner_loop.K = "
                             f"{s.get('inner_loop.K'):g} and the G network, at the poses of "
                             f"the runs) leave RK4's stability region at solver.dt = {dt:g} "
                             f"(factor {floor:.3g} < 1): use solver.dt <= {dt * floor:.3g} "
                             "or a smaller inner_loop.K or inner_loop.gamma_G"))
        if s.get("inner_loop.controller") == "rbf" and all(lp.max_real < 0 for lp in loops):
            adaptation = loop.transients(float(w))
    return Preflight(steps, int(log_bytes), memory, loops, dt, problems, adaptation, floor)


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
#: Safety factor of ``admittance.bandwidth = "auto"`` on the RBF adaptation's modes: RK4
#: must hold them even ``ADAPTATION_MARGIN`` times faster than predicted.  The prediction
#: takes the inner loop as ideal; measured along the RBF runs of the random-scenario
#: benchmark, the factor came out between 0.85 and 1.3 times the predicted one (0.85: a
#: ringing K* reference run, see the docs page "changing the scenario").  The paper's
#: start-ups sit at 1.31, so its 10 rad/s is kept.
ADAPTATION_MARGIN = 1.25
#: Length of the window after a start or a switch over which a transient is followed [s].
TRANSIENT_WINDOW = 2.0
#: Poses along a transient at which ``M(q)`` and the bases are evaluated.
_POSES = 16


def rk4_factor(z: Any) -> float:
    """The largest ``c`` (at most 16) with ``|R(c z)| <= 1`` for every ``z``, RK4's
    amplification ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24``; ``z = lambda dt``.

    Above 1 the step holds the modes (with that much to spare), below 1 it does not.

    Examples
    --------
    >>> round(rk4_factor([2.0j]), 4), round(rk4_factor([-1.0]), 4)   # 2 sqrt(2) / 2, 2.785
    (1.4142, 2.7853)
    """
    z = np.atleast_1d(np.asarray(z, dtype=complex)).reshape(-1)
    if z.size == 0:
        return 16.0

    def holds(c: np.ndarray) -> np.ndarray:
        w = c * z
        return np.abs(1 + w * (1 + w * (0.5 + w * (1 / 6 + w / 24)))) <= 1.0 + 1e-12

    lo, hi = np.zeros(z.size), np.full(z.size, 16.0)
    top = holds(hi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        ok = holds(mid)
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    return float(np.min(np.where(top, 16.0, lo)))


@dataclass
class Transient:
    """The admittance loop's response after a start or a switch, ideal inner loop (``q = q_r``).

    ``t`` from the start or switch; ``q``, ``qd_r``, ``qdd_r`` shape ``(len(t), n)``;
    ``extra`` bounds what the linear model leaves out (the exploration's share of
    ``||qdd_r||``, rad/s^2); ``factor`` is :func:`rk4_factor` of the RBF inner loop's
    adaptation modes over the transient (:func:`adaptation_modes`).
    """

    label: str
    t: np.ndarray = field(repr=False)
    q: np.ndarray = field(repr=False)
    qd_r: np.ndarray = field(repr=False)
    qdd_r: np.ndarray = field(repr=False)
    extra: float = 0.0
    factor: float = float("inf")

    @property
    def peak_acceleration(self) -> float:
        """``max_t ||qdd_r(t)||_2`` over the joints, plus :attr:`extra` [rad/s^2]."""
        return float(np.max(np.linalg.norm(self.qdd_r, axis=1))) + self.extra


def _propagate(A: np.ndarray, x0: np.ndarray, h: float, steps: int) -> np.ndarray:
    """``x(k h) = expm(A h)^k x0`` for ``k = 0 .. steps - 1``, in blocks (few numpy calls)."""
    from scipy.linalg import expm

    phi = expm(A * h)
    size = max(1, int(np.ceil(np.sqrt(steps))))
    block = [x0]
    for _ in range(size - 1):
        block.append(phi @ block[-1])
    jump = np.linalg.matrix_power(phi, size).T
    chunks = [np.array(block)]
    while len(chunks) * size < steps:
        chunks.append(chunks[-1] @ jump)
    return np.vstack(chunks)[:steps]


class _Loop:
    """What the transients of a scenario need, computed once (everything but ``w``)."""

    def __init__(self, scenario: Scenario):
        from admittance.blocks.observer import bandwidth_gain
        from admittance.diagrams.fig2 import rbf_layers, scenario_K0, scenario_model

        from .reproduce import _lqr

        s = self.scenario = scenario
        n = self.n = s.n_joints
        env = s["environment"]
        self.C = np.diag(np.broadcast_to(np.asarray(env["damping"], dtype=float), (n,)))
        self.G = np.diag(np.broadcast_to(np.asarray(env["stiffness"], dtype=float), (n,)))
        self.decay = float(s.get("desired.decay"))
        self.gain = bandwidth_gain(n, s.get("observer.bandwidth"))
        self.K0 = scenario_K0(s)
        self.K_star = [(Q, _lqr(s, Q).K) for Q in s.q_list()]
        self.amplitude = np.asarray(s.get("desired.amplitude"), dtype=float)
        self.rest = np.asarray(s.get("environment.rest"), dtype=float)
        self.dt = float(s.get("solver.dt"))
        lr = s["learning"]
        self.t_switch = lr["start"] + lr["interval"] * lr["intervals"]
        self.layers = rbf_layers(s)
        self.model = scenario_model(s)

    def matrix(self, K: np.ndarray, w: float) -> tuple[np.ndarray, ...]:
        """The admittance loop of Fig. 2 with an ideal inner loop, all joints at once.

        State ``x = [q~_d, delta, delta', e, tau_hat]`` (``5 n``): the desired
        offset (``q~_d' = -decay q~_d``), the admittance filter (``delta = q_r - q_d``,
        ``delta'' = w^2 (K1^-1 (tau_hat - (K1 + K2) q~_d) - delta) - 2 w delta'``), the
        observer's momentum error and estimate (``e' = -L1 e + tau_hat - tau_ext``,
        ``tau_hat' = L2 e + A_tau tau_hat``), ``tau_ext = C_E qd_r + G_E (q_r - rest)``.
        Returns ``A`` and the rows giving ``q_r - rest``, ``qd_r`` and ``qdd_r``.
        """
        n, dec, C, G = self.n, self.decay, self.C, self.G
        K1, K2 = K[:, :n], K[:, n:]
        K1i = np.linalg.inv(K1)
        eye, zero = np.eye(n), np.zeros((n, n))
        acc = np.hstack([-w * w * K1i @ (K1 + K2), -w * w * eye, -2 * w * eye, zero,
                         w * w * K1i])
        A = np.vstack([np.hstack([-dec * eye, zero, zero, zero, zero]),
                       np.hstack([zero, zero, eye, zero, zero]),
                       acc,
                       np.hstack([dec * C - G, -G, -C, -self.gain.L1, eye]),
                       np.hstack([zero, zero, zero, self.gain.L2, self.gain.A_tau])])
        out_q = np.hstack([eye, eye, zero, zero, zero])
        out_qd = np.hstack([-dec * eye, zero, eye, zero, zero])
        out_qdd = acc + np.hstack([dec * dec * eye, zero, zero, zero, zero])
        return A, out_q, out_qd, out_qdd

    def start(self) -> np.ndarray:
        """A Fig. 2 run's start: ``q~_d = a``, ``q_r = q_d``, ``tau_hat = 0``, ``p_hat = p``."""
        return np.concatenate([self.amplitude, np.zeros(4 * self.n)])

    def transient(self, K: np.ndarray, w: float, x0: np.ndarray, label: str) -> Transient:
        A, oq, oqd, oqdd = self.matrix(K, w)
        horizon = TRANSIENT_WINDOW
        fastest = float(np.max(np.abs(np.linalg.eigvals(A))))
        h = min(self.dt, 0.2 / fastest) if fastest > 0 else horizon
        steps = int(min(max(np.ceil(horizon / h), 2), 50_000))
        X = _propagate(A, x0, horizon / steps, steps + 1)
        return Transient(label, horizon / steps * np.arange(steps + 1), self.rest + X @ oq.T,
                         X @ oqd.T, X @ oqdd.T)

    def modes(self, tr: Transient) -> np.ndarray:
        """:func:`adaptation_modes` (times ``solver.dt``)."""
        il, n = self.scenario["inner_loop"], self.n
        zq, zqd = self.layers
        acc = np.linalg.norm(tr.qdd_r, axis=1)
        idx = np.unique(np.concatenate([np.linspace(0, len(tr.t) - 1, _POSES).astype(int),
                                        [int(np.argmax(acc))]]))
        z2 = np.sum(zq(tr.q[idx]) ** 2, axis=1)
        zc2 = z2 + np.sum(zqd(tr.qd_r[idx]) ** 2, axis=1)
        vd2 = tr.peak_acceleration ** 2
        v2 = float(np.max(np.sum(tr.qd_r ** 2, axis=1)))
        A = il["gamma_M"] * z2 * vd2 + il["gamma_C"] * zc2 * v2 + il["gamma_G"] * z2
        Kd = np.diag(np.broadcast_to(np.asarray(il["K"], dtype=float), (n,)))
        mats = []
        for i, a in zip(idx, A):
            Minv = np.linalg.inv(self.model.M(tr.q[i]))
            mats.append(np.block([[-Minv @ Kd, Minv], [-a * np.eye(n), np.zeros((n, n))]]))
        return np.linalg.eigvals(np.array(mats)).reshape(-1) * self.dt

    def floor_factor(self) -> float:
        """:func:`rk4_factor` of the inner loop's modes with no reference motion
        (``v = v_dot = 0``: ``K`` and the ``G`` network alone), at the learning runs'
        start pose and along the segment from ``robot.q0`` to ``q_d(0)`` (the tracking
        study's start): modes that are always there, whatever the bandwidth."""
        il, n = self.scenario["inner_loop"], self.n
        zq, _ = self.layers
        start = self.rest + self.amplitude
        q0 = np.asarray(self.scenario.get("robot.q0"), dtype=float)
        poses = np.vstack([start, q0 + np.linspace(0, 1, _POSES)[:, None] * (start - q0)])
        z2 = np.sum(zq(poses) ** 2, axis=1)
        Kd = np.diag(np.broadcast_to(np.asarray(il["K"], dtype=float), (n,)))
        mats = []
        for q, a in zip(poses, il["gamma_G"] * z2):
            Minv = np.linalg.inv(self.model.M(q))
            mats.append(np.block([[-Minv @ Kd, Minv], [-a * np.eye(n), np.zeros((n, n))]]))
        return rk4_factor(np.linalg.eigvals(np.array(mats)).reshape(-1) * self.dt)

    def exploration(self, w: float) -> tuple[float, float]:
        """What the exploration ``phi = sum_k (a/k) sin(k t)``, ``k = 1..8``, the same on
        every joint, adds to ``||qdd_r||`` under ``K0``: while it runs, at most
        ``sum_k (a/k) min(w^2, k^2)`` per joint through the filter; at the switch, when
        it stops, ``w^2`` times the deflection it left, at most ``sum_k a/k``; both
        times ``sqrt(n) ||K1_0^-1||``."""
        n = self.n
        a = float(self.scenario.get("learning.exploration"))
        k = np.arange(1, 9, dtype=float)
        gain = np.sqrt(n) * np.linalg.norm(np.linalg.inv(self.K0[:, :n]), 2)
        return (gain * float(np.sum(a / k * np.minimum(w * w, k * k))),
                gain * w * w * float(np.sum(a / k)))

    def transients(self, w: float) -> list[Transient]:
        from scipy.linalg import expm

        during, after = self.exploration(w)
        out = [self.transient(self.K0, w, self.start(), "K0 start-up")]
        out[0].extra = during
        x_switch = expm(self.matrix(self.K0, w)[0] * self.t_switch) @ self.start()
        for Q, K in self.K_star:
            out.append(self.transient(K, w, self.start(), f"K* (Q = {Q:g}) start-up"))
            sw = self.transient(K, w, x_switch, f"switch to K* (Q = {Q:g})")
            sw.extra = after
            out.append(sw)
        for tr in out:
            tr.factor = rk4_factor(self.modes(tr))
        return out

    def factor(self, w: float) -> tuple[float, Transient]:
        worst = min(self.transients(w), key=lambda tr: tr.factor)
        return worst.factor, worst

    def stable(self, w: float) -> bool:
        L1, L2 = float(self.gain.L1[0, 0]), float(self.gain.L2[0, 0])
        C, G = np.diag(self.C), np.diag(self.G)
        return all(admittance_loop_poles(K[j, j], w, L1, L2, C[j], G[j]).real.max() < 0
                   for K in [self.K0] + [K for _, K in self.K_star] for j in range(self.n))


def admittance_transient(scenario: Scenario, K: Any, w: float, *,
                         x0: np.ndarray | None = None, label: str = "") -> Transient:
    """The admittance loop's response over :data:`TRANSIENT_WINDOW` under policy ``K`` at
    bandwidth ``w``, with an ideal inner loop (``q = q_r``), from ``x0`` (default: the
    start of a Fig. 2 run, ``q~_d = a``, the filter at ``q_r = q_d``, the observer at
    ``tau_hat = 0``).

    State ``x = [q~_d, delta, delta', e, tau_hat]`` (``5 n``): the desired offset
    (``q~_d' = -decay q~_d``), the admittance filter (``delta = q_r - q_d``,
    ``delta'' = w^2 (K1^-1 (tau_hat - (K1 + K2) q~_d) - delta) - 2 w delta'``), the
    observer's momentum error and estimate (``e' = -L1 e + tau_hat - tau_ext``,
    ``tau_hat' = L2 e``) and ``tau_ext = C_E qd_r + G_E (q_r - rest)``: linear, so it
    is propagated exactly (matrix exponential) at ``solver.dt`` or finer.

    Examples
    --------
    The paper's start-up under ``K0`` at 10 rad/s: the reference acceleration
    peaks at about 52 rad/s^2 (a computed-torque run of Fig. 2 measures 52.0).

    >>> from admittance.analysis.scenario import default_scenario
    >>> from admittance.diagrams.fig2 import scenario_K0
    >>> tr = admittance_transient(default_scenario(), scenario_K0(), 10.0)
    >>> round(tr.peak_acceleration)
    52
    """
    loop = _Loop(scenario)
    K = np.asarray(K, dtype=float)
    return loop.transient(K, float(w), loop.start() if x0 is None else np.asarray(x0), label)


def adaptation_modes(scenario: Scenario, transient: Transient) -> np.ndarray:
    """The RBF inner loop's fastest modes over a transient, times ``solver.dt``.

    With ``M s' = -K s + xi`` (``xi`` the networks' share of the torque error,
    eq. 54) and the update laws (eq. 60), every entry of ``M_hat``, ``C_hat``,
    ``G_hat`` has its own weights, so ``xi_i' = -A s_i`` with one ``A`` for every
    joint::

        A = gamma_M |Z_q|^2 ||v_dot||^2 + gamma_C (|Z_q|^2 + |Z_qd|^2) ||v||^2
            + gamma_G |Z_q|^2

    where ``||.||`` is the norm over *all* joints (the rate of ``s_i`` collects
    ``v_dot_j^2`` from every column ``j`` of ``M_hat``).  The modes are the
    eigenvalues of ``[[-M^-1 K, M^-1], [-A I, 0]]``; without damping, the
    ``M``-network's pair is ``+-j ||v_dot|| sqrt(gamma_M |Z_q|^2 / m)``.  Here
    ``v_dot = qdd_r`` and ``v = qd_r`` (the ideal inner loop) at their largest
    over the transient, and ``M(q)``, ``Z(q)`` at 16 poses along it.
    """
    return _Loop(scenario).modes(transient)


def startup_transients(scenario: Scenario, w: float) -> list[Transient]:
    """Every start and switch of the Fig. 2 runs of
    :func:`~admittance.analysis.reproduce.reproduce` at admittance bandwidth ``w``, each
    with its :attr:`Transient.factor`:

    * ``K0 start-up``: the learning runs start under ``K0``, with the exploration;
    * ``K* (Q = ..) start-up``: the reference runs start under ``K*``;
    * ``switch to K* (Q = ..)``: the learning runs switch from ``K0`` to the learned
      gain (``~ K*``) at the last interval boundary, from the state the loop reached.
    """
    return _Loop(scenario).transients(float(w))


def adaptation_factor(scenario: Scenario, w: float) -> tuple[float, Transient]:
    """The smallest :attr:`Transient.factor` of :func:`startup_transients`, and its transient.

    Examples
    --------
    >>> from admittance.analysis.scenario import default_scenario
    >>> f, tr = adaptation_factor(default_scenario(), 10.0)
    >>> round(f, 2), tr.label
    (1.31, 'K0 start-up')
    """
    return _Loop(scenario).factor(float(w))


def choose_bandwidth(scenario: Scenario) -> tuple[float, str]:
    """The admittance bandwidth of ``admittance.bandwidth = "auto"``, and why.

    The largest ``w <= 10`` rad/s such that

    1. the admittance loop (:func:`admittance_loop_poles`) is stable under ``K0``
       and every ``K*`` (halving ``w`` from 10 until it is);
    2. with the RBF inner loop (``inner_loop.controller = "rbf"``), RK4 at
       ``solver.dt`` holds the networks' adaptation modes
       (:func:`adaptation_modes`) through every start and switch of the runs
       (:func:`startup_transients`) with a factor :data:`ADAPTATION_MARGIN` to
       spare (bisection on ``log w``).

    The modes grow with the reference acceleration, about ``w^2`` times the step
    the filter chases when the observer's estimate rises from zero to the contact
    torque (or the policy switches), ``K1^-1 (tau_hat - (K1 + K2) q~_d)``: a
    compliant policy (small ``|K1|``) asks a large step, so ``w`` comes down.
    """
    loop = _Loop(scenario)
    w, why = MAX_BANDWIDTH, "the paper's 10 rad/s"
    for _ in range(40):
        if loop.stable(w):
            break
        w, why = w / 2, "a stable admittance loop under K0 and K*"
    if scenario.get("inner_loop.controller") != "rbf":
        return w, why
    factor = loop.factor(w)[0]
    if factor >= ADAPTATION_MARGIN:
        return w, why
    # The modes grow about as w^2 (the acceleration) while the transients dominate: start
    # the bracket there, widen it if needed, then bisect on log w (to 0.1 %).
    hi, lo = np.log(w), np.log(w) + 0.5 * np.log(factor / ADAPTATION_MARGIN) - np.log(2.0)
    floor = np.log(w) - 20 * np.log(2.0)
    while loop.factor(float(np.exp(lo)))[0] < ADAPTATION_MARGIN:
        if lo <= floor:
            w = float(np.exp(floor))
            return w, ("none: RK4 at solver.dt does not hold the RBF adaptation even at "
                       f"{w:.3g} rad/s (the inner loop's own modes)")
        hi, lo = lo, max(lo - 2 * np.log(2.0), floor)
    while hi - lo > 1e-3:
        mid = 0.5 * (lo + hi)
        if loop.factor(float(np.exp(mid)))[0] >= ADAPTATION_MARGIN:
            lo = mid
        else:
            hi = mid
    w = float(np.exp(lo))
    for _ in range(40):  # the loop's stability need not be monotone in w
        if loop.stable(w):
            break
        w /= 2
    worst = loop.factor(w)[1]
    return w, (f"RK4 at solver.dt holding the RBF adaptation through the {worst.label} "
               f"(peak reference acceleration {worst.peak_acceleration:.3g} rad/s^2) with a "
               f"factor {ADAPTATION_MARGIN:g} to spare")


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
