"""Admittance models: the reference trajectory ``q_r`` from ``q_d`` and the estimated torque.

Sign convention (:doc:`/paper`, section 1): ``tau_hat`` estimates the
``tau_ext`` of eq. (4), the torque the robot *spends on* the environment (a
load, the output of the momentum observer), and ``u = -tau_hat`` is the
torque the environment applies to the robot, the input of the ADP
problem.  Pressing into the environment raises ``tau_hat`` and makes every
model here yield (``q_r`` moves back from ``q_d``).

Every model here is a second-order system for the deviation
``delta = q_r - q_d`` in joint space, so that ``q_r``, ``qd_r`` and ``qdd_r``
are continuous and exact derivatives of each other (the inner loop needs
all three) and ``q_r = q_d`` exactly when there is no contact::

    q_r = q_d + delta,   qd_r = qd_d + delta',   qdd_r = qdd_d + delta''

* :class:`Admittance` -- the mass-damping-stiffness model of eq. (7) in
  joint space, ``M_d delta'' + C_d delta' + G_d delta = -tau_hat``; its
  :meth:`Admittance.stiffness_only` constructor is the stiffness model of
  eq. (8), ``G_d delta = -tau_hat``, behind a critically damped filter.
* :class:`PolicyAdmittance` -- the admittance whose static relation is a
  policy ``u = -K xi`` (eq. 40, read as in :doc:`/paper`, section 1), with ``K`` an input
  port that the ADP learner drives.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .block import Continuous
from .errors import BlockError
from .namespaces import SameInputs
from .validation import (
    finite_parameter,
    joint_count,
    policy_gain,
    positive_definite,
    positive_scalar,
)

__all__ = ["Admittance", "PolicyAdmittance"]

#: Largest filter bandwidth [rad/s] whose square is a finite float.
_MAX_RATE = float(np.sqrt(np.finfo(float).max))


def _square(value: Any, n: int | None, what: str, block: str) -> np.ndarray:
    """A scalar (``value * I``), a vector (diagonal) or an ``n x n`` matrix, finite."""
    arr = finite_parameter(value, what, block, "a real scalar, vector or matrix")
    if arr.ndim == 0:
        return arr * np.eye(2 if n is None else n)
    if arr.ndim == 1 and (n is None or arr.shape == (n,)):
        return np.diag(arr)
    if arr.ndim == 2 and arr.shape[0] == arr.shape[1] and (n is None or arr.shape[0] == n):
        return arr.copy()
    want = "a scalar, a vector or a square matrix" if n is None else \
        f"a scalar, ({n},) or ({n}, {n})"
    raise BlockError(f"parameter '{what}' has shape {arr.shape}, expected {want}", block=block)


def _solve_or_nan(A: Any, b: Any, xp: Any) -> Any:
    """``A^-1 b``; for a singular ``A`` non-finite values, as CasADi gives, where numpy
    would raise: a singular *learned* ``K1`` (an input) is then reported by the engine's
    finiteness check, naming the block and the port ``qdd_r``."""
    if xp is not np:  # CasADi's solve never raises
        return xp.linalg.solve(A, b)
    try:
        return np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        return np.full(np.shape(b), np.nan)


class _DeviationModel(Continuous, abstract=True):
    """Ports and outputs shared by the models: state ``(delta, delta')``, shape ``(2 n,)``."""

    def _ports(self, n: int) -> None:
        self._n = n
        self.add_input("q_d", n, unit="rad", description="desired joint angles")
        self.add_input("qd_d", n, unit="rad/s", description="desired joint velocities")
        self.add_input("qdd_d", n, unit="rad/s^2", description="desired joint accelerations")
        self.add_input("tau_hat", n, unit="N m",
                       description="estimated torque spent on the environment (eq. 4 sign)")
        self.add_output("q_r", n, unit="rad", description="reference joint angles",
                        feedthrough=("q_d",))
        self.add_output("qd_r", n, unit="rad/s", description="reference joint velocities",
                        feedthrough=("qd_d",))
        self.add_output("qdd_r", n, unit="rad/s^2",
                        description="reference joint accelerations")
        self.declare_state(2 * n, 0.0)

    @property
    def n(self) -> int:
        """Number of joints."""
        return self._n

    def _accel(self, t, delta, rate, u, p, xp):  # pragma: no cover - subclasses define it
        raise NotImplementedError

    # One function per output: q_r and qd_r feed through from q_d and qd_d only, so a
    # loop through them has the engine compute them before tau_hat exists; computing
    # them alone never hands _accel (a linear solve) inputs not yet evaluated.
    def output_q_r(self, t, x, u, p, xp):
        return u[0] + x[: self._n]

    def output_qd_r(self, t, x, u, p, xp):
        return u[1] + x[self._n:]

    def output_qdd_r(self, t, x, u, p, xp):
        n = self._n
        return u[2] + self._accel(t, x[:n], x[n:], u, p, xp)

    def derivative(self, t, x, u, p, xp):
        n = self._n
        delta, rate = x[:n], x[n:]
        return xp.concatenate((rate, self._accel(t, delta, rate, u, p, xp)))


class Admittance(_DeviationModel):
    """Mass-damping-stiffness admittance in joint space (paper eq. 7 with ``J = I``)::

        M_d (qdd_r - qdd_d) + C_d (qd_r - qd_d) + G_d (q_r - q_d) = -tau_hat

    Parameters
    ----------
    mass, damping, stiffness : float or array_like
        ``M_d`` [kg m^2], ``C_d`` [N m s/rad], ``G_d`` [N m/rad]: scalars
        (times ``I``), vectors of ``n`` (diagonal) or ``n x n`` matrices.
        ``M_d`` must be invertible and the model stable (every eigenvalue of
        ``[[0, I], [-M_d^-1 G_d, -M_d^-1 C_d]]`` in the open left half plane)
        and passive (``M_d`` symmetric positive definite, ``C_d`` with a
        positive semidefinite symmetric part, ``G_d`` symmetric positive
        semidefinite).
    n : int, optional
        Number of joints; by default implied by the parameters' shapes, or 2.
    initial : array_like, optional
        Initial ``(q_r - q_d, qd_r - qd_d)``, shape ``(2 n,)`` (default zeros).
    name : str, optional
        Block name.

    Notes
    -----
    Inputs ``q_d``, ``qd_d``, ``qdd_d`` (the desired trajectory) and
    ``tau_hat`` (the estimated load, e.g. ``MomentumObserver.tau_hat``);
    outputs ``q_r``, ``qd_r``, ``qdd_r``, all of shape ``(n,)``.  ``q_r``
    feeds through only from ``q_d`` and ``qd_r`` only from ``qd_d``; ``qdd_r``
    from every input.  The state is ``(delta, delta')`` with
    ``delta = q_r - q_d``.  The paper's Cartesian form maps ``delta`` through
    ``J(q)``; this block is the joint-space one.

    Raises
    ------
    BlockError
        Shapes that are not a scalar, ``(n,)`` or ``(n, n)``, non-finite
        entries, a singular ``M_d``, an unstable model, or an active one: ``M_d``
        must be symmetric positive definite, ``G_d`` symmetric positive
        semidefinite and ``C_d``'s symmetric part positive semidefinite (the
        same rates with every coefficient negated are stable but push into the
        environment).

    Examples
    --------
    A constant load of 0.2 N m on the first joint: the reference starts to
    yield with the acceleration ``-M_d^-1 tau_hat`` and settles at
    ``-G_d^-1 tau_hat``.

    >>> from admittance.blocks import evaluate_block
    >>> from admittance.blocks.admittance import Admittance
    >>> adm = Admittance(mass=0.1, damping=2.0, stiffness=4.0)
    >>> zero = [0.0, 0.0]
    >>> ev = evaluate_block(adm, inputs={"q_d": [0.5, 0.0], "qd_d": zero, "qdd_d": zero,
    ...                                  "tau_hat": [0.2, 0.1]})
    >>> ev["q_r"], ev["qdd_r"]
    (array([0.5, 0. ]), array([-2., -1.]))
    >>> adm.static_deflection([0.2, 0.1])
    array([-0.05 , -0.025])
    """

    def __init__(self, mass: Any, damping: Any, stiffness: Any, *, n: int | None = None,
                 initial: Any = None, name: str | None = None):
        super().__init__(name)
        block = self.name
        n = joint_count({"mass": mass, "damping": damping, "stiffness": stiffness}, n, block)
        self._ports(n)
        if initial is not None:
            self.declare_state(2 * n, finite_parameter(initial, "initial", block))
        for what, value in (("mass", mass), ("damping", damping), ("stiffness", stiffness)):
            self.add_parameter(what, _square(value, n, what, block))
        self._check_model(self.params["mass"], self.params["damping"],
                          self.params["stiffness"])

    @classmethod
    def stiffness_only(cls, stiffness: Any, bandwidth: float = 30.0, *, n: int | None = None,
                       name: str | None = None) -> Admittance:
        """The stiffness model of eq. (8), ``G_d (q_r - q_d) = -tau_hat``, filtered.

        The static law makes ``q_r`` jump with ``tau_hat`` and has no
        derivatives; this constructor puts it behind a critically damped
        second-order filter of natural frequency ``w = bandwidth``::

            delta'' = w^2 (delta_s - delta) - 2 w delta',   delta_s = -G_d^-1 tau_hat

        which is the model of eq. (7) with ``M_d = G_d / w^2`` and
        ``C_d = 2 G_d / w`` (every mode critically damped at ``w``).

        Parameters
        ----------
        stiffness : float or array_like
            ``G_d`` [N m/rad], invertible.
        bandwidth : float, optional
            ``w`` [rad/s], positive (default 30).
        n, name
            As for :class:`Admittance`.

        Examples
        --------
        >>> from admittance.blocks.admittance import Admittance
        >>> adm = Admittance.stiffness_only(2.0, bandwidth=10.0)
        >>> adm.params["mass"].tolist(), adm.params["damping"].tolist()
        ([[0.02, 0.0], [0.0, 0.02]], [[0.4, 0.0], [0.0, 0.4]])
        """
        block = name or cls.__name__.lower()
        w = positive_scalar(bandwidth, "bandwidth", block, unit="rad/s")
        G = finite_parameter(stiffness, "stiffness", block, "a real scalar, vector or matrix")
        with np.errstate(all="ignore"):  # a huge w: M_d = 0, refused below with w named
            M, C = G / w / w, 2.0 * G / w
        try:
            return cls(M, C, G, n=n, name=name)
        except BlockError as exc:
            inner = str(exc).removeprefix(f"block '{exc.block}': ")
            raise BlockError(f"stiffness_only with parameter 'stiffness' = {G.tolist()} and "
                             f"parameter 'bandwidth' = {w:g} rad/s (M_d = G_d / w^2 = "
                             f"{M.tolist()}, C_d = 2 G_d / w): {inner}", block=exc.block) from None

    def _check_model(self, M: np.ndarray, C: np.ndarray, G: np.ndarray) -> None:
        """Invertible ``M_d``, a stable model, and passive coefficients (in that order)."""
        n, block = M.shape[0], self.name
        if np.linalg.cond(M) > 1e12:
            raise BlockError(f"parameter 'mass' must be invertible, got {M.tolist()}",
                             block=block)
        with np.errstate(all="ignore"):
            companion = np.block([[np.zeros((n, n)), np.eye(n)],
                                  [-np.linalg.solve(M, G), -np.linalg.solve(M, C)]])
        if not np.all(np.isfinite(companion)):
            raise BlockError(f"M_d^-1 G_d and M_d^-1 C_d overflow (parameter 'mass' = "
                             f"{M.tolist()}, 'damping' = {C.tolist()}, 'stiffness' = "
                             f"{G.tolist()}): the model's rates must be finite floats",
                             block=block)
        growth = float(np.max(np.linalg.eigvals(companion).real))
        if growth >= 0:
            raise BlockError(f"the admittance model is not stable: an eigenvalue of "
                             f"[[0, I], [-M_d^-1 G_d, -M_d^-1 C_d]] has real part "
                             f"{growth:.6g} >= 0 (M_d, C_d, G_d are the parameters 'mass', "
                             f"'damping', 'stiffness': use positive definite ones)",
                             block=block)
        # the same rates with every coefficient negated are stable too, but push into the
        # environment: a virtual inertia, damper and spring are passive
        positive_definite(M, n, "mass", block, reason="M_d, a virtual inertia")
        positive_definite(C, n, "damping", block, semidefinite=True, symmetric=False,
                          floor=1.0, reason="C_d, a virtual damper dissipates")
        positive_definite(G, n, "stiffness", block, semidefinite=True, floor=1.0,
                          reason="G_d, a virtual spring: pressing on the environment makes "
                                 "q_r yield")

    def check_parameter(self, name: str, value: Any) -> Any:
        """Overrides of ``mass``, ``damping``, ``stiffness`` follow the constructor's rules
        (a scalar is ``value * I``); the model's stability is not re-checked here."""
        if name in ("mass", "damping", "stiffness"):
            return _square(value, self._n, name, self.name)
        return super().check_parameter(name, value)

    def static_deflection(self, tau_hat: Any) -> np.ndarray:
        """``q_r - q_d`` at rest under a constant load: ``-G_d^-1 tau_hat``."""
        return -np.linalg.solve(self.params["stiffness"], np.asarray(tau_hat, dtype=float))

    def _accel(self, t, delta, rate, u, p, xp):
        tau_hat = u[3]
        return xp.linalg.solve(p.mass, -tau_hat - p.damping @ rate - p.stiffness @ delta)


class PolicyAdmittance(_DeviationModel):
    """The admittance whose static relation is the policy ``u = -K xi`` (eqs. 38, 40).

    With ``u = -tau_hat`` the torque the environment applies to the robot,
    ``xi = [q - q0; q_d - q0]`` and ``K = [K1, K2]`` (two ``n x n`` blocks),
    the reference ``q_r`` is the position at which a robot that tracks it
    (``q = q_r``) feels exactly the policy's torque:

    ::

        -tau_hat = u = -K1 (q_r - q0) - K2 (q_d - q0) + phi
        =>  q_r = q0 + K1^-1 (tau_hat + phi - K2 (q_d - q0))
        =>  delta_s = q_r - q_d = K1^-1 (tau_hat + phi - (K1 + K2) (q_d - q0))

    ``phi`` is the exploration input of the behaviour policy
    ``u = -K0 xi + phi`` (zero by default).  For the scalar environment
    ``K = R^-1 B^T P = -[P11, P12] / (R C_E)``, so the relation reads
    ``u = (P11 q~ + P12 q~_d) / (R C_E)``: eq. (40) with its factor ``B`` restored
    (:doc:`/paper`, section 1).

    The static law cannot be realized as it stands (``q_r`` would jump with
    ``tau_hat`` and have no derivatives, and the loop through the
    environment's damping would have a gain that grows with frequency), so
    the block follows it through a critically damped second-order filter of
    natural frequency ``w``::

        delta'' = w^2 (delta_s - delta) - 2 w delta'

    i.e. the admittance of eq. (7) with ``G_d = -K1``, ``C_d = -2 K1 / w``,
    ``M_d = -K1 / w^2`` and the force ``-tau_hat - phi + (K1 + K2) q~_d``.
    At rest it reproduces the policy exactly.  With ``K = [-G_d, G_d]`` it
    is eq. (8) filtered, ``G_d (q_r - q_d) = -tau_hat`` (then ``q0`` drops
    out).

    Parameters
    ----------
    K0 : array_like
        The initial policy gain, shape ``(n, 2 n)``: the default of the ``K``
        input (the paper's ``[-1, 0.1]`` for one joint).  ``K1`` must be
        invertible; a compliant policy has ``-K1`` positive definite.
    q0 : float or array_like
        The environment's rest position [rad], scalar or ``(n,)``: the origin
        of ``xi``.
    bandwidth : float, optional
        ``w`` [rad/s] (default 30).  The loop policy -> reference -> inner
        loop -> environment -> observer has a gain of about
        ``|C_E w / K1|`` near ``w``; see the tests for its gain margin.
    name : str, optional
        Block name.

    Notes
    -----
    Inputs: ``q_d``, ``qd_d``, ``qdd_d``, ``tau_hat`` (shape ``(n,)``), ``K``
    (shape ``(n, 2 n)``, default ``K0``; wire ``ADPLearner.K`` here to switch
    online) and ``phi`` (shape ``(n,)``, default zero).  Outputs ``q_r``,
    ``qd_r``, ``qdd_r``.  A change of ``K`` moves ``delta_s``; the filter
    keeps ``q_r`` and ``qd_r`` continuous.

    Examples
    --------
    The policy ``K*`` for ``Q = R = 1`` (:doc:`/paper`, section 4) against the
    environment ``G_E = 1`` at rest at ``q0 = 0.3``, with ``q_d = 0.5``: the
    arm settles where the spring's torque ``G_E q~`` is the policy's,
    ``q~ = K2 q~_d / (G_E - K1)``, and there the reference does not move.

    >>> import numpy as np
    >>> from admittance.blocks import evaluate_block
    >>> from admittance.blocks.admittance import PolicyAdmittance
    >>> K = np.array([[-0.414214, 0.702142]])
    >>> adm = PolicyAdmittance(K, q0=0.3)
    >>> q_d = np.array([0.5])
    >>> tau_hat = 1.0 * (K[0, 1] * 0.2 / (1.0 - K[0, 0]))     # G_E q~ at rest
    >>> q_r = adm.static_reference(K, q_d, tau_hat=[tau_hat])
    >>> q_r.round(6)
    array([0.399298])
    >>> ev = evaluate_block(adm, inputs={"q_d": q_d, "qd_d": [0.0], "qdd_d": [0.0],
    ...                                  "tau_hat": [tau_hat]}, state=[q_r[0] - 0.5, 0.0])
    >>> bool(abs(ev["qdd_r"][0]) < 1e-9)
    True
    """

    def __init__(self, K0: Any, q0: Any, bandwidth: float = 30.0, *,
                 name: str | None = None):
        super().__init__(name)
        block = self.name
        K0 = policy_gain(K0, block=block)
        n = K0.shape[0]
        if np.linalg.cond(K0[:, :n]) > 1e12:
            raise BlockError(f"parameter 'K0': its first block K1 = {K0[:, :n].tolist()} must "
                             "be invertible (the reference is K1^-1 (...))", block=block)
        q0 = finite_parameter(q0, "q0", block, "a real scalar or vector")
        if q0.ndim > 1 or q0.size not in (1, n):
            raise BlockError(f"parameter 'q0' must be a finite scalar or ({n},) vector, got "
                             f"shape {q0.shape}", block=block)
        q0 = np.broadcast_to(q0.reshape(-1), (n,)).copy()
        w = positive_scalar(bandwidth, "bandwidth", block, unit="rad/s", high=_MAX_RATE,
                            reason="w^2 enters the filter and must be a finite float")
        self._ports(n)
        self.add_input("K", (n, 2 * n), unit="N m/rad", default=K0,
                       description="policy gain u = -K xi (e.g. from ADPLearner.K)")
        self.add_input("phi", n, unit="N m", default=np.zeros(n),
                       description="exploration added to the policy's torque")
        self.add_parameter("q0", q0)
        self.add_parameter("bandwidth", w)
        self._traced_target = SameInputs()

    def static_reference(self, K: Any, q_d: Any, tau_hat: Any, phi: Any = 0.0) -> np.ndarray:
        """The policy's ``q_r = q0 + K1^-1 (tau_hat + phi - K2 (q_d - q0))`` (numpy)."""
        n = self._n
        K = np.asarray(K, dtype=float)
        q0 = self.params["q0"]
        rhs = np.asarray(tau_hat, dtype=float) + phi - K[:, n:] @ (np.asarray(q_d) - q0)
        return q0 + np.linalg.solve(K[:, :n], rhs)

    def _target(self, q_d, tau_hat, K, phi, q0, xp):
        """``K1^-1 (tau_hat + phi - (K1 + K2)(q_d - q0))``.  Traced, the output
        ``qdd_r`` and the derivative share one solve
        (:class:`~admittance.blocks.namespaces.SameInputs`)."""
        n = self._n

        def solve():
            K1, K2 = K[:, :n], K[:, n:]
            return _solve_or_nan(K1, tau_hat + phi - (K1 + K2) @ (q_d - q0), xp)

        return solve() if xp is np else self._traced_target((q_d, tau_hat, K, phi, q0), solve)

    def _accel(self, t, delta, rate, u, p, xp):
        target = self._target(u[0], u[3], u[4], u[5], p.q0, xp)
        w = p.bandwidth
        return w * w * (target - delta) - 2.0 * w * rate
