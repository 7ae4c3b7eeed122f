"""Environments the robot interacts with: joint-space and Cartesian contact models.

Sign convention (paper eq. 4, read as in :doc:`/paper`, section 1)::

    M(q) qdd + C(q, qd) qd + G(q) + tau_ext = tau

``tau_ext`` is the torque the robot *spends on the environment*: a load.
Every block here outputs that ``tau_ext``, ready to wire into
``Robot.tau_ext``.  For a passive environment resting at ``q0``,
``tau_ext = C_E qd + G_E (q - q0)``: pressing into it raises the load, and
the power the robot delivers, ``qd . tau_ext``, is the rate of change of the
environment's stored energy plus what it dissipates.  The paper's eq. (5),
``C_E qd + G_E q = -tau_ext``, is the same relation written for the torque the
environment applies to the robot, ``-tau_ext``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .block import Function
from .errors import BlockError
from .robot import check_model, joint_vector
from .robot_model import ArmModel
from .validation import (
    finite_parameter,
    finite_scalar,
    joint_count,
    nonnegative_scalar,
    positive_definite,
)

__all__ = ["CartesianWall", "JointDampingStiffness", "JointMassDampingStiffness"]


def _coefficient(value: Any, n: int, what: str, block: str, *, symmetric: bool) -> np.ndarray:
    """A passive coefficient as an ``n x n`` matrix.

    A scalar means ``value * I``, a vector of ``n`` a diagonal matrix.  Scalars and
    diagonals must be ``>= 0``; a full matrix must have a positive semidefinite
    symmetric part (and be symmetric if ``symmetric``).
    """
    arr = finite_parameter(value, what, block, "a real scalar, vector or matrix")
    if arr.ndim <= 1:
        if arr.shape not in ((), (n,)):
            raise BlockError(f"parameter '{what}' has shape {arr.shape}, expected a scalar, "
                             f"({n},) or ({n}, {n})", block=block)
        if np.any(arr < 0):
            raise BlockError(f"parameter '{what}' must be >= 0 (a passive environment), got "
                             f"{arr}", block=block)
        return np.diag(np.broadcast_to(arr, (n,))).astype(float)
    if arr.shape != (n, n):
        raise BlockError(f"parameter '{what}' has shape {arr.shape}, expected a scalar, ({n},) "
                         f"or ({n}, {n})", block=block)
    return positive_definite(arr, n, what, block, semidefinite=True, symmetric=symmetric,
                             floor=1.0, reason="a passive environment")


def _scalar(value: Any, what: str, block: str, *, nonnegative: bool) -> float:
    if nonnegative:
        return nonnegative_scalar(value, what, block, reason="a passive environment")
    return finite_scalar(value, what, block)


class _PassiveCoefficients:
    """Mixin: parameter overrides of ``mass``, ``damping``, ``stiffness`` obey the
    constructor's rules (``0.5`` means ``0.5 I``; a negative stiffness is refused)."""

    def check_parameter(self, name: str, value: Any) -> Any:
        if name in ("mass", "damping", "stiffness"):
            n = self.params[name].shape[0]
            return _coefficient(value, n, name, self.name, symmetric=name != "damping")
        return super().check_parameter(name, value)


class JointDampingStiffness(_PassiveCoefficients, Function):
    """Damping-stiffness environment in joint space, paper eq. (5)::

        tau_ext = C_E qd + G_E (q - q0)

    ``tau_ext`` is the torque the robot spends on the environment (the sign of
    eq. 4; the paper's eq. 5 writes the same law for ``-tau_ext``, the torque
    the environment applies to the robot).  The contact is two-sided: the
    environment acts for every ``q``, pushing back towards ``q0``.

    Parameters
    ----------
    damping : float or array_like
        ``C_E`` [N m s/rad]: a scalar (``C_E = damping * I``), a vector of ``n``
        (diagonal) or an ``n x n`` matrix with a positive semidefinite
        symmetric part.
    stiffness : float or array_like
        ``G_E`` [N m/rad]: a scalar, a vector (diagonal) or a symmetric
        positive semidefinite ``n x n`` matrix.
    q0 : float or array_like, optional
        Rest position [rad] (default 0), scalar or ``(n,)``.
    n : int, optional
        Number of joints; by default implied by the shapes of the other
        parameters, or 2 (the Table I arm) when all of them are scalars.
    name : str, optional
        Block name.

    Notes
    -----
    Inputs ``q`` [rad] and ``qd`` [rad/s], output ``tau_ext`` [N m], all of
    shape ``(n,)``.  The parameters are stored as ``n x n`` matrices
    (``p.damping``, ``p.stiffness``) and the vector ``p.q0``.  The paper's
    Section IV-A environment is ``JointDampingStiffness(0.01, 1.0, 0.3)``.

    Raises
    ------
    BlockError
        Negative or non-finite coefficients, shapes that are not a scalar,
        ``(n,)`` or ``(n, n)``, or parameters implying different ``n``.

    Examples
    --------
    >>> from admittance.blocks import JointDampingStiffness, evaluate_block
    >>> env = JointDampingStiffness(damping=0.01, stiffness=1.0, q0=0.3)
    >>> evaluate_block(env, inputs={"q": [0.5, 0.3], "qd": [0.0, 1.0]})["tau_ext"]
    array([0.2 , 0.01])
    """

    def __init__(self, damping: Any, stiffness: Any, q0: Any = 0.0, *, n: int | None = None,
                 name: str | None = None):
        super().__init__(name)
        block = self.name
        n = joint_count({"damping": damping, "stiffness": stiffness, "q0": q0}, n, block)
        self.add_input("q", n, unit="rad", description="joint angles")
        self.add_input("qd", n, unit="rad/s", description="joint velocities")
        self.add_output("tau_ext", n, unit="N m",
                        description="torque the robot spends on the environment")
        self.add_parameter("damping", _coefficient(damping, n, "damping", block,
                                                   symmetric=False))
        self.add_parameter("stiffness", _coefficient(stiffness, n, "stiffness", block,
                                                     symmetric=True))
        self.add_parameter("q0", joint_vector(q0, n, "q0", block))

    def output(self, t, u, p, xp):
        q, qd = u
        return p.damping @ qd + p.stiffness @ (q - p.q0)


class JointMassDampingStiffness(_PassiveCoefficients, Function):
    """Mass-damping-stiffness environment in joint space, paper Remark 1::

        tau_ext = M_E qdd + C_E qd + G_E (q - q0)

    with ``tau_ext`` the torque the robot spends on the environment (eq. 4
    sign).  The environment's mass is rigidly attached to the arm (two-sided
    contact, as in Remark 1): it moves with the joints and its inertial
    reaction ``M_E qdd`` loads them.

    Parameters
    ----------
    mass : float or array_like
        ``M_E`` [kg m^2]: a scalar, a vector of ``n`` (diagonal) or a
        symmetric positive semidefinite ``n x n`` matrix.
    damping, stiffness, q0
        ``C_E``, ``G_E`` and the rest position, as in
        :class:`JointDampingStiffness`.
    model : ArmModel, optional
        The arm the environment is attached to: the *same* model as the
        :class:`~admittance.blocks.robot.Robot` block's (default: Table I).
    name : str, optional
        Block name.

    Notes
    -----
    **Why an input** ``tau`` **and the arm model.**  ``M_E qdd`` needs the
    joint acceleration of the current instant, and the acceleration depends
    on ``tau_ext`` itself.  Taking ``qdd`` from the robot would be an
    algebraic loop; differentiating ``qd`` through a filter adds a lag to an
    inertial force, which changes the dynamics (and can destabilize them when
    ``M_E`` is comparable to ``M``); coupling a separate environment body
    through a stiff spring makes the loop stiff and only approaches Remark 1
    as the spring stiffens.  This block instead solves the coupled equations
    exactly, as the mass added to the robot's inertia::

        (M(q) + M_E) qdd = tau - tau_other - C(q, qd) qd - G(q) - C_E qd - G_E (q - q0)
        tau_ext = M_E qdd + C_E qd + G_E (q - q0)

    Fed back into eq. (4), this ``tau_ext`` makes the robot block's
    acceleration equal to ``qdd`` (to round-off): the closed loop is exactly
    ``(M + M_E) qdd + (C + C_E) qd + G + G_E (q - q0) = tau - tau_other``.
    The price is that the block must know the arm (``model``) and read the
    same torque ``tau`` that drives the robot; ``tau_ext`` then feeds
    through from ``tau``.  That is no algebraic loop unless ``tau`` itself
    depends on the current ``tau_ext`` (a controller fed the true contact
    torque); use an observer's estimate, which is a state, or a sampled
    controller.

    Inputs, all of shape ``(n,)``: ``q`` [rad], ``qd`` [rad/s], ``tau``
    [N m] (the robot's actuator torque) and ``tau_other`` [N m], the other
    external loads on the robot, default zero (wire e.g. a wall's
    ``tau_ext`` here and sum both into ``Robot.tau_ext``).  Outputs:
    ``tau_ext`` [N m] (this environment's load only) and ``qdd``
    [rad/s^2], the joint acceleration of the coupled system.

    With ``xp`` numpy the block uses the model's numeric wrappers and
    :func:`numpy.linalg.solve`; otherwise the model's CasADi Functions and
    :func:`casadi.solve`.

    Examples
    --------
    Held still against its stiffness (``tau = G(q) + G_E (q - q0)``) the
    arm does not accelerate and the load is the spring torque alone:

    >>> import numpy as np
    >>> from admittance.blocks import JointMassDampingStiffness, evaluate_block
    >>> env = JointMassDampingStiffness(mass=0.1, damping=0.01, stiffness=1.0, q0=0.3)
    >>> q = np.array([0.5, 0.3])
    >>> tau = env.params["model"].G(q) + (q - 0.3)
    >>> ev = evaluate_block(env, inputs={"q": q, "qd": [0.0, 0.0], "tau": tau})
    >>> ev["tau_ext"].round(12) + 0.0, ev["qdd"].round(12) + 0.0    # + 0.0: no -0.
    (array([0.2, 0. ]), array([0., 0.]))
    """

    def __init__(self, mass: Any, damping: Any, stiffness: Any, q0: Any = 0.0, *,
                 model: ArmModel | None = None, name: str | None = None):
        super().__init__(name)
        block = self.name
        model = check_model(model, block)
        n = joint_count({"mass": mass, "damping": damping, "stiffness": stiffness, "q0": q0},
                        model.n, block, n_from="model")
        self.add_input("q", n, unit="rad", description="joint angles")
        self.add_input("qd", n, unit="rad/s", description="joint velocities")
        self.add_input("tau", n, unit="N m", description="the robot's actuator torque")
        self.add_input("tau_other", n, unit="N m", default=np.zeros(n),
                       description="other external loads on the robot (eq. 4 sign)")
        self.add_output("tau_ext", n, unit="N m",
                        description="torque the robot spends on this environment")
        self.add_output("qdd", n, unit="rad/s^2",
                        description="joint acceleration of arm and environment")
        self.add_parameter("mass", _coefficient(mass, n, "mass", block, symmetric=True))
        self.add_parameter("damping", _coefficient(damping, n, "damping", block,
                                                   symmetric=False))
        self.add_parameter("stiffness", _coefficient(stiffness, n, "stiffness", block,
                                                     symmetric=True))
        self.add_parameter("q0", joint_vector(q0, n, "q0", block))

        self.add_parameter("model", model)

    def output(self, t, u, p, xp):
        q, qd, tau, tau_other = u
        m = p.model.on(xp)
        load = p.damping @ qd + p.stiffness @ (q - p.q0)
        rhs = tau - tau_other - m.C_qd(q, qd) - m.G(q) - load
        qdd = xp.linalg.solve(m.M(q) + p.mass, rhs)
        return p.mass @ qdd + load, qdd


_AXES = {"x": 0, "y": 1, 0: 0, 1: 1}


class CartesianWall(Function):
    """A one-sided spring-damper wall acting on the end effector along one axis.

    With ``a`` the axis (``y`` by default, as in the paper's Fig. 5) and
    ``s = side``, the penetration is ``d = s (x_a - wall)``: with ``side=+1``
    the wall fills ``x_a > wall``, with ``side=-1`` it fills ``x_a < wall``.
    In contact (``d > 0``) the end effector pushes on the wall with the
    force ``f = s (k d + c d') e_a`` (Kelvin-Voigt model, ``e_a`` the axis'
    unit vector, ``d' = s J_a(q) qd``), and the robot spends the joint torque
    ``tau_ext = J(q)^T f`` (eq. 4 sign; the wall pushes the robot back with
    ``-tau_ext``).  Out of contact (``d <= 0``) both are exactly zero.

    Parameters
    ----------
    wall : float
        Position of the wall's surface along the axis [m].
    k : float
        Contact stiffness [N/m], ``>= 0``.
    c : float, optional
        Contact damping [N s/m], ``>= 0`` (default 0).
    model : ArmModel, optional
        The arm, for ``kappa(q)`` and ``J(q)``: the same model as the
        robot block's (default: Table I).
    axis : {"y", "x"} or {1, 0}, optional
        The Cartesian direction the wall acts in (default ``"y"``).
    side : {1, -1}, optional
        Which side of ``wall`` is inside the wall (default ``+1``: beyond it).
    name : str, optional
        Block name.

    Notes
    -----
    Inputs ``q`` [rad] and ``qd`` [rad/s] (shape ``(n,)``); outputs
    ``tau_ext`` [N m], shape ``(n,)``, and ``f_ext`` [N], shape ``(2,)``, the
    Cartesian force the end effector exerts on the wall.  Contact is decided
    with ``xp.where`` (no Python branch on a signal), so the block is
    traceable; the onset and the end of contact are zero crossings of the
    penetration, located in time by the scheduler on either backend and
    recorded in ``result.events[<wall>]``.  The force is not clipped at zero: an end effector
    leaving the wall faster than ``k d / c`` feels the damper pull (the
    usual Kelvin-Voigt caveat); the contact only switches on the position.

    Around a configuration on the wall's surface the wall is, to first
    order, the joint-space environment of :class:`JointDampingStiffness`
    with ``G_E = J_a^T k J_a`` and ``C_E = J_a^T c J_a`` (``J_a`` the row of
    ``J`` for the axis), acting only on the inner side.

    Raises
    ------
    BlockError
        Negative or non-finite ``k``, ``c``, a non-finite ``wall``, an unknown
        ``axis`` or a ``side`` other than ``+1``/``-1``.

    Examples
    --------
    At ``q = [0, pi/2]`` the Table I end effector is at ``(0.2, 0.2)``; a
    wall at ``y = 0.19`` is 1 cm deep in it:

    >>> import numpy as np
    >>> from admittance.blocks import CartesianWall, evaluate_block
    >>> wall = CartesianWall(wall=0.19, k=1000.0, c=5.0)
    >>> ev = evaluate_block(wall, inputs={"q": [0.0, np.pi / 2], "qd": [0.0, 0.0]})
    >>> ev["f_ext"].round(9), ev["tau_ext"].round(9)
    (array([ 0., 10.]), array([2., 0.]))
    >>> far = CartesianWall(wall=0.25, k=1000.0, c=5.0)
    >>> evaluate_block(far, inputs={"q": [0.0, np.pi / 2], "qd": [0.0, 1.0]})["tau_ext"]
    array([0., 0.])
    """

    def __init__(self, wall: float, k: float, c: float = 0.0, *, model: ArmModel | None = None,
                 axis: str | int = "y", side: int = 1, name: str | None = None):
        super().__init__(name)
        block = self.name
        model = check_model(model, block)
        n = model.n
        key = axis.lower() if isinstance(axis, str) else axis
        if isinstance(key, bool) or key not in _AXES:
            raise BlockError(f"parameter 'axis' must be 'x', 'y', 0 or 1, got {axis!r}",
                             block=block)
        if isinstance(side, bool) or side not in (1, -1):
            raise BlockError(f"parameter 'side' must be +1 (wall beyond 'wall') or -1 (wall "
                             f"below 'wall'), got {side!r}", block=block)
        self._axis = _AXES[key]
        self._side = float(side)
        self.add_input("q", n, unit="rad", description="joint angles")
        self.add_input("qd", n, unit="rad/s", description="joint velocities")
        self.add_output("tau_ext", n, unit="N m",
                        description="torque the robot spends on the wall, J^T f_ext")
        self.add_output("f_ext", 2, unit="N",
                        description="Cartesian force the end effector exerts on the wall")
        self.add_parameter("wall", _scalar(wall, "wall", block, nonnegative=False))
        self.add_parameter("k", _scalar(k, "k", block, nonnegative=True))
        self.add_parameter("c", _scalar(c, "c", block, nonnegative=True))
        self.add_parameter("model", model)
        self.add_parameter("direction", np.eye(2)[self._axis] * self._side)
        # contact starts and ends where the penetration crosses zero: located, so a
        # fixed step lands on the kink of the force instead of straddling it
        self.declare_zero_crossings("either")

    def crossing(self, t, u, p, xp):
        q = u[0]
        return [self._side * (p.model.on(xp).kappa(q)[self._axis] - p.wall)]

    def output(self, t, u, p, xp):
        q, qd = u
        a, s = self._axis, self._side
        m = p.model.on(xp)
        pos, J = m.kappa(q), m.J(q)
        Ja = J[a, :]
        d = s * (pos[a] - p.wall)
        push = xp.where(d > 0, p.k * d + p.c * (s * (Ja @ qd)), 0.0)
        return Ja.T * (s * push), p.direction * push
