"""Linear time-invariant state space, from matrices or a python-control system."""

from __future__ import annotations

from typing import Any

import numpy as np

from .block import Continuous
from .errors import BlockError

__all__ = ["LinearSystem"]


class LinearSystem(Continuous):
    """``x' = A x + B u``, ``y = C x + D u`` with vector ports ``u`` and ``y``.

    Parameters
    ----------
    A, B, C, D
        The matrices; ``A`` may instead be a continuous-time python-control
        ``StateSpace`` (or anything :func:`control.ss` accepts, e.g. a
        ``TransferFunction``), in which case ``B, C, D`` must be omitted.
    initial
        Initial state (default zeros).
    name
        Block name.

    Notes
    -----
    The output ``y`` feeds through from ``u`` only when ``D`` is nonzero, so
    a strictly proper system closes a loop without an algebraic loop.

    Examples
    --------
    >>> import control as ct
    >>> from admittance.blocks import LinearSystem, evaluate_block
    >>> sys = LinearSystem(ct.tf([1.0], [1.0, 2.0]))      # 1 / (s + 2)
    >>> sys.outputs["y"].feedthrough
    ()
    >>> evaluate_block(sys, inputs={"u": [1.0]}).derivative
    array([1.])
    """

    def __init__(self, A: Any, B: Any = None, C: Any = None, D: Any = None, *,
                 initial: Any = None, name: str | None = None):
        super().__init__(name)
        if B is None and C is None and D is None:
            import control as ct

            try:
                sys = ct.ss(A)
            except Exception as exc:  # python-control raises several types here
                raise BlockError(f"cannot convert {type(A).__name__} to a state space: {exc}",
                                 block=self.name) from exc
            if sys.isdtime(strict=True):
                raise BlockError(
                    f"the system is discrete-time (dt = {sys.dt}); LinearSystem is "
                    "continuous-time: convert it with control.d2c, or sample a "
                    "continuous model with a ZeroOrderHold", block=self.name)
            A, B, C, D = sys.A, sys.B, sys.C, sys.D
        A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C, D))
        n = A.shape[0]
        if A.shape != (n, n) or n == 0:
            raise BlockError(f"A must be square and non-empty, got shape {A.shape} "
                             "(a system without state is a Gain)", block=self.name)
        m, pn = B.shape[1], C.shape[0]
        for label, M, want in (("B", B, (n, m)), ("C", C, (pn, n)), ("D", D, (pn, m))):
            if M.shape != want:
                raise BlockError(f"{label} has shape {M.shape}, expected {want} for A of "
                                 f"shape {A.shape}", block=self.name)
        for label, M in zip("ABCD", (A, B, C, D)):
            if not np.all(np.isfinite(M)):
                raise BlockError(f"{label} has non-finite entries", block=self.name)
        self.add_input("u", (m,), description="input vector")
        self.direct = bool(np.any(D))  # structure, fixed at construction
        self.add_output("y", (pn,), description="output vector",
                        feedthrough=None if self.direct else ())
        self.declare_state((n,), np.zeros(n) if initial is None else initial)
        for label, M in zip("ABCD", (A, B, C, D)):
            self.add_parameter(label, M)

    def output(self, t, x, u, p, xp):
        if self.direct:
            return p.C @ x + p.D @ u[0]
        return p.C @ x  # must not read u: it may not be computed yet

    def derivative(self, t, x, u, p, xp):
        return p.A @ x + p.B @ u[0]
