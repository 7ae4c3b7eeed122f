"""The adaptive RBF neural-network inner loop of the paper (eqs. 41-60).

Sliding variable (:doc:`/paper`, section 3: eq. 46 as printed has a sign
slip that makes ``s = 0`` an unstable error dynamics)::

    e = q - q_r,   s = e_dot + Lambda e,   v = qr_dot - Lambda e,
    v_dot = qr_ddot - Lambda e_dot,         so  qd = s + v.

Control law (eq. 48), with the networks' estimates ``M_hat = W_M^T Z_M``,
``C_hat = W_C^T Z_C``, ``G_hat = W_G^T Z_G`` (eq. 53)::

    tau = M_hat v_dot + C_hat v + G_hat + tau_hat - K s

``tau_hat`` is the observer's estimate of ``tau_ext``, the torque the robot
spends on the environment (eq. 4, ``M qdd + C qd + G + tau_ext = tau``): it
is a load, so the controller *adds* it.

Update laws (eq. 60, as printed), with ``Gamma = Q^-1`` (scalar gains here)::

    W_M_dot = -gamma_M (Z_M v_dot s^T + sigma_M W_M)
    W_C_dot = -gamma_C (Z_C v s^T     + sigma_C W_C)
    W_G_dot = -gamma_G (Z_G s^T       + sigma_G W_G)

Why these signs (the Lyapunov argument)
---------------------------------------
Substituting ``qd = s + v`` into eq. (4) gives
``M s_dot + C s = tau - tau_ext - M v_dot - C v - G``, and with the control
law, writing ``W~ = W* - W_hat`` for the weight errors and
``e_tau = tau_ext - tau_hat``::

    M s_dot + C s + K s = -W~_M^T Z_M v_dot - W~_C^T Z_C v - W~_G^T Z_G - e_tau

(eq. 54, up to the networks' residual errors).  Take
``V = 1/2 s^T M s + 1/2 sum tr(W~^T Q W~)``.  Because ``M_dot - 2 C`` is
skew-symmetric (``C`` from Christoffel symbols), and because ``W*`` is
constant so ``W~_dot = -W_hat_dot`` (eq. 58 drops this minus sign)::

    V_dot = -s^T K s - s^T e_tau
            - tr[W~_M^T (Z_M v_dot s^T + Q_M W_hat_M_dot)] - (same for C with v, G with 1)

The update laws above make every bracket ``-sigma W_hat``, leaving
``V_dot = -s^T K s - s^T e_tau + sum sigma tr(W~^T W_hat)``, eq. (61), from
which Young's inequality gives the uniformly ultimate bound of eqs. (62)-(68)
(``k_i > 1/2`` absorbs ``-s^T e_tau``).  A one-joint sanity check of the
sign: gravity pulls the arm below the reference, so ``e < 0`` and ``s < 0``;
``W_G_dot = -gamma_G Z s`` is then positive and ``G_hat`` grows until it
holds the arm up.

Networks and their inputs
-------------------------
Each entry of a matrix gets its own weight vector (eq. 51 writes this as
block-diagonal basis matrices): ``M_hat_ij = w_M,ij . Z_q(q)``,
``G_hat_i = w_G,i . Z_q(q)`` and ``C_hat_ij = w_C,ij . [Z_q(q); Z_qd(qd)]``.
``M`` and ``G`` depend on ``q`` only, so their networks see ``q`` only; ``C``
is fed the paper's stacked basis ``[Z_q, Z_qd]`` (eq. 52), which is
*additive* in ``q`` and ``qd``.  The true ``C(q, qd)`` is linear in ``qd``
with ``q``-dependent coefficients, a product that an additive basis cannot
represent; a product basis ``Z_q (x) Z_qd`` could, but with 7 x 7 centres
over ``q`` and 5 x 5 over ``qd`` it has 1225 functions per entry (4900
weights for two joints, against 296).  The controller does not need the
true matrices: the update laws fit the torque the path needs (tracking
converges; the matrices do not, see
:func:`admittance.analysis.tracking.approximation_errors`).

The state is ``[W_M, W_C, W_G]`` flattened (C order, shapes
``(n, n, N_q)``, ``(n, n, N_q + N_qd)``, ``(n, N_q)``):
``n^2 (2 N_q + N_qd) + n N_q`` numbers, 590 for 7 x 7 and 5 x 5 centres.
:meth:`RBFController.split_weights` undoes the flattening.

Evaluation
----------
The laws are written once, on CasADi symbols (:meth:`RBFController._symbolic`):
with a CasADi ``xp`` the block returns those expressions, so a compiled
backend can trace it.  With numpy it evaluates the same expressions,
compiled once per pair of layers into two CasADi Functions called on
preallocated buffers.  That is the hot path of a tracking run: the engine
calls ``output`` once per output group (once per evaluation in Fig. 2 and
the tracking loops, where no loop runs through the partial-feedthrough
outputs) plus ``derivative``; an ``output`` call costs about 10 us
with the 590-weight networks, against about 30 us for the same law written
with numpy operations (measured on the project's 2-core machine), and a
20 s run at 1 ms takes about 10 s.
"""

from __future__ import annotations

import itertools
import types
from typing import Any

import casadi as ca
import numpy as np

from .block import Continuous
from .errors import BlockError
from .namespaces import BufferedFunction, SameInputs
from .rbf import RBFLayer

__all__ = ["BASES", "DEFAULT_GAINS", "MAX_CENTRES", "RBFController", "joint_layers",
           "paper_layers"]


#: Largest grid of RBF centres (centres per joint to the power of the joints) a scenario
#: may ask for: the networks have ``n^2 (2 N_q + N_qd) + n N_q`` weights.
MAX_CENTRES = 4096

#: The bases :func:`joint_layers` builds: a grid over all joints (the paper's), or a row
#: of one-joint Gaussians per joint (:meth:`RBFLayer.per_joint`).
BASES = ("grid", "per_joint")


def joint_layers(q_low: Any, q_high: Any, q_centres: int, qd_limit: float, qd_centres: int,
                 width_factor: float = 1.5, basis: str = "grid") -> tuple[RBFLayer, RBFLayer]:
    """The two Gaussian bases of the controller: the one layer builder of the toolbox.

    ``q`` centres: ``q_centres`` per joint over the box ``[q_low, q_high]``;
    ``qd`` centres: ``qd_centres`` per joint over ``[-qd_limit, qd_limit]``;
    widths ``width_factor`` spacings.  ``basis = "grid"`` puts them on a grid
    over all joints (:meth:`RBFLayer.grid`, ``q_centres ** n`` centres, the
    paper's basis); ``"per_joint"`` gives each joint its own row of Gaussians
    (:meth:`RBFLayer.per_joint`, ``n q_centres`` centres), the basis for
    more than two or three joints.

    Examples
    --------
    >>> zq, zqd = joint_layers([0.3, -2.6], [2.6, 0.3], 7, 6.0, 5)
    >>> zq.n_centres, zqd.n_centres
    (49, 25)
    >>> zq, zqd = joint_layers([-0.2] * 7, [0.2] * 7, 7, 6.0, 5, basis="per_joint")
    >>> zq.n_centres, zqd.n_centres               # a 7-joint grid would be 823,543 and 78,125
    (49, 35)
    """
    if basis not in BASES:
        raise ValueError(f"basis = {basis!r} is not allowed: choose one of "
                         f"{', '.join(map(repr, BASES))}")
    n = np.size(q_low)
    build = RBFLayer.grid if basis == "grid" else RBFLayer.per_joint
    return (build(q_low, q_high, q_centres, width_factor=width_factor),
            build([-qd_limit] * n, [qd_limit] * n, qd_centres, width_factor=width_factor))


def paper_layers(q_counts: int = 7, qd_counts: int = 5, qd_limit: float = 6.0,
                 width_factor: float = 1.5) -> tuple[RBFLayer, RBFLayer]:
    """The default bases for the paper's two-joint tracking scenario (Section IV-B).

    ``q`` centres: a ``q_counts``-per-joint grid over ``[0.3, 2.6] x [-2.6, 0.3]``,
    the box between ``q(0) = [2.6, -2.6]`` and the final ``q_d = [0.3, 0]``;
    ``qd`` centres: ``qd_counts`` per joint over ``[-qd_limit, qd_limit]``
    (the start-up transient reaches about 5 and 7 rad/s).  Widths are
    ``width_factor`` grid spacings.

    Examples
    --------
    >>> zq, zqd = paper_layers()
    >>> zq.n_centres, zqd.n_centres
    (49, 25)
    """
    return joint_layers([0.3, -2.6], [2.6, 0.3], q_counts, qd_limit, qd_counts, width_factor)


#: The controller's default gains (the paper gives none; see the tutorial): the
#: sliding-variable gain ``K`` (> 1/2, Theorem 1), ``Lambda`` and the adaptation and
#: sigma-modification gains of the three networks.  The scenario schema's
#: ``[inner_loop]`` defaults are the same numbers (a test checks it).
DEFAULT_GAINS = {"K": 10.0, "Lambda": 2.0, "gamma_M": 10.0, "gamma_C": 10.0,
                 "gamma_G": 200.0, "sigma_M": 1e-3, "sigma_C": 1e-3, "sigma_G": 1e-3}
_GAINS = {k: v for k, v in DEFAULT_GAINS.items() if k not in ("K", "Lambda")}


class RBFController(Continuous):
    """Adaptive neural-network tracking controller (paper eqs. 46-60).

    Parameters
    ----------
    q_layer : RBFLayer, optional
        Basis ``Z_q`` over the joint angles (``dimension`` = number of
        joints ``n``).  Default: :func:`paper_layers` (7 x 7 centres).
    qd_layer : RBFLayer, optional
        Basis ``Z_qd`` over the joint velocities, used by the ``C`` network.
        Default: :func:`paper_layers` (5 x 5 centres over +-6 rad/s).
    K : float or array_like
        Sliding-variable gain ``diag(k_i)``, ``k_i > 1/2`` (eq. 48); default 10.
    Lambda : float or array_like
        ``diag(lambda_i)``, ``lambda_i > 0`` (eq. 46) [1/s]; default 2.
    gamma_M, gamma_C, gamma_G : float
        Adaptation gains ``Q^-1`` (``Q = I / gamma``), ``>= 0``; default 10, 10, 200.
        ``0`` freezes that network (the limit ``Q -> infinity``).
    sigma_M, sigma_C, sigma_G : float
        sigma-modification, ``>= 0`` (``0`` switches it off); default ``1e-3``.
    name : str, optional
        Block name.

    Notes
    -----
    Inputs (``n``-vectors): ``q``, ``qd`` (measured), ``q_r``, ``qd_r``,
    ``qdd_r`` (reference and its derivatives) and ``tau_hat`` (the
    observer's estimate of ``tau_ext``; default zero, so it may be left
    unconnected).  Outputs: ``tau`` (feeds through from every input),
    ``M_hat`` ``(n, n)`` and ``G_hat`` (from ``q``), ``C_hat`` ``(n, n)``
    (from ``q``, ``qd``), the sliding variable ``s`` (from ``q``, ``qd``,
    ``q_r``, ``qd_r``) and ``weight_norms`` ``(3,)`` =
    ``[||W_M||_F, ||W_C||_F, ||W_G||_F]`` (state only).  The control law and
    update laws are in the module documentation, with the sign derivation.

    With numpy the block evaluates a compiled CasADi graph (module
    documentation, "Evaluation"); with a CasADi ``xp`` it returns the
    symbolic expressions.  Every numeric parameter can be overridden at ``simulate(params=...)``
    time and is validated then; a replacement layer must have the same
    number of centres and dimension (the state size is fixed).

    Examples
    --------
    >>> import numpy as np
    >>> from admittance.blocks import evaluate_block
    >>> from admittance.blocks.rbf_controller import RBFController
    >>> ctrl = RBFController()
    >>> ctrl.state_shape, ctrl.outputs["weight_norms"].feedthrough
    ((590,), ())
    >>> u = {"q": [2.6, -2.6], "qd": [0.0, 0.0], "q_r": [0.5, 0.3],
    ...      "qd_r": [-0.2, -0.3], "qdd_r": [0.2, 0.3]}
    >>> ev = evaluate_block(ctrl, inputs=u)        # weights zero: tau = -K s
    >>> ev["s"], ev["tau"]
    (array([ 4.4, -5.5]), array([-44.,  55.]))
    """

    #: Largest network (weights) a traced diagram inlines as scalar expressions; larger
    #: ones are called as matrix functions (:meth:`_traced`).
    INLINE_WEIGHTS = 1000

    def __init__(self, q_layer: RBFLayer | None = None, qd_layer: RBFLayer | None = None, *,
                 K: Any = DEFAULT_GAINS["K"], Lambda: Any = DEFAULT_GAINS["Lambda"],
                 gamma_M: float = DEFAULT_GAINS["gamma_M"],
                 gamma_C: float = DEFAULT_GAINS["gamma_C"],
                 gamma_G: float = DEFAULT_GAINS["gamma_G"],
                 sigma_M: float = DEFAULT_GAINS["sigma_M"],
                 sigma_C: float = DEFAULT_GAINS["sigma_C"],
                 sigma_G: float = DEFAULT_GAINS["sigma_G"], name: str | None = None):
        super().__init__(name)
        if q_layer is None or qd_layer is None:
            dq, dqd = paper_layers()
            q_layer = dq if q_layer is None else q_layer
            qd_layer = dqd if qd_layer is None else qd_layer
        for key, layer in (("q_layer", q_layer), ("qd_layer", qd_layer)):
            if not isinstance(layer, RBFLayer):
                raise BlockError(f"parameter '{key}' must be an RBFLayer, got "
                                 f"{type(layer).__name__}", block=self.name)
        n = q_layer.dimension
        if qd_layer.dimension != n:
            raise BlockError(f"parameter 'qd_layer' has dimension {qd_layer.dimension}, but "
                             f"q_layer has {n} (one coordinate per joint for both)",
                             block=self.name)
        self._n = n
        self._nq, self._nqd = q_layer.n_centres, qd_layer.n_centres
        nc = self._nq + self._nqd
        self._sizes = (n * n * self._nq, n * n * nc, n * self._nq)
        self._cuts = (self._sizes[0], self._sizes[0] + self._sizes[1])
        for port, unit in (("q", "rad"), ("qd", "rad/s"), ("q_r", "rad"), ("qd_r", "rad/s"),
                           ("qdd_r", "rad/s^2")):
            self.add_input(port, n, unit=unit)
        self.add_input("tau_hat", n, unit="N m", default=np.zeros(n),
                       description="observer estimate of tau_ext (a load, eq. 4)")
        self.add_output("tau", n, unit="N m", description="actuator torque (eq. 48)")
        self.add_output("M_hat", (n, n), unit="kg m^2", feedthrough=("q",),
                        description="network estimate of M(q)")
        self.add_output("C_hat", (n, n), unit="kg m^2/s", feedthrough=("q", "qd"),
                        description="network estimate of C(q, qd)")
        self.add_output("G_hat", n, unit="N m", feedthrough=("q",),
                        description="network estimate of G(q)")
        self.add_output("s", n, unit="rad/s", feedthrough=("q", "qd", "q_r", "qd_r"),
                        description="sliding variable e_dot + Lambda e")
        self.add_output("weight_norms", 3, feedthrough=(),
                        description="Frobenius norms of W_M, W_C, W_G")
        self.declare_state(sum(self._sizes), 0.0)
        values = {"q_layer": q_layer, "qd_layer": qd_layer, "K": K, "Lambda": Lambda,
                  "gamma_M": gamma_M, "gamma_C": gamma_C, "gamma_G": gamma_G,
                  "sigma_M": sigma_M, "sigma_C": sigma_C, "sigma_G": sigma_G}
        for key, value in values.items():
            self.add_parameter(key, self.check_parameter(key, value))
        self._compiled: dict[tuple, tuple] = {}
        self._bases_memo = SameInputs()

    @property
    def n(self) -> int:
        """Number of joints."""
        return self._n

    # -- parameters -------------------------------------------------------------------
    def check_parameter(self, name: str, value: Any) -> Any:
        """Validate a parameter (at construction and for ``simulate(params=...)``)."""
        n = self._n
        if name in ("q_layer", "qd_layer"):
            want = self._nq if name == "q_layer" else self._nqd
            if not isinstance(value, RBFLayer) or value.n_centres != want \
                    or value.dimension != n:
                raise BlockError(f"parameter '{name}' must be an RBFLayer with {want} centres "
                                 f"of dimension {n} (the state size is fixed), got {value!r}",
                                 block=self.name)
            return value
        if name in ("K", "Lambda"):
            try:
                arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
            except (TypeError, ValueError):
                raise BlockError(f"parameter '{name}' must be a scalar or {n} per-joint "
                                 f"values, got {value!r}", block=self.name) from None
            low, rule = (0.5, "> 1/2 (eq. 48)") if name == "K" else (0.0, "> 0 (eq. 46)")
            if not np.all(np.isfinite(arr)) or np.any(arr <= low):
                raise BlockError(f"parameter '{name}' = {value!r} is not allowed: every entry "
                                 f"must be finite and {rule}", block=self.name)
            return arr
        if name in _GAINS:
            try:
                val = float(value)
            except (TypeError, ValueError):
                raise BlockError(f"parameter '{name}' must be a real scalar, got {value!r}",
                                 block=self.name) from None
            if not np.isfinite(val) or val < 0:
                what = "adaptation gain 1/Q" if name.startswith("gamma") else "sigma"
                raise BlockError(f"parameter '{name}' = {value!r} is not allowed: the {what} "
                                 "must be finite and >= 0 (0 switches it off)",
                                 block=self.name)
            return val
        return super().check_parameter(name, value)

    # -- helpers ----------------------------------------------------------------------
    def split_weights(self, x: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(W_M, W_C, W_G)`` from a state (``(..., n_states)``, e.g. a logged history).

        Shapes ``(..., n, n, N_q)``, ``(..., n, n, N_q + N_qd)``, ``(..., n, N_q)``;
        ``M_hat[i, j] = W_M[i, j] . Z_q(q)``.
        """
        x = np.asarray(x, dtype=float)
        n, nq, nc = self._n, self._nq, self._nq + self._nqd
        a, b = self._cuts
        lead = x.shape[:-1]
        return (x[..., :a].reshape(*lead, n, n, nq), x[..., a:b].reshape(*lead, n, n, nc),
                x[..., b:].reshape(*lead, n, nq))

    def _symbolic(self, x: Any, u: tuple, p: Any, derivative: bool,
                  bases: Any = None) -> Any:
        """The control law (or, with ``derivative``, the update laws) on CasADi columns.

        ``x`` and ``u`` are SX or MX columns; ``p`` holds the layers and the gains
        (numbers or symbols); ``bases``, when given, is ``[Z_q; Z_qd]`` evaluated
        already (else the layers are evaluated at ``q`` and ``qd``).  Returns
        ``(tau, M_hat, C_hat, G_hat, s, weight_norms)`` or the state derivative.
        """
        n, nq = self._n, self._nq
        nc = nq + self._nqd
        a, b = self._cuts
        q, qd, q_r, qd_r, qdd_r, tau_hat = u
        lam = _column(p.Lambda)
        e, ed = q - q_r, qd - qd_r
        s, v, vd = ed + lam * e, qd_r - lam * e, qdd_r - lam * ed
        if bases is None:
            zq = p.q_layer(q, xp=ca)
            zc = ca.vertcat(zq, p.qd_layer(qd, xp=ca))
        else:
            zq, zc = bases[:nq], bases

        # The weights of entry ij are x[ij*N : (ij+1)*N] (row-major (n, n, N)), so
        # CasADi's column-major reshape to N x n^2 is W^T without moving a number:
        # the laws are written on W^T, and the matrix graph (MX) has no transposes
        # of the big matrices, only of n x n ones.
        def flat(matrix):  # row-major vec of a small matrix, as numpy's reshape(-1)
            return ca.reshape(matrix.T, -1, 1)

        if derivative:
            # -gamma (Z a^T + sigma W), with -gamma folded into the short vector a
            # and into one coefficient of W: three operations per weight, not four
            # The outer products Z a^T as kron(a^T, Z): the same numbers, but in C a
            # loop over Z for each entry of a, where a matrix product of a column by
            # a row runs an inner loop of length one per weight (a third of the
            # 7-joint loop's compiled time).
            am, ac, ag = -p.gamma_M * flat(s @ vd.T), -p.gamma_C * flat(s @ v.T), -p.gamma_G * s
            dm = ca.reshape(ca.kron(am.T, zq), -1, 1) - (p.gamma_M * p.sigma_M) * x[:a]
            dc = ca.reshape(ca.kron(ac.T, zc), -1, 1) - (p.gamma_C * p.sigma_C) * x[a:b]
            dg = ca.reshape(ca.kron(ag.T, zq), -1, 1) - (p.gamma_G * p.sigma_G) * x[b:]
            return ca.vertcat(dm, dc, dg)
        M = ca.reshape(zq.T @ ca.reshape(x[:a], nq, n * n), n, n).T
        C = ca.reshape(zc.T @ ca.reshape(x[a:b], nc, n * n), n, n).T
        G = (zq.T @ ca.reshape(x[b:], nq, n)).T
        tau = M @ vd + C @ v + G + tau_hat - _column(p.K) * s
        norms = ca.vertcat(ca.norm_2(x[:a]), ca.norm_2(x[a:b]), ca.norm_2(x[b:]))
        return tau, M, C, G, s, norms

    def _numeric(self, p: Any) -> tuple[_Packed, _Packed]:
        """Compiled output and derivative for the layers in ``p`` (built once per pair).

        Both take the weights ``x`` and one packed vector ``[q, qd, q_r, qd_r,
        qdd_r, tau_hat, K, Lambda, gamma_M, gamma_C, gamma_G, sigma_M, sigma_C,
        sigma_G]``; the output function returns ``[tau, vec(M_hat), vec(C_hat),
        G_hat, s, weight_norms]`` (row-major ``vec``).  Packing makes a call
        three copies instead of sixteen.
        """
        key = (id(p.q_layer), id(p.qd_layer))
        found = self._compiled.get(key)
        if found is None:
            # MX for the full networks: a few dozen matrix operations, which CasADi's MX
            # machine runs ~1.7x faster than the ~4000 scalar instructions of SX.  A tiny
            # network (a frozen one needs no more) has so few that SX wins ~4x.
            kind = ca.MX if sum(self._sizes) > 100 else ca.SX
            out, der = self._functions(p, kind)
            # The layers are kept with their functions, so their ids stay unique.
            found = self._compiled[key] = (p.q_layer, p.qd_layer, _Packed(out), _Packed(der))
        return found[2], found[3]

    def _functions(self, p: Any, kind: Any, norms: bool = True, bases: bool = False
                   ) -> tuple[ca.Function, ca.Function]:
        """The packed output and derivative of the layers in ``p``, on ``kind`` (SX or MX)
        symbols (see :meth:`_numeric` for the packing); without the weight norms at the
        end of the output when ``norms`` is false; with ``bases`` the evaluated bases
        ``[Z_q; Z_qd]`` are their second input (:meth:`_traced` shares them)."""
        n, nx = self._n, sum(self._sizes)
        # The weights are an input of their own: in generated C a call then
        # reads them where they are (a pointer into the diagram's state), where
        # packing them with the short inputs copied 6,860 numbers twice per RK4
        # stage on the 7-joint loop.
        x, sym = kind.sym("x", nx), kind.sym("z", 8 * n + 6)
        cuts = np.cumsum([0, *[n] * 8, 6])
        *u, K, lam, gains = (sym[int(a):int(b)] for a, b in itertools.pairwise(cuts))
        par = types.SimpleNamespace(q_layer=p.q_layer, qd_layer=p.qd_layer, K=K, Lambda=lam,
                                    **{g: gains[i] for i, g in enumerate(_GAINS)})
        zb = kind.sym("bases", self._nq + self._nqd) if bases else None
        head = [x, zb] if bases else [x]
        tau, M, C, G, s, weight_norms = self._symbolic(x, u, par, False, zb)
        # A scalar graph calls them as one node each (see _traced): inlined, they
        # would be the scalar expansion the kernels exist to avoid.  A matrix graph
        # takes their few dozen matrix operations in: its C then writes the update
        # laws straight into the right-hand side's output, one copy of the 6,860
        # weights' derivatives per stage fewer (the Panda's step 9 % faster).
        opts = {"always_inline": True} if kind is ca.MX else {"never_inline": True}
        out = ca.Function("rbf_output", [*head, sym], [ca.vertcat(
            tau, ca.reshape(M.T, -1, 1), ca.reshape(C.T, -1, 1), G, s,
            *([weight_norms] if norms else []))], opts)
        der = ca.Function("rbf_derivative", [*head, sym], [self._symbolic(x, u, par, True, zb)],
                          opts)
        return out, der

    def _kernels(self, p: Any, kind: Any) -> tuple[ca.Function, ca.Function]:
        """The packed functions a traced diagram calls, on the graph's own kind (built
        once per layer pair and kind).  Measured at 1024 centres (one evaluation of the
        derivative on buffers): the MX function 31-43 us, the SX one 165-192 us; but an
        SX graph calling an MX function is slower still, so each graph calls its own."""
        key = ("kernels", kind.__name__, id(p.q_layer), id(p.qd_layer))
        found = self._compiled.get(key)
        if found is None:
            found = self._compiled[key] = (p.q_layer, p.qd_layer,
                                           *self._functions(p, kind, norms=False,
                                                            bases=True))
        return found[2], found[3]

    def _traced(self, x: Any, u: tuple, p: Any, derivative: bool) -> Any:
        """The laws on a traced diagram's symbols: inlined, or as calls of the networks.

        Up to :attr:`INLINE_WEIGHTS` weights the expressions are inlined
        (:meth:`_symbolic`): a scalar graph with common subexpressions merged
        is fastest there.  A larger network is one call of its packed functions
        (:meth:`_kernels`): on an ``MX`` graph the matrix functions of
        :meth:`_numeric` (a few dozen matrix operations, taken into the graph),
        on an ``SX`` graph their scalar twins (called, not expanded); the traced
        graph grows with the number of layers, not of centres.
        """
        if sum(self._sizes) <= self.INLINE_WEIGHTS:
            return self._symbolic(x, u, p, derivative)
        out, der = self._kernels(p, ca.MX if isinstance(x, ca.MX) else ca.SX)
        packed = ca.vertcat(*u, _column(p.K), _column(p.Lambda),
                            *(getattr(p, g) for g in _GAINS))
        zb = self._traced_bases(u, p)
        if derivative:
            return der(x, zb, packed)
        y = out(x, zb, packed)
        n, nn = self._n, self._n * self._n
        # The weight norms outside the call: the graph then drops them where only
        # tau is used (every RK4 stage), where in the call they cost 3 x 6,860
        # multiply-adds a stage on 7 joints (an eighth of the compiled step).
        a, b = self._cuts
        norms = ca.vertcat(ca.norm_2(x[:a]), ca.norm_2(x[a:b]), ca.norm_2(x[b:]))
        return (y[:n], ca.reshape(y[n:n + nn], n, n).T,
                ca.reshape(y[n + nn:n + 2 * nn], n, n).T, y[n + 2 * nn:2 * n + 2 * nn],
                y[2 * n + 2 * nn:3 * n + 2 * nn], norms)

    def _traced_bases(self, u: tuple, p: Any) -> Any:
        """``[Z_q(q); Z_qd(qd)]`` on the trace's symbols, shared by the output and the
        derivative of the same evaluation
        (:class:`~admittance.blocks.namespaces.SameInputs`): one evaluation of the
        Gaussians where each kernel evaluated its own (168 ``exp`` per RK4 stage on
        the 7-joint loop)."""
        return self._bases_memo((u[0], u[1], p.q_layer, p.qd_layer), lambda: ca.vertcat(
            p.q_layer(u[0], xp=ca), p.qd_layer(u[1], xp=ca)))

    # -- block methods ----------------------------------------------------------------
    def output(self, t, x, u, p, xp):
        if xp is not np:  # traced: SX kernels per layer; numpy: the packed MX functions
            return self._traced(x, u, p, derivative=False)
        n = self._n
        y = self._numeric(p)[0](x, u, p)
        nn = n * n
        return (y[:n], y[n:n + nn].reshape(n, n), y[n + nn:n + 2 * nn].reshape(n, n),
                y[n + 2 * nn:2 * n + 2 * nn], y[2 * n + 2 * nn:3 * n + 2 * nn], y[-3:])

    def derivative(self, t, x, u, p, xp):
        if xp is not np:  # as in output
            return self._traced(x, u, p, derivative=True)
        return self._numeric(p)[1](x, u, p)


def _column(value: Any) -> Any:
    # A numpy parameter vector times an SX would become an object array: make it a DM.
    return ca.DM(value) if isinstance(value, np.ndarray) else value


class _Packed:
    """A function of the weights and the packed short inputs, on buffers (not re-entrant)."""

    def __init__(self, fn: ca.Function):
        self._fn = BufferedFunction(fn)
        self._x, self._in = self._fn.args
        self._out = self._fn.res[0]

    def __call__(self, x: np.ndarray, u: tuple, p: Any) -> np.ndarray:
        self._x[:] = x
        np.concatenate((*u, p.K, p.Lambda, (p.gamma_M, p.gamma_C, p.gamma_G, p.sigma_M,
                                             p.sigma_C, p.sigma_G)), out=self._in)
        self._fn.evaluate()
        # A copy: the buffer is overwritten by the next call, the engine keeps outputs.
        return self._out.copy()
