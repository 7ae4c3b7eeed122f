"""The robot arm as a block: rigid-body dynamics of paper eq. (4) with a continuous state."""

from __future__ import annotations

from typing import Any

import numpy as np

from .block import Continuous
from .errors import BlockError
from .robot_model import ArmModel, ArmParameters

__all__ = ["Robot"]


def check_model(model: ArmModel | None, block: str) -> ArmModel:
    """The arm model a block uses: ``model``, or the Table I arm when ``None``.

    Raises :class:`~admittance.blocks.errors.BlockError` naming ``block`` when
    ``model`` is not an :class:`~admittance.blocks.robot_model.ArmModel`.
    """
    if model is None:
        return ArmModel(ArmParameters.table1())
    if not isinstance(model, ArmModel):
        raise BlockError(f"parameter 'model' must be an ArmModel (see generate_arm_model), "
                         f"got {type(model).__name__}", block=block)
    return model


def joint_vector(value: Any, n: int, what: str, block: str) -> np.ndarray:
    """``value`` as a finite float vector of shape ``(n,)`` (a scalar is broadcast)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise BlockError(f"parameter '{what}' must be a real number or a vector of {n}, "
                         f"got {value!r}", block=block) from None
    if arr.shape == ():
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise BlockError(f"parameter '{what}' has shape {arr.shape}, expected ({n},) for an "
                         f"arm with {n} joints", block=block)
    if not np.all(np.isfinite(arr)):
        raise BlockError(f"parameter '{what}' has non-finite entries: {arr}", block=block)
    return arr


class Robot(Continuous):
    """A planar serial arm: ``M(q) qdd + C(q, qd) qd + G(q) + tau_ext = tau`` (paper eq. 4).

    The continuous state is ``(q, qd)``, shape ``(2 n,)``.  The joint
    acceleration is the model's forward dynamics, a linear *solve* with
    ``M(q)`` (never an inverse).

    Parameters
    ----------
    model : ArmModel, optional
        The arm (:func:`~admittance.blocks.robot_model.generate_arm_model`);
        default: the two-link arm of the paper's Table I,
        ``ArmModel(ArmParameters.table1())``.
    q0, qd0 : array_like, optional
        Initial joint angles [rad] and velocities [rad/s], shape ``(n,)``
        (a scalar is broadcast); default zeros.
    name : str, optional
        Block name (default ``"robot"``).

    Notes
    -----
    Inputs (both shape ``(n,)``, unit ``N m``):

    ``tau``
        the actuator torque;
    ``tau_ext``
        the torque the robot *spends on the environment*, with the sign of
        eq. (4): a load.  A passive environment the arm presses into
        returns a ``tau_ext`` that opposes the motion (see
        :mod:`admittance.blocks.environment`).

    Outputs, all functions of the state only (``feedthrough=()``), so the
    block closes any feedback loop without an algebraic loop:

    ==========  =========  ===========  ==========================================
    port        shape      unit         value
    ==========  =========  ===========  ==========================================
    ``q``       ``(n,)``   rad          joint angles
    ``qd``      ``(n,)``   rad/s        joint velocities
    ``p``       ``(n,)``   kg m^2/s     generalized momentum ``M(q) qd`` (eq. 10)
    ``x``       ``(2,)``   m            end-effector position ``kappa(q)`` (eq. 1)
    ``xd``      ``(2,)``   m/s          end-effector velocity ``J(q) qd`` (eq. 2)
    ==========  =========  ===========  ==========================================

    With ``xp`` numpy the block calls the model's fast numeric wrappers
    (``model.M``, ``model.qdd``, ...); with any other namespace it calls the
    compiled CasADi Functions ``model.functions[...]``, which accept numbers
    and ``SX``/``MX`` symbols alike, so the block can be traced into a CasADi
    graph (its values are then CasADi column vectors).

    The model is the parameter ``model``; it fixes ``n``, so an override
    must be a model with the same number of joints.

    Examples
    --------
    >>> import numpy as np
    >>> from admittance.blocks import Robot, evaluate_block
    >>> robot = Robot(q0=[0.0, np.pi / 2])
    >>> ev = evaluate_block(robot, inputs={"tau": [0.0, 0.0], "tau_ext": [0.0, 0.0]})
    >>> ev["x"].round(6)                      # first link along +X, second along +Y
    array([0.2, 0.2])
    >>> ev.derivative.shape                   # d/dt (q, qd)
    (4,)
    >>> bool(ev.derivative[2] < 0)            # released, the first link falls
    True
    """

    def __init__(self, model: ArmModel | None = None, q0: Any = 0.0, qd0: Any = 0.0, *,
                 name: str | None = None):
        super().__init__(name)
        model = check_model(model, self.name)
        n = self._n = model.n
        q0 = joint_vector(q0, n, "q0", self.name)
        qd0 = joint_vector(qd0, n, "qd0", self.name)
        self.add_input("tau", n, unit="N m", description="actuator torque")
        self.add_input("tau_ext", n, unit="N m",
                       description="torque the robot spends on the environment (eq. 4 sign)")
        self.add_output("q", n, unit="rad", description="joint angles", feedthrough=())
        self.add_output("qd", n, unit="rad/s", description="joint velocities", feedthrough=())
        self.add_output("p", n, unit="kg m^2/s", description="generalized momentum M(q) qd",
                        feedthrough=())
        self.add_output("x", model.task_dim, unit="m",
                        description="end-effector position kappa(q)", feedthrough=())
        self.add_output("xd", model.task_dim, unit="m/s",
                        description="end-effector velocity J(q) qd", feedthrough=())
        self.add_parameter("model", model)
        self.declare_state(2 * n, np.concatenate((q0, qd0)),
                           names=[f"q[{i}]" for i in range(n)] + [f"qd[{i}]" for i in range(n)])

    @property
    def n(self) -> int:
        """Number of joints."""
        return self._n

    def output(self, t, x, u, p, xp):
        n = self._n
        q, qd = x[:n], x[n:]
        m = p.model.on(xp)
        return q, qd, m.M(q) @ qd, m.kappa(q), m.J(q) @ qd

    def derivative(self, t, x, u, p, xp):
        n = self._n
        q, qd = x[:n], x[n:]
        tau, tau_ext = u
        return xp.concatenate((qd, p.model.on(xp).qdd(q, qd, tau, tau_ext)))
