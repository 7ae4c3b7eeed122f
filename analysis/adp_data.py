"""Data for Algorithm 1: exploration noise, interval integrals, exact data of a linear system.

:func:`~admittance.analysis.adp.policy_iteration` learns from three arrays
per data set (``delta_xixi``, ``I_xixi``, ``I_xiu``, see
:mod:`admittance.analysis.adp` for their layout).  This module makes them:
:func:`exploration_noise` is the paper's eq. (70) probing signal,
:func:`linear_system_data` integrates a known linear system under a policy
plus noise to the accuracy of scipy's DOP853 (the independent reference the
learner blocks are checked against), and :func:`concatenate_data` stacks
episodes.  Everything here is re-exported by :mod:`admittance.analysis.adp`.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["IntervalData", "concatenate_data", "exploration_noise", "linear_system_data"]


def exploration_noise(t: Any, amplitude: float = 0.04, terms: int = 8, *, xp: Any = np) -> Any:
    """Exploration noise of eq. (70): ``sum_{w=1..terms} (amplitude / w) sin(w t)``.

    Parameters
    ----------
    t
        Time [s], a number or an array (elementwise).
    amplitude
        Amplitude of the first harmonic (0.04 in the paper).
    terms
        Number of harmonics (8 in the paper).
    xp
        Array namespace (``sin``), so that a block can call it with its own ``xp``.

    Notes
    -----
    Several inputs need *independent* signals (a rank condition with ``r > 1``):
    give each a different time scale and shift, e.g.
    ``exploration_noise(1.37 * t + 0.5)`` for the second; the same signal on
    every input excites only one input direction.

    Examples
    --------
    >>> import math
    >>> t = 1.3
    >>> direct = sum(0.04 / w * math.sin(w * t) for w in range(1, 9))
    >>> bool(abs(exploration_noise(t) - direct) < 1e-15)
    True
    """
    if not (isinstance(terms, (int, np.integer)) and terms >= 1):
        raise ValueError(f"terms = {terms!r} must be a positive integer")
    total = 0.0
    for w in range(1, int(terms) + 1):
        total = total + (amplitude / w) * xp.sin(w * t)
    return total


# -- data ---------------------------------------------------------------------------------


class IntervalData(NamedTuple):
    """The three data matrices of eq. (29), full Kronecker layout (see the module docstring)."""

    delta_xixi: np.ndarray
    I_xixi: np.ndarray
    I_xiu: np.ndarray


def concatenate_data(*datasets: IntervalData | tuple) -> IntervalData:
    """Stack the rows of several data sets (episodes) into one.

    Examples
    --------
    >>> import numpy as np
    >>> a = IntervalData(np.ones((2, 4)), np.ones((2, 4)), np.ones((2, 2)))
    >>> concatenate_data(a, a).I_xiu.shape
    (4, 2)
    """
    if not datasets:
        raise ValueError("concatenate_data needs at least one data set")
    return IntervalData(*(np.vstack([np.asarray(d[i], dtype=float) for d in datasets])
                          for i in range(3)))


def linear_system_data(A: Any, B: Any, K0: Any, x0: Any, times: Any,
                       noise: Callable[[float], Any] | None = None, *, rtol: float = 1e-12,
                       atol: float = 1e-14) -> IntervalData:
    """Exact data of ``xi' = A xi + B u`` under ``u = -K0 xi + noise(t)``: a reference.

    The integrals are extra states of the same ODE, integrated with
    :func:`scipy.integrate.solve_ivp` (DOP853) restarted at every interval
    boundary (``times``), so the data are accurate to about ``rtol``.

    Parameters
    ----------
    A, B
        The system, ``m x m`` and ``m x r``.
    K0
        Behaviour policy gain, ``r x m``.
    x0
        ``xi(times[0])``.
    times
        Interval boundaries ``t_0 < t_1 < ... < t_l``.
    noise
        ``noise(t) -> (r,)`` exploration added to the input; default none.
    rtol, atol
        Tolerances of the integration.

    Returns
    -------
    IntervalData
        ``l`` rows.

    Examples
    --------
    >>> data = linear_system_data([[-1.0]], [[1.0]], [[0.0]], [1.0], [0.0, 1.0])
    >>> round(float(data.I_xixi[0, 0]), 10)        # int_0^1 e^-2t dt
    0.4323323584
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.atleast_2d(np.asarray(B, dtype=float))
    K0 = np.atleast_2d(np.asarray(K0, dtype=float))
    m, r = B.shape
    if A.shape != (m, m) or K0.shape != (r, m):
        raise ValueError(f"shapes do not fit: A {A.shape}, B {B.shape}, K0 {K0.shape} "
                         f"(want m x m, m x r, r x m)")
    times = np.asarray(times, dtype=float)
    if times.ndim != 1 or times.size < 2 or np.any(np.diff(times) <= 0):
        raise ValueError("times must be an increasing 1-D sequence of at least 2 boundaries")
    zero = np.zeros(r)

    def rhs(t: float, z: np.ndarray) -> np.ndarray:
        x = z[:m]
        u = -K0 @ x + (zero if noise is None else np.asarray(noise(t), dtype=float))
        return np.concatenate((A @ x + B @ u, np.kron(x, x), np.kron(x, u)))

    x = np.asarray(x0, dtype=float).reshape(m)
    rows: list[list[np.ndarray]] = [[], [], []]
    for t0, t1 in itertools.pairwise(times):
        z0 = np.concatenate((x, np.zeros(m * m + m * r)))
        sol = solve_ivp(rhs, (t0, t1), z0, method="DOP853", rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"integration failed on [{t0}, {t1}]: {sol.message}")
        z = sol.y[:, -1]
        rows[0].append(np.kron(z[:m], z[:m]) - np.kron(x, x))
        rows[1].append(z[m:m + m * m])
        rows[2].append(z[m + m * m:])
        x = z[:m]
    return IntervalData(*(np.array(rows_i) for rows_i in rows))
