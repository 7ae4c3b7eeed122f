"""Example diagrams built from the library, used by the ``admittance example`` command.

:func:`arm_in_contact` is a cut-down Fig. 2: the Table I arm under PD control
with gravity compensation tracks the paper's desired trajectory while in
contact with the joint-space damping-stiffness environment of Section IV-A
(no observer, admittance model, ADP or neural network yet).
"""

from __future__ import annotations

from typing import Any

from admittance.blocks import (
    ArmModel,
    ArmParameters,
    DesiredTrajectory,
    JointDampingStiffness,
    Logger,
    PDGravity,
    Robot,
)
from admittance.diagrams import Diagram

__all__ = ["arm_in_contact"]


def arm_in_contact(kp: float = 100.0, kd: float = 20.0, damping: Any = 0.01,
                   stiffness: Any = 1.0, q0: tuple[float, float] = (2.6, -2.6),
                   rest: tuple[float, float] = (0.3, 0.0)) -> Diagram:
    """The arm, the environment, the desired trajectory and a PD + gravity controller.

    Parameters
    ----------
    kp, kd
        PD gains of the controller (per joint).
    damping, stiffness
        ``C_E`` and ``G_E`` of the environment: scalars, per-joint lists or matrices.
    q0
        Initial joint angles (the paper's tracking scenario starts at ``[2.6, -2.6]``).
    rest
        The environment's rest position; the desired trajectory decays to the
        paper's ``[0.3, 0.0]``.

    Returns
    -------
    Diagram
        Blocks ``desired``, ``controller``, ``robot``, ``environment`` and a
        logger ``scope`` with ``q``, ``q_d``, ``tau`` and ``tau_ext``.

    Examples
    --------
    >>> from admittance.analysis.examples import arm_in_contact
    >>> from admittance.diagrams import simulate
    >>> res = simulate(arm_in_contact(), 1.0, dt=1e-3)
    >>> res["robot.q"].shape
    (1001, 2)
    """
    model = ArmModel(ArmParameters.table1())
    d = Diagram("arm_in_contact")
    desired = d.add(DesiredTrajectory.paper(name="desired"))
    ctrl = d.add(PDGravity(model, kp=kp, kd=kd, name="controller"))
    robot = d.add(Robot(model, q0=list(q0), name="robot"))
    env = d.add(JointDampingStiffness(damping, stiffness, q0=list(rest), name="environment"))
    scope = d.add(Logger({"q": 2, "q_d": 2, "tau": 2, "tau_ext": 2},
                         units={"q": "rad", "q_d": "rad", "tau": "N m", "tau_ext": "N m"},
                         name="scope"))
    d.connect(desired.outputs.q_d, ctrl.inputs.q_d)
    d.connect(desired.outputs.qd_d, ctrl.inputs.qd_d)
    for sink in (ctrl, env):
        d.connect(robot.outputs.q, sink.inputs.q)
        d.connect(robot.outputs.qd, sink.inputs.qd)
    d.connect(ctrl.outputs.tau, robot.inputs.tau)
    d.connect(env.outputs.tau_ext, robot.inputs.tau_ext)
    d.connect(robot.outputs.q, scope.inputs.q)
    d.connect(desired.outputs.q_d, scope.inputs.q_d)
    d.connect(ctrl.outputs.tau, scope.inputs.tau)
    d.connect(env.outputs.tau_ext, scope.inputs.tau_ext)
    return d
