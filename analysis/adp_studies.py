"""Studies of the ADP outer loop, built from the library's blocks and run by the scheduler.

* :func:`learn_environment` -- Algorithm 1 on the environment alone (Section
  IV-A): the environment ``C_E q~' + G_E q~ = -u`` (``u`` the torque the
  environment applies to the robot; :doc:`/paper`, section 1) is a
  :class:`~admittance.blocks.LinearSystem`, the behaviour policy is
  ``u = -K0 xi + phi`` and :class:`~admittance.blocks.adp_learner.ADPLearner`
  collects the data and learns.  One joint or ``n``, decoupled (learned
  joint by joint) or coupled (several episodes).
* :func:`learn_in_contact` -- the same on the Table I arm in contact with
  the joint-space environment, the interaction torque estimated by the
  :class:`~admittance.blocks.observer.MomentumObserver`, the reference made
  by :class:`~admittance.blocks.admittance.PolicyAdmittance` and tracked by
  :class:`~admittance.blocks.computed_torque.ComputedTorque`.  Two learners
  read the same run: observer-matched filtering (the default) and raw.
* :func:`admittance_loop` and :func:`gain_margin` -- the loop policy ->
  reference -> inner loop -> environment -> observer, linearized from the
  blocks themselves (:func:`~admittance.diagrams.linearize`), and its gain
  margin.

Examples
--------
>>> from admittance.analysis.adp_studies import learn_environment
>>> study = learn_environment(Q=1.0, dt=1e-3)
>>> study.K.round(4), bool(study.error < 1e-6)
(array([[-0.4142,  0.7021]]), True)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np

from admittance.blocks import (
    ArmModel,
    ArmParameters,
    Constant,
    DesiredTrajectory,
    Gain,
    JointDampingStiffness,
    LinearSystem,
    Robot,
    Sum,
)
from admittance.blocks.admittance import PolicyAdmittance
from admittance.blocks.adp_learner import ADPLearner, PolicyState
from admittance.blocks.computed_torque import ComputedTorque
from admittance.blocks.exploration import ExplorationNoise
from admittance.blocks.observer import MomentumObserver
from admittance.diagrams import Diagram, SimulationResult, linearize, simulate

from .adp import PolicyIterationResult, policy_iteration
from .lqr import LQRSolution, as_matrix, environment_lqr

__all__ = [
    "ContactStudy",
    "EnvironmentStudy",
    "admittance_loop",
    "contact_diagram",
    "environment_diagram",
    "gain_margin",
    "learn_environment",
    "learn_in_contact",
    "paper_K0",
]


def paper_K0(n: int = 1) -> np.ndarray:
    """The paper's initial gain ``K0 = [-1, 0.1]`` on every joint, shape ``(n, 2 n)``."""
    return np.hstack([-np.eye(n), 0.1 * np.eye(n)])


def _joints(**values: Any) -> int:
    sizes = {np.shape(v)[0] for v in values.values() if np.ndim(v) >= 1}
    if len(sizes) > 1:
        raise ValueError(f"the arguments imply different numbers of joints: "
                         f"{ {k: np.shape(v) for k, v in values.items()} }")
    return sizes.pop() if sizes else 1


def _group_errors(learner: ADPLearner, K: np.ndarray, sol: LQRSolution) -> np.ndarray:
    """``||K_g - K*_g||`` per learning problem (per joint when decoupled)."""
    return np.array([np.linalg.norm(K[np.ix_(u, x)] - sol.K[np.ix_(u, x)])
                     for x, u in learner.groups])


# -- the environment alone ----------------------------------------------------------------


def environment_diagram(damping: Any, stiffness: Any, K0: Any, Q: Any, R: Any, *,
                        amplitude: Any = 0.2, decay: float = 1.0, interval: float = 0.05,
                        intervals: int = 40, start: float = 0.0, decoupled: bool = True,
                        exploration: ExplorationNoise | None = None
                        ) -> tuple[Diagram, ADPLearner]:
    """The environment under ``u = -K0 xi + phi`` with an :class:`ADPLearner` reading it.

    The blocks: ``env`` (a :class:`~admittance.blocks.LinearSystem`,
    ``q~' = -C_E^-1 G_E q~ - C_E^-1 u``, state ``q~`` from 0), ``offset``
    (the exosystem ``q~_d = amplitude e^(-decay t)``), ``xi``
    (:class:`PolicyState` with ``q0 = 0``: the coordinates are already
    shifted), ``policy`` (``-K0 xi``), ``phi`` (exploration, eq. 70 by
    default; for ``n > 1`` with a phase of ``pi j / n`` on joint ``j``, so
    that the inputs are excited independently), ``u`` (their sum) and
    ``learner``.

    Returns
    -------
    Diagram, ADPLearner
    """
    K0 = np.atleast_2d(np.asarray(K0, dtype=float))
    n = K0.shape[0]
    C_E, G_E = as_matrix(damping, n, "damping"), as_matrix(stiffness, n, "stiffness")
    d = Diagram("adp_environment")
    env = d.add(LinearSystem(-np.linalg.solve(C_E, G_E), -np.linalg.inv(C_E), np.eye(n),
                             np.zeros((n, n)), scalar_ports=False, name="env"))
    offset = d.add(DesiredTrajectory.exosystem(0.0, np.broadcast_to(amplitude, (n,)), decay,
                                               name="offset"))
    xi = d.add(PolicyState(np.zeros(n), name="xi"))
    policy = d.add(Gain(-K0, name="policy"))
    if exploration is None:
        exploration = ExplorationNoise(n, phases=(np.pi * np.arange(n) / n)[:, None],
                                       name="phi")
    phi = d.add(exploration)
    u = d.add(Sum("++", shape=n, name="u"))
    learner = d.add(ADPLearner(K0, Q, R, interval, intervals, start=start,
                               decoupled=decoupled, name="learner"))
    d.connect(env.outputs.y, xi.inputs.q)
    d.connect(offset.outputs.q_d, xi.inputs.q_d)
    d.connect(xi.outputs.xi, policy.inputs.u)
    d.connect(policy.outputs.y, u.inputs.u0)
    d.connect(phi.outputs["phi"], u.inputs.u1)
    d.connect(u.outputs.y, env.inputs.u)
    d.connect(xi.outputs.xi, learner.inputs.xi)
    d.connect(u.outputs.y, learner.inputs.u)
    return d, learner


@dataclass
class EnvironmentStudy:
    """What :func:`learn_environment` found.

    Attributes
    ----------
    lqr : LQRSolution
        The model-based optimum (python-control).
    K : numpy.ndarray
        The learned gain, ``(n, 2 n)`` (the learner's output at the end).
    errors : numpy.ndarray
        ``||K_g - K*_g||`` per learning problem (per joint when decoupled).
    history : list of PolicyIterationResult
        The policy iteration re-run on the learner's stored data, per
        problem: its ``iterations`` give ``K_k`` and ``P_k`` step by step.
    results : list of SimulationResult
        One per episode.
    learner : ADPLearner
        The learner block (its :meth:`~ADPLearner.unpack` reads the data).
    """

    lqr: LQRSolution
    K: np.ndarray
    errors: np.ndarray
    history: list[PolicyIterationResult]
    results: list[SimulationResult] = field(repr=False)
    learner: ADPLearner = field(repr=False)

    @property
    def error(self) -> float:
        """The largest of :attr:`errors`."""
        return float(np.max(self.errors))


def learn_environment(Q: Any = 1.0, R: Any = 1.0, *, damping: Any = 0.01,
                      stiffness: Any = 1.0, decay: float = 1.0,
                      amplitudes: Sequence[Any] = (0.2,), K0: Any = None,
                      interval: float = 0.05, intervals: int = 40, start: float = 0.0,
                      dt: float = 5e-4, decoupled: bool = True,
                      exploration: ExplorationNoise | None = None) -> EnvironmentStudy:
    """Run Algorithm 1 on the environment alone, one simulation per episode.

    Parameters
    ----------
    Q, R
        Tracking and torque weights of eq. (9).
    damping, stiffness
        ``C_E``, ``G_E`` (scalars, diagonals or ``n x n``); default Section IV-A.
    decay
        The exosystem ``U = -decay I``.
    amplitudes
        ``q~_d(0)`` of each episode (``xi(0) = [0, amplitude]``); several
        episodes with non-collinear amplitudes excite a coupled ``n > 1``
        environment.
    K0
        Initial (behaviour) gain; default :func:`paper_K0`.
    interval, intervals
        Data interval [s] and intervals *per episode* (the learner learns
        after all episodes).
    start
        Time of each episode's first boundary [s]: the data leave out the
        fast start-up transient under ``K0`` before it (default 0, the paper's).
    dt
        RK4 step [s].
    decoupled
        Learn joint by joint (see :class:`ADPLearner`).
    exploration
        The ``phi`` block (default eq. 70, phase-shifted per joint).

    Returns
    -------
    EnvironmentStudy
    """
    n = _joints(damping=damping, stiffness=stiffness, amplitude=amplitudes[0])
    K0 = paper_K0(n) if K0 is None else np.asarray(K0, dtype=float)
    lqr = environment_lqr(damping, stiffness, -decay * np.eye(n), Q, R, n=n)
    episodes = len(amplitudes)
    results = []
    xd = None
    for a in amplitudes:
        d, learner = environment_diagram(damping, stiffness, K0, Q, R, amplitude=a,
                                         decay=decay, interval=interval,
                                         intervals=intervals * episodes, start=start,
                                         decoupled=decoupled, exploration=exploration)
        init = None if xd is None else {"learner": learner.next_episode(xd)}
        res = simulate(d, start + interval * intervals, dt=dt, initial_discrete=init)
        xd = res.states["learner:discrete"][-1]
        results.append(res)
    K = learner.unpack(xd)["K"]
    history = []
    for g, data in enumerate(learner.data(xd)):
        Qbar, Rg, K0g = learner.group_weights(g)
        history.append(policy_iteration(*data, Qbar, Rg, K0g))
    return EnvironmentStudy(lqr, K, _group_errors(learner, K, lqr), history, results, learner)


# -- the arm in contact, with the observer ------------------------------------------------

#: Wires of the arm in contact (``tau_hat`` into the admittance is wired by the caller).
_CONTACT_WIRES = (
    ("traj.q_d", "adm.q_d"), ("traj.qd_d", "adm.qd_d"), ("traj.qdd_d", "adm.qdd_d"),
    ("robot.q", "ctl.q"), ("robot.qd", "ctl.qd"), ("adm.q_r", "ctl.q_r"),
    ("adm.qd_r", "ctl.qd_r"), ("adm.qdd_r", "ctl.qdd_r"), ("obs.tau_hat", "ctl.tau_hat"),
    ("ctl.tau", "robot.tau"), ("env.tau_ext", "robot.tau_ext"), ("robot.q", "env.q"),
    ("robot.qd", "env.qd"), ("ctl.tau", "obs.tau"), ("robot.q", "obs.q"),
    ("robot.qd", "obs.qd"))


def _arm_in_contact(name: str, model: ArmModel, w_o: float, K: np.ndarray, q0: np.ndarray,
                    amplitude: np.ndarray, decay: float, damping: Any, stiffness: Any,
                    bandwidth: float, controller: Any) -> Diagram:
    """The blocks ``traj, robot, env, obs, adm, ctl`` and their wires."""
    n = model.n
    d = Diagram(name)
    d.add(DesiredTrajectory.exosystem(q0, amplitude, decay, name="traj"),
          Robot(model, q0=q0 + amplitude, name="robot"),
          JointDampingStiffness(damping, stiffness, q0, n=n, name="env"),
          MomentumObserver.from_bandwidth(w_o, model, name="obs"),
          PolicyAdmittance(K, q0, bandwidth, name="adm"),
          ComputedTorque(model, K=controller[0], Lambda=controller[1], name="ctl"))
    for src, dst in _CONTACT_WIRES:
        d.connect(src, dst)
    return d


def contact_diagram(w_o: float = 200.0, *, Q: Any = 1.0, R: Any = 1.0,
                    model: ArmModel | None = None, damping: Any = 0.01, stiffness: Any = 1.0,
                    q0: Any = (0.3, 0.0), amplitude: Any = (0.2, 0.3), decay: float = 1.0,
                    K0: Any = None, bandwidth: float = 30.0, controller: Any = (10.0, 2.0),
                    interval: float = 0.1, intervals: int = 100, start: float = 0.5,
                    learners: bool = True, loop_gain: float | None = None) -> Diagram:
    """The arm in contact under the ADP outer loop (Fig. 2 without the neural networks).

    Blocks: ``traj`` (``q_d = q0 + amplitude e^(-decay t)``; the paper's
    trajectory by default), ``robot`` (from ``q_d(0)``, at rest), ``env``
    (:class:`~admittance.blocks.JointDampingStiffness`), ``obs``
    (:meth:`MomentumObserver.from_bandwidth`, the same model as the robot),
    ``adm`` (:class:`PolicyAdmittance`, bandwidth ``bandwidth``), ``ctl``
    (:class:`ComputedTorque` with ``(K, Lambda) = controller``, fed
    ``tau_hat``), ``phi`` (eq. 70), and with ``learners``: ``xi``
    (:class:`PolicyState`), ``u`` (``-tau_hat``), ``learner`` (matched
    filtering; drives ``adm.K`` and stops ``phi`` once it has learned) and
    ``learner_raw`` (the raw estimate).

    ``learners=False`` leaves ``adm.K`` at its default ``K0``.  A
    ``loop_gain`` ``k`` puts a gain block ``probe`` between the observer and
    the admittance (the admittance sees ``k tau_hat``): the time-domain
    check of :func:`gain_margin`.
    """
    model = ArmModel(ArmParameters.table1()) if model is None else model
    n = model.n
    K0 = paper_K0(n) if K0 is None else np.asarray(K0, dtype=float)
    q0 = np.broadcast_to(np.asarray(q0, dtype=float), (n,))
    amplitude = np.broadcast_to(np.asarray(amplitude, dtype=float), (n,))
    d = _arm_in_contact("adp_contact", model, w_o, K0, q0, amplitude, decay, damping,
                        stiffness, bandwidth, controller)
    d.add(ExplorationNoise(n, name="phi"))
    c = d.connect
    if loop_gain is None:
        c("obs.tau_hat", "adm.tau_hat")
    else:
        d.add(Gain(float(loop_gain), shape=n, name="probe"))
        c("obs.tau_hat", "probe.u")
        c("probe.y", "adm.tau_hat")
    c("phi.phi", "adm.phi")
    if learners:
        d.add(PolicyState(q0, name="xi"), Gain(-1.0, shape=n, name="u"))
        for name, matched in (("learner", True), ("learner_raw", False)):
            d.add(ADPLearner(K0, Q, R, interval, intervals, start=start, observer=d["obs"],
                             match_observer=matched, name=name))
            c("xi.xi", f"{name}.xi")
            c("u.y", f"{name}.u")
        for src, dst in (("robot.q", "xi.q"), ("traj.q_d", "xi.q_d"),
                         ("obs.tau_hat", "u.u"), ("learner.K", "adm.K"),
                         ("learner.learned", "phi.stop")):
            c(src, dst)
    return d


@dataclass
class ContactStudy:
    """What :func:`learn_in_contact` found.

    Attributes
    ----------
    lqr : LQRSolution
        The optimum for the (decoupled) environment.
    K, K_raw : numpy.ndarray
        The gains learned with observer-matched filtering and from the raw estimate.
    errors, errors_raw : numpy.ndarray
        ``||K_j - K*_j||`` per joint for each.
    w_o : float
        The observer's natural frequency.
    result : SimulationResult
    diagram : Diagram
        The diagram run (its ``learner`` and ``learner_raw`` blocks read the data).
    """

    lqr: LQRSolution
    K: np.ndarray
    K_raw: np.ndarray
    errors: np.ndarray
    errors_raw: np.ndarray
    w_o: float
    result: SimulationResult = field(repr=False)
    diagram: Diagram = field(repr=False)


def learn_in_contact(w_o: float = 200.0, *, Q: Any = 1.0, R: Any = 1.0, dt: float = 1e-3,
                     interval: float = 0.1, intervals: int = 100, start: float = 0.5,
                     settle: float = 0.5, params: Mapping[str, Any] | None = None,
                     **kwargs: Any) -> ContactStudy:
    """Learn the admittance on the arm in contact, matched and raw (see :func:`contact_diagram`).

    The run lasts ``start + interval * intervals + settle`` seconds with
    RK4 at ``dt``; ``params`` go to :func:`~admittance.diagrams.simulate`
    (e.g. ``{"phi.amplitudes": ...}``), ``kwargs`` to :func:`contact_diagram`.

    Returns
    -------
    ContactStudy
    """
    d = contact_diagram(w_o, Q=Q, R=R, interval=interval, intervals=intervals, start=start,
                        **kwargs)
    res = simulate(d, start + interval * intervals + settle, dt=dt, log_every=10,
                   params=params)
    env = d["env"]
    n = env.params["q0"].size
    decay = kwargs.get("decay", 1.0)
    lqr = environment_lqr(env.params["damping"], env.params["stiffness"], -decay * np.eye(n),
                          Q, R, n=n)
    out = {}
    for name in ("learner", "learner_raw"):
        learner = d[name]
        state = learner.unpack(res.states[f"{name}:discrete"][-1])
        K = state["K"]
        if not state["learned"]:
            raise RuntimeError(f"{name} did not learn by t = {res.t[-1]} s")
        out[name] = (K, _group_errors(learner, K, lqr))
    return ContactStudy(lqr, out["learner"][0], out["learner_raw"][0], out["learner"][1],
                        out["learner_raw"][1], float(w_o), res, d)


# -- the admittance loop, linearized ------------------------------------------------------


def admittance_loop(K: Any, *, w_o: float = 200.0, model: ArmModel | None = None,
                    damping: Any = 0.01, stiffness: Any = 1.0, q0: Any = 0.3,
                    bandwidth: float = 30.0, controller: Any = (10.0, 2.0)) -> ct.StateSpace:
    """The admittance loop opened at the admittance's ``tau_hat`` input, linearized.

    The diagram of :func:`contact_diagram` at rest at ``q = q_d = q0``
    (gravity held by the computed-torque controller), with the admittance's
    ``tau_hat`` input driven by a constant ``tau_in`` (zero) instead of the
    observer, linearized by :func:`~admittance.diagrams.linearize` from the
    input point ``tau_in.y`` to the observer's ``obs.tau_hat``: exact
    Jacobians of the real blocks, through their CasADi trace.  Closing the
    loop is ``tau_in = tau_hat`` (positive feedback: the sign of the policy
    is in the model).

    Parameters
    ----------
    K
        The policy gain the admittance realizes, ``(n, 2 n)``.
    w_o, model, damping, stiffness, q0, bandwidth, controller
        As in :func:`contact_diagram`.

    Returns
    -------
    control.StateSpace
        Inputs ``tau_in:y[j]``, outputs ``obs:tau_hat[j]``, states named by
        block (``robot.q[0]``, ..., ``obs.x[i]``, ``adm.x[i]``).

    Examples
    --------
    >>> L = admittance_loop(paper_K0(1), model=ArmModel(ArmParameters(
    ...     masses=[2.0], lengths=[0.2], com=[0.1], inertias=[0.027])))
    >>> L.input_labels, L.output_labels, L.state_labels[:2]
    (['tau_in:y[0]'], ['obs:tau_hat[0]'], ['robot.q[0]', 'robot.qd[0]'])
    >>> round(gain_margin(L), 2)
    22.18
    """
    model = ArmModel(ArmParameters.table1()) if model is None else model
    n = model.n
    q0 = np.broadcast_to(np.asarray(q0, dtype=float), (n,))
    K = np.asarray(K, dtype=float)
    d = _arm_in_contact("admittance_loop", model, w_o, K, q0, np.zeros(n), 1.0, damping,
                        stiffness, bandwidth, controller)
    d.add(Constant(np.zeros(n), name="tau_in"))
    d.connect("tau_in.y", "adm.tau_hat")
    return linearize(d, "tau_in.y", "obs.tau_hat")


def gain_margin(loop: ct.StateSpace, *, k_max: float = 1e4, rtol: float = 1e-6) -> float:
    """The factor by which the loop gain can grow before ``tau_in = k tau_hat`` goes unstable.

    A gain sweep on the closed loop ``A + k B (I - k D)^-1 C`` (every input
    scaled by the same ``k``, so it is the MIMO margin along that
    direction): the smallest ``k > 1`` at which an eigenvalue reaches the
    imaginary axis, found on a logarithmic grid and refined by bisection.

    Raises
    ------
    ValueError
        The loop is unstable at ``k = 1`` already.

    Returns
    -------
    float
        The margin, or ``inf`` if the loop is stable up to ``k_max``.
    """
    A, B, C, D = (np.asarray(M, dtype=float) for M in (loop.A, loop.B, loop.C, loop.D))
    I = np.eye(D.shape[0])

    def growth(k: float) -> float:
        closed = A + k * B @ np.linalg.solve(I - k * D, C)
        return float(np.max(np.linalg.eigvals(closed).real))

    if growth(1.0) >= 0:
        raise ValueError(f"the loop is unstable as it is (largest real part of a closed-loop "
                         f"eigenvalue {growth(1.0):.6g} >= 0): no gain margin")
    grid = np.geomspace(1.0, k_max, 400)
    unstable = [k for k in grid[1:] if growth(k) >= 0]
    if not unstable:
        return float("inf")
    hi = unstable[0]
    lo = grid[np.searchsorted(grid, hi) - 1]
    while hi - lo > rtol * lo:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if growth(mid) < 0 else (lo, mid)
    return float(0.5 * (lo + hi))
