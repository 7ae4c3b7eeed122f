"""Trajectory tracking with an unknown robot: the RBF inner loop against its references.

The paper's Section IV-B without an environment: the Table I arm starts at
``q(0) = [2.6, -2.6]`` at rest, the networks' weights at zero, and tracks a
desired trajectory ``q_d`` (here ``q_r = q_d``: no admittance outer loop).
Three controllers share the gains ``K``, ``Lambda``:

``"adaptive"``
    :class:`~admittance.blocks.rbf_controller.RBFController`, eqs. (48), (60).
``"learning_off"``
    the same block with every adaptation gain zero: the weights stay zero and
    the law is ``tau = -K s``, a PD loop without gravity compensation.
``"computed_torque"``
    :class:`~admittance.blocks.computed_torque.ComputedTorque`, the same law
    with the true ``M``, ``C``, ``G``: what a perfect model achieves.

Two trajectories: ``"paper"``, ``q_d = [0.3 + 0.2 e^-t, 0.3 e^-t]``, which
comes to rest at ``[0.3, 0]``, and ``"moving"``,
``q_d = [1.2 + 0.6 sin t, -1.2 + 0.8 sin 1.7 t]``, which never does.

:func:`compare_controllers` runs the three and reports the late error (max
``|q - q_d|`` over the last seconds), the peak torque and the ratios;
:func:`sigma_floor` predicts the error that sigma-modification leaves at
rest; :func:`approximation_errors` measures how far the networks' matrices
are from the true ones along the run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from admittance.blocks import ArmModel, ArmParameters, DesiredTrajectory, Robot
from admittance.blocks.computed_torque import ComputedTorque
from admittance.blocks.rbf import RBFLayer
from admittance.blocks.rbf_controller import DEFAULT_GAINS, RBFController, joint_layers
from admittance.diagrams import Diagram, SimulationResult, simulate

__all__ = [
    "CONTROLLERS",
    "DEFAULTS",
    "Q0",
    "SCENARIOS",
    "ApproximationErrors",
    "ControllerComparison",
    "approximation_errors",
    "compare_controllers",
    "desired_trajectory",
    "late_error",
    "scenario_layers",
    "sigma_floor",
    "simulate_tracking",
    "tracking_diagram",
    "visited_box",
]

SCENARIOS = ("paper", "moving")
CONTROLLERS = ("adaptive", "learning_off", "computed_torque")
Q0 = (2.6, -2.6)
#: Gains shared by the comparisons (the paper gives none): the controller's own
#: defaults (:data:`admittance.blocks.rbf_controller.DEFAULT_GAINS`), not a copy.
DEFAULTS = dict(DEFAULT_GAINS)


def _check(value: str, allowed: tuple[str, ...], key: str) -> str:
    if value not in allowed:
        raise ValueError(f"{key} = {value!r} is not allowed: choose one of "
                         f"{', '.join(map(repr, allowed))}")
    return value


def _moving(t: Any, order: int) -> np.ndarray:
    """The ``"moving"`` trajectory's ``order``-th derivative; ``t`` scalar or ``(T,)``."""
    amp, rate, mid = np.array([0.6, 0.8]), np.array([1.0, 1.7]), np.array([1.2, -1.2])
    phase = np.multiply.outer(t, rate)
    if order == 0:
        return mid + amp * np.sin(phase)
    if order == 1:
        return amp * rate * np.cos(phase)
    return -amp * rate**2 * np.sin(phase)


def _desired_positions(scenario: str, t: np.ndarray) -> np.ndarray:
    if scenario == "paper":
        return np.array([0.3, 0.0]) + np.outer(np.exp(-t), [0.2, 0.3])
    return _moving(t, 0)


def desired_trajectory(scenario: str = "paper", name: str = "desired") -> DesiredTrajectory:
    """The desired trajectory of a scenario (``"paper"`` or ``"moving"``).

    Examples
    --------
    >>> from admittance.blocks import evaluate_block
    >>> evaluate_block(desired_trajectory("moving"), t=0.0)["qd_d"]
    array([0.6 , 1.36])
    """
    _check(scenario, SCENARIOS, "scenario")
    if scenario == "paper":
        return DesiredTrajectory.paper(name=name)
    return DesiredTrajectory(lambda t: _moving(t, 0), lambda t: _moving(t, 1),
                             lambda t: _moving(t, 2), name=name)


def visited_box(scenario: str = "paper", q0: Any = Q0, t_final: float = 20.0
                ) -> tuple[np.ndarray, np.ndarray]:
    """The box spanned by ``q0`` and ``q_d(t)`` for ``0 <= t <= t_final`` (1 ms samples).

    It is where the joints go if the loop tracks well, so where the RBF
    centres over ``q`` belong: ``[0.3, 2.6] x [-2.6, 0.3]`` for ``"paper"``,
    ``[0.6, 2.6] x [-2.6, -0.4]`` for ``"moving"`` (from ``q0 = [2.6, -2.6]``).

    Examples
    --------
    >>> lo, hi = visited_box("moving")
    >>> lo.round(3), hi.round(3)
    (array([ 0.6, -2.6]), array([ 2.6, -0.4]))
    """
    _check(scenario, SCENARIOS, "scenario")
    t = np.linspace(0.0, t_final, round(t_final * 1000) + 1)
    pts = np.vstack([_desired_positions(scenario, t), np.asarray(q0, dtype=float)])
    return pts.min(axis=0), pts.max(axis=0)


def scenario_layers(scenario: str = "paper", q_counts: int = 7, qd_counts: int = 5,
                    qd_limit: float = 6.0, width_factor: float = 1.5, t_final: float = 20.0
                    ) -> tuple[RBFLayer, RBFLayer]:
    """Gaussian grids for a scenario: over :func:`visited_box` for ``q``, over
    ``[-qd_limit, qd_limit]`` per joint for ``qd``; widths ``width_factor`` spacings.

    ``qd_limit = 6`` rad/s covers the start-up transient from ``q(0)`` (joint
    speeds up to about 5 and 7 rad/s in the paper scenario); afterwards the
    velocities stay within 1.4 rad/s.  ``width_factor = 1.5`` cut the late
    error of the moving scenario from 0.012 to 0.0048 rad against 1.0 (2.0
    roughly halves it again): wider
    Gaussians carry what was learnt at one point of the path to the
    neighbouring points it has not visited yet.

    Examples
    --------
    >>> zq, zqd = scenario_layers("moving")
    >>> zq.centres.min(axis=0).round(6), zq.centres.max(axis=0).round(6)
    (array([ 0.6, -2.6]), array([ 2.6, -0.4]))
    """
    lo, hi = visited_box(scenario, t_final=t_final)
    return joint_layers(lo, hi, q_counts, qd_limit, qd_counts, width_factor)


def tracking_diagram(controller: str = "adaptive", scenario: str = "paper", *,
                     model: ArmModel | None = None, q0: Any = Q0,
                     q_layer: RBFLayer | None = None, qd_layer: RBFLayer | None = None,
                     **gains: Any) -> Diagram:
    """Desired trajectory -> controller -> robot, no environment (``tau_ext = 0``).

    Parameters
    ----------
    controller
        ``"adaptive"``, ``"learning_off"`` or ``"computed_torque"``.
    scenario
        ``"paper"`` or ``"moving"``.
    model
        The robot (default: Table I arm); the computed-torque controller uses
        the same model.
    q0
        Initial joint angles (rest, ``qd(0) = 0``); the weights start at zero.
    q_layer, qd_layer
        RBF bases; default :func:`scenario_layers`.  ``"learning_off"``
        defaults to a single centre each instead: with every adaptation gain
        zero the weights stay exactly zero, ``M_hat = C_hat = G_hat = 0``
        whatever the basis, so the law is ``tau = -K s`` bit for bit, and the
        run costs little more than computed torque instead of a full RBF run.
    **gains
        ``K``, ``Lambda`` and the RBF gains ``gamma_*``, ``sigma_*`` (defaults
        in ``DEFAULTS``); ``"learning_off"`` sets every ``gamma_*`` to zero.

    Returns
    -------
    Diagram
        Blocks ``desired``, ``controller``, ``robot``.

    Examples
    --------
    >>> d = tracking_diagram("computed_torque", "moving")
    >>> sorted(d.blocks)
    ['controller', 'desired', 'robot']
    """
    _check(controller, CONTROLLERS, "controller")
    unknown = set(gains) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"unknown gains {sorted(unknown)}; allowed: {sorted(DEFAULTS)}")
    g = {**DEFAULTS, **gains}
    model = ArmModel(ArmParameters.table1()) if model is None else model
    if controller == "computed_torque":
        ctrl = ComputedTorque(model, K=g["K"], Lambda=g["Lambda"], name="controller")
    else:
        if controller == "learning_off":
            g.update(gamma_M=0.0, gamma_C=0.0, gamma_G=0.0)
            single = RBFLayer(np.zeros((1, model.n)), 1.0)
            q_layer = single if q_layer is None else q_layer
            qd_layer = single if qd_layer is None else qd_layer
        if q_layer is None or qd_layer is None:
            lq, lqd = scenario_layers(scenario)
            q_layer = lq if q_layer is None else q_layer
            qd_layer = lqd if qd_layer is None else qd_layer
        ctrl = RBFController(q_layer, qd_layer, name="controller", **g)
    d = Diagram(f"tracking_{scenario}_{controller}")
    des = d.add(desired_trajectory(scenario))
    d.add(ctrl)
    robot = d.add(Robot(model, q0=list(q0), name="robot"))
    for src, dst in (("q_d", "q_r"), ("qd_d", "qd_r"), ("qdd_d", "qdd_r")):
        d.connect(des.outputs[src], ctrl.inputs[dst])
    d.connect(robot.outputs.q, ctrl.inputs.q)
    d.connect(robot.outputs.qd, ctrl.inputs.qd)
    d.connect(ctrl.outputs.tau, robot.inputs.tau)
    d.fix_input(robot.inputs.tau_ext, np.zeros(model.n))
    return d


def simulate_tracking(controller: str = "adaptive", scenario: str = "paper",
                      t_final: float = 20.0, *, dt: float = 1e-3, log_every: int = 10,
                      **kwargs: Any) -> SimulationResult:
    """Build :func:`tracking_diagram` (``kwargs``) and simulate it with RK4."""
    return simulate(tracking_diagram(controller, scenario, **kwargs), t_final, dt=dt,
                    log_every=log_every)


def late_error(result: SimulationResult, window: float = 5.0) -> np.ndarray:
    """``max |q - q_d|`` per joint over the last ``window`` seconds of a tracking run."""
    late = result.t >= result.t[-1] - window - 1e-12
    return np.abs(result["robot.q"][late] - result["desired.q_d"][late]).max(axis=0)


@dataclass
class ControllerComparison:
    """What :func:`compare_controllers` measured (errors in rad, torques in N m).

    Attributes
    ----------
    late_error : dict
        ``controller -> max |q - q_d|`` per joint over the last ``window`` s.
    peak_torque : dict
        ``controller -> max |tau_i|`` over the run.
    factor_learning_off : numpy.ndarray
        ``late_error["learning_off"] / late_error["adaptive"]`` per joint.
    factor_computed_torque : numpy.ndarray
        ``late_error["adaptive"] / late_error["computed_torque"]`` per joint
        (how far from a perfect model the network is; large).
    weight_norms : numpy.ndarray
        ``[||W_M||, ||W_C||, ||W_G||]`` of the adaptive run at the end.
    weight_drift : numpy.ndarray
        Relative change of each norm over the last ``window`` s,
        ``(max - min) / max``: small when the norms have levelled off.
    weight_growth : numpy.ndarray
        Largest norm over the last ``window`` s divided by the largest over
        the ``window`` s before: ``<= 1`` when the weights do not grow.
    wall_time : dict
        ``controller -> seconds`` of simulation.
    results : dict
        ``controller -> SimulationResult`` (for plots).
    """

    scenario: str
    t_final: float
    window: float
    late_error: dict[str, np.ndarray]
    peak_torque: dict[str, float]
    factor_learning_off: np.ndarray
    factor_computed_torque: np.ndarray
    weight_norms: np.ndarray
    weight_drift: np.ndarray
    weight_growth: np.ndarray
    wall_time: dict[str, float]
    results: dict[str, SimulationResult] = field(repr=False, default_factory=dict)

    def summary(self) -> str:
        """A few lines of text with the numbers."""
        lines = [f"scenario {self.scenario!r}, {self.t_final:g} s, late window "
                 f"{self.window:g} s"]
        def fmt(a: np.ndarray, digits: int = 3) -> str:
            return np.array2string(np.asarray(a), formatter={"float_kind":
                                                             lambda v: f"{v:.{digits}g}"})

        for c in CONTROLLERS:
            lines.append(f"  {c:16s} late max|q - q_d| = {fmt(self.late_error[c])} rad, "
                         f"peak |tau| = {self.peak_torque[c]:.1f} N m, "
                         f"wall {self.wall_time[c]:.1f} s")
        lines.append(f"  learning-off / adaptive = {fmt(self.factor_learning_off)}; "
                     f"adaptive / computed torque = {fmt(self.factor_computed_torque)}")
        lines.append(f"  weight norms {fmt(self.weight_norms)}, drift over the window "
                     f"{fmt(self.weight_drift)}, growth {fmt(self.weight_growth)}")
        return "\n".join(lines)


def compare_controllers(scenario: str = "paper", t_final: float = 20.0, *, dt: float = 1e-3,
                        window: float = 5.0, log_every: int = 10,
                        **kwargs: Any) -> ControllerComparison:
    """Run the three controllers on one scenario and compare their late errors.

    ``kwargs`` go to :func:`tracking_diagram` (gains, layers, model, ``q0``).

    Examples
    --------
    >>> cmp = compare_controllers("paper", t_final=0.2, window=0.1)
    >>> sorted(cmp.late_error)
    ['adaptive', 'computed_torque', 'learning_off']
    """
    if not 0 < window < t_final:
        raise ValueError(f"window = {window!r} is not allowed: need 0 < window < t_final "
                         f"= {t_final!r}")
    results, wall = {}, {}
    for c in CONTROLLERS:
        start = time.perf_counter()
        results[c] = simulate_tracking(c, scenario, t_final, dt=dt, log_every=log_every,
                                       **kwargs)
        wall[c] = time.perf_counter() - start
    err = {c: late_error(r, window) for c, r in results.items()}
    peak = {c: float(np.abs(r["controller.tau"]).max()) for c, r in results.items()}
    t = results["adaptive"].t
    norms = results["adaptive"]["controller.weight_norms"]
    late = t >= t_final - window - 1e-12
    before = (t >= t_final - 2 * window - 1e-12) & ~late
    lw = norms[late]
    drift = (lw.max(axis=0) - lw.min(axis=0)) / np.maximum(lw.max(axis=0), 1e-300)
    growth = lw.max(axis=0) / np.maximum(norms[before].max(axis=0), 1e-300) \
        if before.any() else np.full(3, np.nan)
    return ControllerComparison(
        scenario, t_final, window, err, peak, err["learning_off"] / err["adaptive"],
        err["adaptive"] / err["computed_torque"], norms[-1], drift, growth, wall, results)


def sigma_floor(q_rest: Any, *, model: ArmModel | None = None, q_layer: RBFLayer,
                K: Any = DEFAULTS["K"], Lambda: Any = DEFAULTS["Lambda"],
                sigma_G: float = DEFAULTS["sigma_G"], iterations: int = 20) -> np.ndarray:
    r"""The steady tracking error that sigma-modification leaves when ``q_r`` comes to rest.

    Derivation, for the laws of :mod:`admittance.blocks.rbf_controller`: at
    a rest point ``q*`` with ``q_r`` constant, ``e_dot = 0`` so
    ``s = Lambda e``, ``v = -Lambda e``, ``v_dot = 0``.  The ``G`` update law
    ``W_G,i_dot = -gamma_G (Z s_i + sigma_G W_G,i)`` is at equilibrium when
    ``W_G,i = -Z s_i / sigma_G``, i.e.
    ``G_hat_i = -||Z_q(q*)||^2 Lambda_i e_i / sigma_G``.  No contact and no
    motion leave ``tau = G(q*)``, and the control law gives
    ``tau = G_hat - K s + C_hat v`` (``M_hat v_dot = 0``).  Neglecting
    ``C_hat v = -C_hat Lambda e`` (``C_hat`` is small against
    ``||Z||^2 / sigma`` and ``C_hat`` relaxes to ``O(e^2)``)::

        e_i = -G_i(q*) / (Lambda_i (K_i + ||Z_q(q*)||^2 / sigma_G)),  q* = q_r + e

    (the arm sags: ``e`` has the sign of ``-G``).  The adaptation gain
    ``gamma_G`` sets how fast the floor is reached, not the floor;
    ``sigma_G = 0`` gives no floor (integral action).  The fixed point in
    ``q*`` is solved by iteration (it moves ``G`` and ``Z`` by ``O(e)``).

    Parameters
    ----------
    q_rest
        ``q_r`` at rest (the paper scenario: ``[0.3, 0]``).
    model
        The robot (default: Table I arm).
    q_layer
        The ``Z_q`` basis of the controller.
    K, Lambda, sigma_G
        The controller's gains.
    iterations
        Fixed-point iterations (converges to rounding in a few).

    Returns
    -------
    numpy.ndarray
        The signed error ``e = q* - q_r`` per joint [rad].

    Examples
    --------
    >>> from admittance.blocks.rbf import RBFLayer
    >>> layer = RBFLayer.grid([0.3, -2.6], [2.6, 0.3], 7)
    >>> sigma_floor([0.3, 0.0], q_layer=layer, sigma_G=0.0)
    array([0., 0.])
    """
    model = ArmModel(ArmParameters.table1()) if model is None else model
    qr = np.asarray(q_rest, dtype=float)
    n = model.n
    K = np.broadcast_to(np.asarray(K, dtype=float), (n,))
    lam = np.broadcast_to(np.asarray(Lambda, dtype=float), (n,))
    if sigma_G < 0:
        raise ValueError(f"sigma_G = {sigma_G!r} is not allowed: it must be >= 0")
    if sigma_G == 0:
        return np.zeros(n)
    e = np.zeros(n)
    for _ in range(iterations):
        q = qr + e
        z = q_layer(q)
        e = -model.G(q) / (lam * (K + (z @ z) / sigma_G))
    return e


@dataclass
class ApproximationErrors:
    """Errors of the networks' estimates along a run (see :func:`approximation_errors`).

    ``M``, ``C``, ``G``: ``||X_hat(t) - X(t)||_F / rms_t ||X(t)||_F``;
    ``torque``: the same for the model torque ``M v_dot + C v + G``, the
    quantity the update laws actually fit.
    """

    t: np.ndarray
    M: np.ndarray
    C: np.ndarray
    G: np.ndarray
    torque: np.ndarray
    G_true: np.ndarray
    G_hat: np.ndarray


def approximation_errors(result: SimulationResult, *, model: ArmModel | None = None,
                         Lambda: Any = DEFAULTS["Lambda"]) -> ApproximationErrors:
    """Compare ``W^T Z`` with the true ``M(q)``, ``C(q, qd)``, ``G(q)`` along an adaptive run.

    The errors are normalised by the RMS over the run of the true quantity
    (not pointwise: ``C`` vanishes at rest, a pointwise ratio would blow up).
    They do *not* go to zero: the update laws are driven by ``s``, and once
    ``s`` is small they stop learning, whatever is left of the matrices'
    error.  What the network learns is the torque the path needs; the
    ``torque`` entry measures that.

    ``Lambda`` must be the controller's (it rebuilds ``v`` and ``v_dot``).
    """
    model = ArmModel(ArmParameters.table1()) if model is None else model
    q, qd = result["robot.q"], result["robot.qd"]
    qr, qdr, qddr = (result[f"desired.{k}"] for k in ("q_d", "qd_d", "qdd_d"))
    lam = np.broadcast_to(np.asarray(Lambda, dtype=float), (q.shape[1],))
    v = qdr - lam * (q - qr)
    vd = qddr - lam * (qd - qdr)
    Mt = np.array([model.M(a) for a in q])
    Ct = np.array([model.C(a, b) for a, b in zip(q, qd)])
    Gt = np.array([model.G(a) for a in q])
    Mh, Ch, Gh = (result[f"controller.{k}"] for k in ("M_hat", "C_hat", "G_hat"))
    tau_t = np.einsum("tij,tj->ti", Mt, vd) + np.einsum("tij,tj->ti", Ct, v) + Gt
    tau_h = np.einsum("tij,tj->ti", Mh, vd) + np.einsum("tij,tj->ti", Ch, v) + Gh

    def rel(hat: np.ndarray, true: np.ndarray) -> np.ndarray:
        axes = tuple(range(1, true.ndim))
        err = np.sqrt(((hat - true) ** 2).sum(axis=axes))
        return err / np.sqrt(((true**2).sum(axis=axes)).mean())

    return ApproximationErrors(result.t, rel(Mh, Mt), rel(Ch, Ct), rel(Gh, Gt),
                               rel(tau_h, tau_t), Gt, Gh)


if __name__ == "__main__":  # python -m admittance.analysis.tracking: the full 20 s numbers
    for name in SCENARIOS:
        comparison = compare_controllers(name)
        print(comparison.summary())
        if name == "paper":
            layer = scenario_layers(name)[0]
            floor = sigma_floor([0.3, 0.0], q_layer=layer)
            ratio = comparison.late_error["adaptive"] / np.abs(floor)
            print(f"  predicted sigma floor |e| = {np.abs(floor)} rad; simulated / predicted = "
                  f"{ratio}")
