"""Compare a learned admittance policy with the model-based LQR optimum.

:func:`compare_with_lqr` takes a learned ``(K, P)`` (from ADP, or anything
else) and the true environment, and returns the LQR solution from
python-control, ``||K - K*||``, ``||P - P*||``, the ARE residual of ``P``,
the cost of both policies from one initial state and the closed-loop
eigenvalues, as data (:class:`AREComparison`) and as a text table.

Examples
--------
>>> import numpy as np
>>> from admittance.analysis.are_comparison import compare_with_lqr
>>> cmp = compare_with_lqr([[-0.41, 0.70]], None, damping=0.01, stiffness=1.0, U=-1.0,
...                        Q=1.0, R=1.0, x0=[0.0, 0.2])
>>> round(cmp.K_error, 4)
0.0047
>>> cmp.cost_learned >= cmp.cost_optimal
True
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .lqr import LQRSolution, are_residual, environment_lqr, policy_cost

__all__ = ["AREComparison", "compare_with_lqr"]


@dataclass
class AREComparison:
    """A learned policy beside the LQR optimum (see :func:`compare_with_lqr`)."""

    lqr: LQRSolution
    K: np.ndarray
    P: np.ndarray | None
    K_error: float
    P_error: float | None
    residual: float | None  # Frobenius norm of the ARE at the learned P
    cost_learned: float
    cost_optimal: float
    eig_learned: np.ndarray
    eig_optimal: np.ndarray
    x0: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def excess_cost(self) -> float:
        """Relative excess cost of the learned policy, ``J(K) / J(K*) - 1``."""
        return self.cost_learned / self.cost_optimal - 1.0

    def as_dict(self) -> dict[str, Any]:
        return {"K": self.K.tolist(), "P": None if self.P is None else self.P.tolist(),
                "K_star": self.lqr.K.tolist(), "P_star": self.lqr.P.tolist(),
                "K_error": self.K_error, "P_error": self.P_error, "are_residual": self.residual,
                "cost_learned": self.cost_learned, "cost_optimal": self.cost_optimal,
                "eig_learned": [[z.real, z.imag] for z in self.eig_learned],
                "eig_optimal": [[z.real, z.imag] for z in self.eig_optimal],
                "x0": self.x0.tolist()}

    def table(self) -> str:
        """The comparison as aligned text."""
        def fmt(a: Any) -> str:
            return np.array2string(np.asarray(a), precision=6, suppress_small=False)

        rows = [("K (learned)", fmt(self.K)), ("K* (python-control lqr)", fmt(self.lqr.K)),
                ("||K - K*||", f"{self.K_error:.3e}")]
        if self.P is not None:
            rows += [("P (learned)", fmt(self.P)), ("P*", fmt(self.lqr.P)),
                     ("||P - P*||", f"{self.P_error:.3e}"),
                     ("ARE residual at P", f"{self.residual:.3e}")]
        rows += [(f"cost from x0 = {fmt(self.x0)}", f"learned {self.cost_learned:.6g}, "
                  f"optimal {self.cost_optimal:.6g} (excess {100 * self.excess_cost:.3g} %)"),
                 ("closed-loop eigenvalues (learned)", fmt(self.eig_learned)),
                 ("closed-loop eigenvalues (optimal)", fmt(self.eig_optimal))]
        width = max(len(r[0]) for r in rows)
        return "\n".join(f"{k.ljust(width)}  {v}" for k, v in rows)


def compare_with_lqr(K: Any, P: Any, *, damping: Any, stiffness: Any, U: Any, Q: Any, R: Any,
                     x0: Any) -> AREComparison:
    """Compare a learned ``(K, P)`` with the LQR optimum of the true environment.

    Parameters
    ----------
    K, P
        The learned policy gain (``u = -K xi``, shape ``(n, 2n)``) and value
        matrix (``(2n, 2n)``, or ``None`` if only a gain is known).
    damping, stiffness, U, Q, R
        The environment, exosystem and weights, as for
        :func:`~admittance.analysis.lqr.environment_lqr`.
    x0
        Initial ``xi = [q~; q~_d]`` at which both policies are priced.

    Raises
    ------
    NotStabilizingError
        If the learned ``K`` does not stabilize the true environment (its
        cost is infinite).
    """
    sol = environment_lqr(damping, stiffness, U, Q, R)
    K = np.atleast_2d(np.asarray(K, dtype=float))
    if K.shape != sol.K.shape:
        raise ValueError(f"K has shape {K.shape}; this environment's policy has {sol.K.shape}")
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    Pm = None if P is None else np.asarray(P, dtype=float)
    return AREComparison(
        lqr=sol, K=K, P=Pm,
        K_error=float(np.linalg.norm(K - sol.K)),
        P_error=None if Pm is None else float(np.linalg.norm(Pm - sol.P)),
        residual=None if Pm is None else float(are_residual(sol.A, sol.B, sol.Q, sol.R, Pm)),
        cost_learned=float(policy_cost(sol.A, sol.B, sol.Q, sol.R, K, x0)),
        cost_optimal=float(policy_cost(sol.A, sol.B, sol.Q, sol.R, sol.K, x0)),
        eig_learned=np.linalg.eigvals(sol.A - sol.B @ K),
        eig_optimal=np.asarray(sol.eigenvalues), x0=x0)
