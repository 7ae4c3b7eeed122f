"""Joint-space PD control with gravity compensation from the arm model."""

from __future__ import annotations

from typing import Any

import numpy as np

from .block import Function
from .robot import check_model
from .robot_model import ArmModel
from .validation import positive_vector

__all__ = ["PDGravity"]


class PDGravity(Function):
    """``tau = G(q) + Kp (q_d - q) + Kd (qd_d - qd) + tau_ff``.

    A model-based baseline controller: it cancels gravity with the nominal
    model and closes a PD loop on the tracking error.  It does not cancel
    the environment's torque; with a stiff environment the arm settles where
    the PD spring and the environment balance.

    Parameters
    ----------
    model
        The nominal :class:`~admittance.blocks.ArmModel` (default: Table I arm).
    kp, kd
        Gains, scalars or per-joint vectors, every entry finite and ``> 0``.
    name
        Block name.

    Notes
    -----
    Inputs ``q_d``, ``qd_d`` (desired), ``q``, ``qd`` (measured) and
    ``tau_ff`` (feed-forward, default zero); output ``tau``.

    Examples
    --------
    >>> import numpy as np
    >>> from admittance.blocks import PDGravity, evaluate_block
    >>> ctrl = PDGravity(kp=100.0, kd=20.0)
    >>> ev = evaluate_block(ctrl, inputs={"q_d": [0.1, 0.0], "qd_d": [0.0, 0.0],
    ...                                  "q": [0.0, 0.0], "qd": [0.0, 0.0]})
    >>> ev["tau"].round(3)                   # G(0) + 100 * 0.1 on joint 1
    array([17.848,  1.962])
    """

    def __init__(self, model: ArmModel | None = None, kp: Any = 100.0, kd: Any = 20.0, *,
                 name: str | None = None):
        super().__init__(name)
        model = check_model(model, self.name)
        n = model.n
        gains = {label: positive_vector(value, n, label, self.name)
                 for label, value in (("kp", kp), ("kd", kd))}
        for port, unit in (("q_d", "rad"), ("qd_d", "rad/s"), ("q", "rad"), ("qd", "rad/s")):
            self.add_input(port, n, unit=unit)
        self.add_input("tau_ff", n, unit="N m", default=np.zeros(n),
                       description="feed-forward torque")
        self.add_output("tau", n, unit="N m", description="actuator torque")
        self.add_parameter("model", model)
        self.add_parameter("kp", gains["kp"])
        self.add_parameter("kd", gains["kd"])

    def output(self, t, u, p, xp):
        q_d, qd_d, q, qd, tau_ff = u
        return p.model.on(xp).G(q) + p.kp * (q_d - q) + p.kd * (qd_d - qd) + tau_ff
