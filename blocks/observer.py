"""Generalized-momentum observer of the interaction torque (paper eqs. 10-23;
:doc:`/paper`, sections 1 and 6).

With ``p = M(q) qd`` (eq. 10) and ``Mdot = C + C^T`` (eq. 13), the dynamics
(eq. 4) ``M qdd + C qd + G + tau_ext = tau`` become (eqs. 14, 16, 17)::

    p' = u - tau_ext,     u = tau + C(q, qd)^T qd - G(q),

which needs no joint acceleration.  Modelling the unknown torque as
``tau_ext' = A_tau tau_ext + w`` (eq. 15, usually ``A_tau = 0``) gives the
linear system (eq. 18) ``x = [p; tau_ext]``, ``x' = A_c x + B_c u + w``,
``y = C_c x + v`` with ``A_c = [[0, -I], [0, A_tau]]``, ``B_c = [I; 0]``,
``C_c = [I, 0]``, and the observer (eq. 19)::

    p_hat'   = u - tau_hat + L1 (p - p_hat)
    tau_hat' = A_tau tau_hat + L2 (p - p_hat),       L = [L1; L2],

whose gain is the steady-state Kalman-Bucy gain ``L = P C_c^T R_c^-1`` of the
filter ARE (eqs. 20-22) with ``Q_c = diag(0, Q_tau)``: :func:`observer_gain`.

Sign: ``tau_ext`` is the torque the robot spends on the environment (eq. 4),
so ``tau_hat`` estimates that load; the environment's torque on the robot is
``-tau_hat``.

Choosing the gain
-----------------
For ``A_tau = 0`` the filter ARE has a closed form per joint: with
``Q_tau / R_c = w_o^4``, ``L1 = sqrt(2) w_o`` and ``L2 = -w_o^2``, so the
error poles are those of ``s^2 + sqrt(2) w_o s + w_o^2``, a Butterworth
pair of natural frequency ``w_o`` (:func:`bandwidth_gain`,
:meth:`MomentumObserver.from_bandwidth`).  The true-to-estimate map is the
low-pass ``H(s) = -L2 / (s^2 + L1 s - L2)`` per joint
(:func:`observer_transfer`): a higher ``w_o`` lags less (the tracking error
of a torque changing at rate ``tau'`` is about ``L1 tau' / (-L2) =
sqrt(2) tau' / w_o``) but passes more measurement noise (the noise on ``p``
reaches ``tau_hat`` through ``L2 s / (s^2 + L1 s - L2)``, whose RMS response
to white noise grows as ``w_o^1.5``), and a fixed-step solver needs
``w_o dt`` well below 1.  The default, :data:`DEFAULT_BANDWIDTH` = 200
rad/s, follows a torque that changes over tens of milliseconds, and is
comfortable for RK4 at ``dt = 1e-3``.  Gains chosen by hand (the reference
loop's ``L1 = 50``, ``L2 = -2500``) go through :func:`gain_from_matrices`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np
from scipy.linalg import eigh

from .block import Continuous
from .errors import BlockError, as_block_error
from .robot import check_model, joint_vector
from .robot_model import ArmModel
from .validation import (
    finite_parameter,
    format_eigenvalues,
    positive_definite,
    positive_integer,
    positive_scalar,
    square_matrix,
)

__all__ = [
    "BANDWIDTH_RANGE",
    "DEFAULT_BANDWIDTH",
    "MomentumObserver",
    "ObserverGain",
    "bandwidth_gain",
    "gain_from_matrices",
    "observer_gain",
    "observer_matrices",
    "observer_transfer",
]

#: Default natural frequency ``w_o`` [rad/s] of the observer's error dynamics.
DEFAULT_BANDWIDTH = 200.0


#: Observer bandwidths ``w_o`` [rad/s] whose gain :func:`bandwidth_gain` computes
#: reliably: ``[sqrt(eps), 1/sqrt(eps)] = [1.49e-8, 6.71e7]`` (``eps`` the double
#: precision, 2.2e-16), i.e. ``Q_tau / R_c = w_o^4`` within ``[eps^2, 1/eps^2]``.  The
#: filter Riccati equation (21) mixes the entries of size 1 of ``A_c``, ``C_c`` with
#: ``Q_tau / R_c``; inside this range ``lqe`` returns ``L1 = sqrt(2) w_o``, ``L2 = -w_o^2``
#: to 1e-11 (measured), outside it the Schur solver loses the design (errors of 1e-9 at
#: 1e-9 rad/s) and then fails (from 1e10 rad/s; ``w_o^4`` overflows above 1e77).  Whether
#: a solver can integrate the observer is another matter: a fixed step ``dt`` needs
#: ``w_o dt <= 1`` for RK4, which the scenario pre-flight checks (the block does not
#: know ``dt``).
BANDWIDTH_RANGE = (float(np.sqrt(np.finfo(float).eps)),
                   float(1.0 / np.sqrt(np.finfo(float).eps)))


def _joint_count(n: Any) -> int:
    return positive_integer(n, "n", reason="the number of joints")


def _positive_definite(value: Any, n: int, what: str) -> np.ndarray:
    return positive_definite(value, n, what, reason="a covariance; a zero entry means that "
                             "joint's estimate never moves")


def _design_range(Q_tau: np.ndarray, R_c: np.ndarray) -> None:
    """Refuse ``Q_tau / R_c`` (the generalized eigenvalues) outside ``BANDWIDTH_RANGE ** 4``."""
    sq, sr = float(np.max(np.abs(Q_tau))), float(np.max(np.abs(R_c)))
    ratio = eigh(Q_tau / sq, R_c / sr, eigvals_only=True) * (sq / sr)
    lo, hi = (w**4 for w in BANDWIDTH_RANGE)
    if not (np.all(np.isfinite(ratio)) and ratio.min() >= lo and ratio.max() <= hi):
        raise ValueError(
            f"Q_tau / R_c (the eigenvalues of R_c^-1 Q_tau: {ratio.tolist()}) must lie within "
            f"[eps^2, 1/eps^2] = [{lo:.3g}, {hi:.3g}], i.e. an observer bandwidth (Q_tau / "
            f"R_c)^(1/4) within [{BANDWIDTH_RANGE[0]:.3g}, {BANDWIDTH_RANGE[1]:.3g}] rad/s: "
            "beyond it the filter Riccati equation (21) mixes entries of size 1 and "
            "Q_tau / R_c beyond double precision, and its solution loses the design")


def _finite_eigenvalues(M: np.ndarray, what: str) -> np.ndarray:
    with np.errstate(all="ignore"):
        eig = np.linalg.eigvals(M)
    if not np.all(np.isfinite(eig)):
        raise ValueError(f"the eigenvalues of {what} are not finite (entries up to "
                         f"{float(np.max(np.abs(M))):.3g}): use gains and a torque model of a "
                         f"size double precision can hold, e.g. bandwidth_gain(n, w_o) with w_o "
                         f"<= {BANDWIDTH_RANGE[1]:.3g} rad/s")
    return eig


def _torque_model(A_tau: Any, n: int) -> np.ndarray:
    if A_tau is None:
        return np.zeros((n, n))
    arr = square_matrix(A_tau, n, "A_tau")
    eig = _finite_eigenvalues(arr, "A_tau") if np.any(arr) else np.zeros(0)
    if np.any(eig.real >= 0.0):
        raise ValueError(f"A_tau must be zero (a constant-torque model) or Hurwitz, e.g. a "
                         f"negative diagonal (eq. 15), but its eigenvalues are "
                         f"{format_eigenvalues(eig)}")
    if np.any(np.abs(eig) > BANDWIDTH_RANGE[1]):
        raise ValueError(f"A_tau has the eigenvalues {format_eigenvalues(eig)}: its rates "
                         f"must be at most 1/sqrt(eps) = {BANDWIDTH_RANGE[1]:.3g} 1/s in size, "
                         "the range of observer rates the filter Riccati equation (21) is "
                         "solved reliably in (BANDWIDTH_RANGE)")
    return arr


def observer_matrices(n: int, A_tau: Any = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``A_c``, ``B_c``, ``C_c`` of eq. (18) for ``n`` joints.

    Examples
    --------
    >>> A_c, B_c, C_c = observer_matrices(1)
    >>> A_c, B_c.ravel(), C_c.ravel()
    (array([[ 0., -1.],
           [ 0.,  0.]]), array([1., 0.]), array([1., 0.]))
    """
    n = _joint_count(n)
    A_tau = _torque_model(A_tau, n)
    I, Z = np.eye(n), np.zeros((n, n))
    return np.block([[Z, -I], [Z, A_tau]]), np.vstack([I, Z]), np.hstack([I, Z])


@dataclass(frozen=True)
class ObserverGain:
    """An observer gain ``L = [L1; L2]`` and what it implies.

    Attributes
    ----------
    L : numpy.ndarray
        ``(2n, n)``.
    L1, L2 : numpy.ndarray
        Its blocks, ``n x n`` (``L2`` is negative for a stable observer).
    eigenvalues : numpy.ndarray
        Eigenvalues of the error dynamics ``A_c - L C_c``, sorted by real part.
    A_tau : numpy.ndarray
        The torque model of eq. (15), ``n x n``.
    P, Q_c, R_c : numpy.ndarray or None
        Filter ARE solution and covariances (``None`` for a gain given directly).
    """

    L: np.ndarray
    L1: np.ndarray
    L2: np.ndarray
    eigenvalues: np.ndarray
    A_tau: np.ndarray
    P: np.ndarray | None = None
    Q_c: np.ndarray | None = None
    R_c: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.L1.shape[0]

    @property
    def error_matrix(self) -> np.ndarray:
        """``A_c - L C_c``: the estimation error obeys ``e' = (A_c - L C_c) e`` (noise-free,
        with a torque that follows the model of eq. 15)."""
        A_c, _, C_c = observer_matrices(self.n, self.A_tau)
        return A_c - self.L @ C_c

    @property
    def decay_rate(self) -> float:
        """Slowest decay rate of the error, ``-max Re(eigenvalues)`` [1/s]."""
        return float(-np.max(self.eigenvalues.real))


def _gain(L: np.ndarray, A_tau: np.ndarray, **extra: Any) -> ObserverGain:
    n = A_tau.shape[0]
    A_c, _, C_c = observer_matrices(n, A_tau)
    eig = np.sort_complex(_finite_eigenvalues(A_c - L @ C_c, "the observer error dynamics "
                                              "A_c - L C_c (gains L1, L2, A_tau)"))
    if np.any(eig.real >= 0.0):
        raise ValueError(f"the observer error dynamics A_c - L C_c are not stable: eigenvalues "
                         f"{format_eigenvalues(eig)}; a stable gain has L1 > 0 and L2 < 0 "
                         "(e.g. L1 = sqrt(2) w_o, L2 = -w_o^2)")
    return ObserverGain(L, L[:n].copy(), L[n:].copy(), eig, A_tau, **extra)


def observer_gain(n: int, Q_tau: Any, R_c: Any, A_tau: Any = None) -> ObserverGain:
    """Steady-state Kalman-Bucy gain of eqs. (20)-(22) with python-control's ``lqe``.

    Parameters
    ----------
    n
        Number of joints.
    Q_tau
        Covariance of the torque model's noise ``w_tau`` (eq. 15), symmetric
        positive definite: a scalar (``Q_tau * I``), a vector (a diagonal) or ``n x n``.
    R_c
        Covariance of the momentum measurement noise ``v`` (eq. 18), symmetric
        positive definite, same forms.
    A_tau
        Torque model (eq. 15): ``None``/zero (the usual choice) or Hurwitz,
        e.g. a negative diagonal.

    Returns
    -------
    ObserverGain
        With ``P``, ``Q_c = diag(0, Q_tau)`` and ``R_c`` set.

    Raises
    ------
    ValueError
        ``Q_tau`` or ``R_c`` not symmetric positive definite, ``A_tau`` neither
        zero nor Hurwitz, wrong shapes.

    Examples
    --------
    With ``Q_tau / R_c = w_o^4`` the gain is ``L1 = sqrt(2) w_o``, ``L2 = -w_o^2``:

    >>> g = observer_gain(1, 100.0**4, 1.0)
    >>> g.L1.round(6), g.L2.round(6)
    (array([[141.421356]]), array([[-10000.]]))
    """
    n = _joint_count(n)
    Q_tau = _positive_definite(Q_tau, n, "Q_tau")
    R_c = _positive_definite(R_c, n, "R_c")
    A_tau = _torque_model(A_tau, n)
    _design_range(Q_tau, R_c)
    A_c, _, C_c = observer_matrices(n, A_tau)
    rank = np.linalg.matrix_rank(ct.obsv(A_c, C_c))
    if rank < 2 * n:  # cannot happen with C_c = [I, 0]; kept as the paper's stated check
        raise ValueError(f"(A_c, C_c) is not observable: rank {rank} of {2 * n}")
    Q_c = np.block([[np.zeros((n, n)), np.zeros((n, n))], [np.zeros((n, n)), Q_tau]])
    try:
        L, P, _ = ct.lqe(A_c, np.eye(2 * n), C_c, Q_c, R_c)
    except (np.linalg.LinAlgError, ValueError, ArithmeticError, ct.ControlArgument) as exc:
        raise ValueError(f"the filter Riccati equation (21) has no stabilizing solution for "
                         f"Q_tau = {Q_tau.tolist()}, R_c = {R_c.tolist()}: {exc}") from exc
    return _gain(np.asarray(L, dtype=float), A_tau, P=np.asarray(P, dtype=float), Q_c=Q_c,
                 R_c=R_c)


def bandwidth_gain(n: int, w_o: float = DEFAULT_BANDWIDTH, A_tau: Any = None) -> ObserverGain:
    """:func:`observer_gain` with ``Q_tau = w_o^4 I``, ``R_c = I``: error poles at
    ``w_o`` (Butterworth when ``A_tau = 0``).

    Raises
    ------
    ValueError
        ``w_o`` not a finite positive number, or outside :data:`BANDWIDTH_RANGE`
        (``[1.49e-8, 6.71e7]`` rad/s), where the Riccati design is not reliable.

    Examples
    --------
    >>> g = bandwidth_gain(2, 50.0)
    >>> np.diag(g.L1).round(4), np.diag(g.L2).round(4), round(g.decay_rate, 4)
    (array([70.7107, 70.7107]), array([-2500., -2500.]), 35.3553)
    """
    w_o = positive_scalar(w_o, "w_o", unit="rad/s")
    lo, hi = BANDWIDTH_RANGE
    if not lo <= w_o <= hi:
        raise ValueError(f"w_o = {w_o!r} rad/s is outside [sqrt(eps), 1/sqrt(eps)] = "
                         f"[{lo:.3g}, {hi:.3g}] rad/s, the bandwidths whose gain the filter "
                         f"Riccati equation (21) gives reliably (Q_tau / R_c = w_o^4 = "
                         f"{w_o:.3g}^4 must lie within [eps^2, 1/eps^2]); a fixed-step solver "
                         f"would need dt below about {1.0 / w_o:.3g} s for it anyway")
    return observer_gain(n, w_o**4, 1.0, A_tau)


def gain_from_matrices(L1: Any, L2: Any, A_tau: Any = None, *, n: int | None = None
                       ) -> ObserverGain:
    """An :class:`ObserverGain` from gains chosen by hand.

    Parameters
    ----------
    L1, L2
        Scalars (times ``I``), vectors (diagonals) or ``n x n`` matrices.
    A_tau
        Torque model, as in :func:`observer_gain`.
    n
        Number of joints; inferred from the shapes (1 when all are scalars).

    Raises
    ------
    ValueError
        The error dynamics ``A_c - L C_c`` are not stable, or bad shapes.

    Examples
    --------
    The gains of the project's reference loop (error poles of ``s^2 + 50 s + 2500``):

    >>> g = gain_from_matrices(50.0, -2500.0, n=2)
    >>> g.eigenvalues.round(3)[:2]
    array([-25.-43.301j, -25.-43.301j])
    """
    sizes = {np.shape(v)[0] for v in (L1, L2, A_tau) if v is not None and np.ndim(v) >= 1}
    if n is not None:
        sizes.add(_joint_count(n))
    if len(sizes) > 1:
        raise ValueError(f"L1, L2, A_tau and n imply different numbers of joints: {sorted(sizes)}")
    n = sizes.pop() if sizes else 1
    L = np.vstack([square_matrix(L1, n, "L1"), square_matrix(L2, n, "L2")])
    return _gain(L, _torque_model(A_tau, n))


def observer_transfer(gain: ObserverGain, joint: int | None = None) -> Any:
    """The observer's true-to-estimate map ``tau_ext -> tau_hat`` (zero initial error).

    From ``p' = u - tau_ext`` and the observer equations, the momentum error
    ``e = p - p_hat`` and ``tau_hat`` obey ``e' = -L1 e + tau_hat - tau_ext``,
    ``tau_hat' = L2 e + A_tau tau_hat``: a linear filter of the true torque
    whatever the arm does, when the observer's model is the plant's.  For
    ``A_tau = 0`` it is ``H(s) = -L2 / (s^2 + L1 s - L2)`` per joint.

    Parameters
    ----------
    gain
        The observer gain.
    joint
        ``None``: the ``n``-input, ``n``-output :class:`control.StateSpace`.
        An index: that joint's SISO :class:`control.TransferFunction` (the gain
        must be decoupled: diagonal ``L1``, ``L2``, ``A_tau``).

    Examples
    --------
    >>> H = observer_transfer(gain_from_matrices(50.0, -2500.0), joint=0)
    >>> H.num[0][0].tolist(), H.den[0][0].tolist()
    ([2500.0], [1.0, 50.0, 2500.0])
    >>> float(abs(H(0.0)))                    # a constant torque is estimated exactly
    1.0
    """
    if not isinstance(gain, ObserverGain):
        raise TypeError(f"gain must be an ObserverGain, got {type(gain).__name__}")
    n = gain.n
    if joint is not None:
        if not (isinstance(joint, (int, np.integer)) and 0 <= joint < n):
            raise ValueError(f"joint = {joint!r} must be an index in [0, {n})")
        for what, M in (("L1", gain.L1), ("L2", gain.L2), ("A_tau", gain.A_tau)):
            if np.any(M - np.diag(np.diag(M))):
                raise ValueError(f"{what} is not diagonal, so the joints are coupled: use "
                                 "observer_transfer(gain) for the MIMO state space")
        l1, l2, a = gain.L1[joint, joint], gain.L2[joint, joint], gain.A_tau[joint, joint]
        # (s - a)(s + l1) - l2 = s^2 + (l1 - a) s - (a l1 + l2)
        return ct.tf([-l2], [1.0, l1 - a, -(a * l1 + l2)])
    I, Z = np.eye(n), np.zeros((n, n))
    A = np.block([[-gain.L1, I], [gain.L2, gain.A_tau]])
    B = np.vstack([-I, Z])
    C = np.hstack([Z, I])
    return ct.ss(A, B, C, np.zeros((n, n)), inputs=[f"tau_ext[{i}]" for i in range(n)],
                 outputs=[f"tau_hat[{i}]" for i in range(n)], name="observer")


class MomentumObserver(Continuous):
    """Generalized-momentum observer of the interaction torque (eqs. 17-23).

    State ``[p_hat; tau_hat]`` (``2n``)::

        p_hat'   = u - tau_hat + L1 (M(q) qd - p_hat),    u = tau + C(q, qd)^T qd - G(q)
        tau_hat' = A_tau tau_hat + L2 (M(q) qd - p_hat)

    Parameters
    ----------
    model : ArmModel, optional
        The *nominal* arm model (default: Table I arm).  When it equals the
        plant, the estimate is the true torque filtered by
        :func:`observer_transfer`.
    gain : ObserverGain, optional
        From :func:`observer_gain`, :func:`bandwidth_gain` or
        :func:`gain_from_matrices`; default ``bandwidth_gain(n,
        DEFAULT_BANDWIDTH)`` (``L1 = 283``, ``L2 = -40000``).
    p0, tau0 : array_like, optional
        Initial estimates (default zero; ``p0 = M(q0) qd0`` removes the start-up
        transient of the momentum error).
    name : str, optional
        Block name (default ``"momentumobserver"``).

    Notes
    -----
    Inputs (shape ``(n,)``): ``tau`` [N m] the actuator torque, ``q`` [rad],
    ``qd`` [rad/s] the measured joint state.  Outputs (shape ``(n,)``, both
    functions of the state only, ``feedthrough=()``): ``tau_hat`` [N m] the
    estimate of ``tau_ext`` (the load of eq. 4) and ``p_hat`` [kg m^2/s].
    Parameters ``model``, ``L1``, ``L2``, ``A_tau`` (may be overridden in
    :func:`~admittance.diagrams.simulate`).  With ``xp`` numpy the block uses
    the model's fast numeric wrappers, otherwise ``model.functions`` (CasADi),
    so it can be traced.  The attribute ``gain`` is the
    :class:`ObserverGain` given at construction; overriding ``L1`` or ``L2``
    in a simulation does not change it.

    Examples
    --------
    At rest with gravity held by ``tau``, a wrong estimate is pulled back:

    >>> import numpy as np
    >>> from admittance.blocks import ArmModel, ArmParameters, evaluate_block
    >>> model = ArmModel(ArmParameters.table1())
    >>> obs = MomentumObserver(model, gain_from_matrices(50.0, -2500.0, n=2))
    >>> ev = evaluate_block(obs, inputs={"tau": model.G([0.0, 0.0]), "q": [0.0, 0.0],
    ...                                  "qd": [0.0, 0.0]}, state=[0.01, 0.0, 0.0, 0.0])
    >>> ev.derivative                   # [-L1 * 0.01, 0, -L2 * 0.01, 0]
    array([-0.5,  0. , 25. ,  0. ])
    """

    def __init__(self, model: ArmModel | None = None, gain: ObserverGain | None = None, *,
                 p0: Any = 0.0, tau0: Any = 0.0, name: str | None = None):
        super().__init__(name)
        model = check_model(model, self.name)
        n = self._n = model.n
        if gain is None:
            gain = bandwidth_gain(n, DEFAULT_BANDWIDTH)
        if not isinstance(gain, ObserverGain):
            raise BlockError(f"parameter 'gain' must be an ObserverGain (observer_gain, "
                             f"bandwidth_gain, gain_from_matrices), got {type(gain).__name__}",
                             block=self.name)
        if gain.n != n:
            raise BlockError(f"parameter 'gain' is for {gain.n} joints but the model has {n}",
                             block=self.name)
        for what in ("L1", "L2", "A_tau"):  # an ObserverGain written by hand may hold NaN
            finite_parameter(getattr(gain, what), f"gain.{what}", self.name)
        self.gain = gain
        p0 = joint_vector(p0, n, "p0", self.name)
        tau0 = joint_vector(tau0, n, "tau0", self.name)
        self.add_input("tau", n, unit="N m", description="actuator torque")
        self.add_input("q", n, unit="rad", description="measured joint angles")
        self.add_input("qd", n, unit="rad/s", description="measured joint velocities")
        self.add_output("tau_hat", n, unit="N m", feedthrough=(),
                        description="estimate of tau_ext (the load of eq. 4)")
        self.add_output("p_hat", n, unit="kg m^2/s", feedthrough=(),
                        description="estimate of the generalized momentum M(q) qd")
        self.add_parameter("model", model)
        self.add_parameter("L1", gain.L1.copy())
        self.add_parameter("L2", gain.L2.copy())
        self.add_parameter("A_tau", gain.A_tau.copy())
        self.declare_state(2 * n, np.concatenate((p0, tau0)))

    @classmethod
    def from_bandwidth(cls, w_o: float, model: ArmModel | None = None, *, A_tau: Any = None,
                       p0: Any = 0.0, tau0: Any = 0.0,
                       name: str | None = None) -> MomentumObserver:
        """An observer with the ``lqe`` gain of natural frequency ``w_o`` [rad/s]
        (:func:`bandwidth_gain`: ``L1 = sqrt(2) w_o``, ``L2 = -w_o^2`` for ``A_tau = 0``)."""
        model = check_model(model, name or "momentumobserver")
        with as_block_error(name or "momentumobserver"):
            gain = bandwidth_gain(model.n, w_o, A_tau)
        return cls(model, gain, p0=p0, tau0=tau0, name=name)

    @property
    def n(self) -> int:
        """Number of joints."""
        return self._n

    def check_parameter(self, name: str, value: Any) -> Any:
        """Overrides keep the model's number of joints (see :meth:`Block.check_parameter`)."""
        if name == "model":
            model = check_model(value, self.name)
            if model.n != self._n:
                raise BlockError(f"parameter 'model' has {model.n} joints; the block was built "
                                 f"for {self._n}", block=self.name)
            return model
        return super().check_parameter(name, value)

    def output(self, t, x, u, p, xp):
        n = self._n
        return x[n:], x[:n]

    def derivative(self, t, x, u, p, xp):
        n = self._n
        p_hat, tau_hat = x[:n], x[n:]
        tau, q, qd = u
        m = p.model.on(xp)
        r = m.M(q) @ qd - p_hat  # momentum innovation y - y_hat
        drive = tau + m.Ct_qd(q, qd) - m.G(q)  # eq. (17): C^T qd, without forming C
        return xp.concatenate((drive - tau_hat + p.L1 @ r, p.A_tau @ tau_hat + p.L2 @ r))
