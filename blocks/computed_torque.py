"""Computed-torque tracking with the true model: the reference for the RBF inner loop."""

from __future__ import annotations

from typing import Any

import numpy as np

from .block import Function
from .robot import check_model
from .robot_model import ArmModel
from .validation import positive_vector

__all__ = ["ComputedTorque"]


class ComputedTorque(Function):
    """``tau = M(q) v_dot + C(q, qd) v + G(q) + tau_hat - K s`` with the exact model.

    The same law as :class:`~admittance.blocks.rbf_controller.RBFController`
    (eq. 48) with the networks replaced by the true ``M``, ``C``, ``G``, and
    the same ``e = q - q_r``, ``s = e_dot + Lambda e``, ``v = qr_dot -
    Lambda e``, ``v_dot = qr_ddot - Lambda e_dot``.  With a perfect model and
    ``tau_hat = tau_ext`` the closed loop is ``M s_dot + C s + K s = 0``
    (a Slotine-Li controller): ``s`` decays, and with it ``e``, at the rate
    ``Lambda``.

    Parameters
    ----------
    model : ArmModel, optional
        The model the controller uses (default: the Table I arm).
    K : float or array_like
        ``diag(k_i)``, ``k_i > 0``; default 10.
    Lambda : float or array_like
        ``diag(lambda_i)``, ``lambda_i > 0`` [1/s]; default 2.
    name : str, optional
        Block name.

    Notes
    -----
    Inputs ``q``, ``qd``, ``q_r``, ``qd_r``, ``qdd_r`` and ``tau_hat``
    (``tau_ext`` estimate, a load as in eq. 4; default zero); output ``tau``.
    With numpy the model terms come from the model's fast wrappers; with
    another ``xp`` (CasADi symbols) from its CasADi functions.

    Examples
    --------
    >>> import numpy as np
    >>> from admittance.blocks import evaluate_block
    >>> from admittance.blocks.computed_torque import ComputedTorque
    >>> ct = ComputedTorque()
    >>> q = [0.3, 0.0]
    >>> ev = evaluate_block(ct, inputs={"q": q, "qd": [0, 0], "q_r": q, "qd_r": [0, 0],
    ...                                 "qdd_r": [0, 0]})
    >>> np.allclose(ev["tau"], ct.params["model"].G(q))     # at rest on the reference
    True
    """

    def __init__(self, model: ArmModel | None = None, *, K: Any = 10.0, Lambda: Any = 2.0,
                 name: str | None = None):
        super().__init__(name)
        model = check_model(model, self.name)
        n = self._n = model.n
        for port, unit in (("q", "rad"), ("qd", "rad/s"), ("q_r", "rad"), ("qd_r", "rad/s"),
                           ("qdd_r", "rad/s^2")):
            self.add_input(port, n, unit=unit)
        self.add_input("tau_hat", n, unit="N m", default=np.zeros(n),
                       description="estimate of tau_ext (a load, eq. 4)")
        self.add_output("tau", n, unit="N m", description="actuator torque")
        self.add_parameter("model", model)
        self.add_parameter("K", self.check_parameter("K", K))
        self.add_parameter("Lambda", self.check_parameter("Lambda", Lambda))

    def check_parameter(self, name: str, value: Any) -> Any:
        """``K`` and ``Lambda`` must be positive scalars or per-joint vectors."""
        if name not in ("K", "Lambda"):
            if name == "model":
                return check_model(value, self.name)
            return super().check_parameter(name, value)
        return positive_vector(value, self._n, name, self.name)

    def output(self, t, u, p, xp):
        q, qd, q_r, qd_r, qdd_r, tau_hat = u
        # the gain vectors in xp's arrays: numpy's as they are, DM columns for CasADi
        # (ndarray * SX would be an object array)
        lam, K = xp.asarray(p.Lambda), xp.asarray(p.K)
        e = q - q_r
        ed = qd - qd_r
        s = ed + lam * e
        v = qd_r - lam * e
        vd = qdd_r - lam * ed
        m = p.model.on(xp)
        return m.M(q) @ vd + m.C(q, qd) @ v + m.G(q) + tau_hat - K * s
