"""The reference loop of the speed comparison, as plain functions.

The cut-down Fig. 2 loop of the project's benchmark description: the Table I
two-link arm, a joint-space damping-stiffness environment, a PD + gravity +
estimate-feedforward controller and the generalized-momentum observer.  The
five block functions below are what every implementation wraps, so each
evaluates the same arithmetic; :func:`monolithic_rhs` is the hand-written
single right-hand side.
"""

from __future__ import annotations

import numpy as np

m1 = m2 = 2.0
l1 = l2 = 0.20
lc1, lc2 = l1 / 2, l2 / 2
I1 = I2 = 0.027
g0 = 9.81
CE, GE = 0.01, 1.0
Q0 = np.array([0.3, 0.3])
KP, KD = 100.0, 20.0
L1, L2 = 50.0, -2500.0
T_END = 10.0
X0 = np.array([2.6, -2.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
RTOL, ATOL = 1e-6, 1e-8
T_OUT = np.linspace(0.0, T_END, 1001)

# Answers of the reference description (DOP853, rtol = atol = 1e-12).
Q_FINAL = np.array([0.30001129841, 1.70069026e-05])
MAX_OBS_ERR_2_10 = 9.9043e-4

A1 = m1 * lc1**2 + I1 + m2 * (l1**2 + lc2**2) + I2
A2 = m2 * l1 * lc2
A3 = m2 * lc2**2 + I2
G1C = (m1 * lc1 + m2 * l1) * g0
G2C = m2 * lc2 * g0


def mass(q):
    c2 = np.cos(q[1])
    m12 = A3 + A2 * c2
    return np.array([[A1 + 2 * A2 * c2, m12], [m12, A3]])


def coriolis(q, qd):
    h = -A2 * np.sin(q[1])
    return np.array([[h * qd[1], h * (qd[0] + qd[1])], [-h * qd[0], 0.0]])


def gravity(q):
    c12 = np.cos(q[0] + q[1])
    return np.array([G1C * np.cos(q[0]) + G2C * c12, G2C * c12])


def reference(t):
    e = np.exp(-t)
    return np.array([0.3 + 0.2 * e, 0.3 * e])


def environment(q, qd):
    return CE * qd + GE * (q - Q0)


def controller(qr, q, qd, tau_hat):
    return gravity(q) + KP * (qr - q) - KD * qd + tau_hat


def robot_deriv(x, tau, tau_ext):
    q, qd = x[:2], x[2:]
    qdd = np.linalg.solve(mass(q), tau - coriolis(q, qd) @ qd - gravity(q) - tau_ext)
    return np.concatenate((qd, qdd))


def observer_deriv(z, q, qd, tau):
    p_hat, tau_hat = z[:2], z[2:]
    r = mass(q) @ qd - p_hat
    u = tau + coriolis(q, qd).T @ qd - gravity(q)
    return np.concatenate((u - tau_hat + L1 * r, L2 * r))


def monolithic_rhs(t, x):
    q, qd, p_hat, tau_hat = x[0:2], x[2:4], x[4:6], x[6:8]
    M = mass(q)
    C = coriolis(q, qd)
    G = gravity(q)
    tau_ext = CE * qd + GE * (q - Q0)
    tau = G + KP * (reference(t) - q) - KD * qd + tau_hat
    qdd = np.linalg.solve(M, tau - C @ qd - G - tau_ext)
    r = M @ qd - p_hat
    u = tau + C.T @ qd - G
    return np.concatenate((qd, qdd, u - tau_hat + L1 * r, L2 * r))


def chained_rhs(t, x):
    """The five block functions chained by hand: the blocks' own cost, no framework."""
    q, qd, z = x[0:2], x[2:4], x[4:8]
    tau = controller(reference(t), q, qd, z[2:4])
    return np.concatenate((robot_deriv(x[0:4], tau, environment(q, qd)),
                           observer_deriv(z, q, qd, tau)))


def metrics(t, q, qd, tau_hat):
    """Final ``q`` and the largest observer error on [2, 10] s."""
    t, q, qd, tau_hat = (np.asarray(a) for a in (t, q, qd, tau_hat))
    tau_ext = CE * qd + GE * (q - Q0)
    sel = (t >= 2.0 - 1e-12) & (t <= T_END + 1e-12)
    return q[-1], float(np.max(np.abs(tau_hat[sel] - tau_ext[sel])))
