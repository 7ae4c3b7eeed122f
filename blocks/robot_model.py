"""Symbolic rigid-body dynamics of a serial arm: n planar links, or a URDF.

:class:`ArmModel` derives the planar n-link arm below from
:class:`ArmParameters`; :meth:`ArmModel.from_urdf` builds the same interface
for a serial chain of a URDF (:mod:`admittance.blocks.urdf_model`).

The arm has revolute joints about parallel ``z`` axes and links in the ``x-y``
plane; joint angle ``q_i`` is measured relative to the previous link (``q_1``
from the ``+X`` axis).  The dynamics are derived with CasADi ``SX`` symbols from
the Lagrangian ``L = T - V`` and follow the convention of the paper (eq. 4)::

    M(q) qdd + C(q, qd) qd + G(q) + tau_ext = tau

``C`` is built from the Christoffel symbols of the first kind, so that
``Mdot = C + C^T`` and ``Mdot - 2 C`` is skew-symmetric.

Every quantity is available three ways on an :class:`ArmModel`:

* ``model.expressions[name]``: the ``SX`` expression in ``model.symbols``;
* ``model.functions[name]``: a compiled :class:`casadi.Function`.  CasADi
  Functions accept numeric *and* symbolic (``SX`` or ``MX``) arguments, so a
  later backend (an optimiser, an integrator) can compose them directly, e.g.
  ``model.functions["M"](casadi.MX.sym("q", 2))`` returns an ``MX`` matrix;
* numpy wrappers (``model.M(q)``, ``model.qdd(q, qd, tau, tau_ext)``, ...) that
  check shapes and return float64 arrays, vectors being 1-D.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .urdf_model import UrdfArm

__all__ = ["ArmModel", "ArmParameters", "generate_arm_model"]

_LINK_FIELDS = ("masses", "lengths", "com", "inertias")
# Outputs returned 2-D even when they have one column (M, C of a one-joint arm).
_MATRICES = ("M", "C", "J", "J_pose", "rotation", "J_spatial")


def _real(name: str, value: object) -> float:
    try:
        out = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not a real number") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} = {out!r} is not allowed: it must be finite")
    return out


def _reals(name: str, values: object) -> tuple[float, ...]:
    if isinstance(values, str | bytes) or not isinstance(values, Sequence | np.ndarray):
        raise ValueError(f"{name} = {values!r} must be a 1-D sequence of real numbers")
    arr = np.asarray(values, dtype=object)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    return tuple(_real(f"{name}[{i}]", v) for i, v in enumerate(arr))


@dataclass(frozen=True)
class ArmParameters:
    """Physical parameters of an n-link planar arm (SI units).

    Parameters
    ----------
    masses : sequence of float
        Link masses ``m_i > 0`` [kg].
    lengths : sequence of float
        Link lengths ``l_i > 0`` [m] (joint to joint).
    com : sequence of float
        Distance ``c_i`` of link ``i``'s centre of mass from its proximal joint,
        along the link, ``0 <= c_i <= l_i`` [m].
    inertias : sequence of float
        Moments of inertia about the centre of mass, ``z`` axis, ``I_i >= 0``
        [kg m^2].  ``M(q)`` is guaranteed positive definite when every
        ``I_i > 0``; with point masses at the joints it may be singular.
    gravity : float
        Gravitational acceleration magnitude ``g >= 0`` [m/s^2].
    gravity_direction : 2-sequence of float
        Direction of gravity in the plane, normalised on construction.  The
        default ``(0, -1)`` means the arm moves in a vertical plane.

    Notes
    -----
    All sequences are stored as tuples of floats; invalid values raise
    :class:`ValueError` naming the parameter, the index and the allowed range.

    Examples
    --------
    >>> p = ArmParameters.table1()
    >>> p.n, p.masses, p.com
    (2, (2.0, 2.0), (0.1, 0.1))
    """

    masses: Sequence[float]
    lengths: Sequence[float]
    com: Sequence[float]
    inertias: Sequence[float]
    gravity: float = 9.81
    gravity_direction: Sequence[float] = field(default=(0.0, -1.0))

    def __post_init__(self) -> None:
        vals = {name: _reals(name, getattr(self, name)) for name in _LINK_FIELDS}
        n = len(vals["masses"])
        if n < 1:
            raise ValueError("masses must have at least one entry (n >= 1 links)")
        for name in _LINK_FIELDS[1:]:
            if len(vals[name]) != n:
                raise ValueError(
                    f"{name} has {len(vals[name])} entries but masses has {n}; "
                    "masses, lengths, com and inertias must all have the same length n >= 1"
                )
        for i in range(n):
            m, l, c, inertia = (vals[name][i] for name in _LINK_FIELDS)
            if m <= 0.0:
                raise ValueError(f"masses[{i}] = {m!r} is not allowed: masses must be > 0")
            if l <= 0.0:
                raise ValueError(f"lengths[{i}] = {l!r} is not allowed: lengths must be > 0")
            if not 0.0 <= c <= l:
                raise ValueError(
                    f"com[{i}] = {c!r} is not allowed: com must lie in [0, lengths[{i}]] "
                    f"= [0, {l!r}]"
                )
            if inertia < 0.0:
                raise ValueError(
                    f"inertias[{i}] = {inertia!r} is not allowed: inertias must be >= 0"
                )
        g = _real("gravity", self.gravity)
        if g < 0.0:
            raise ValueError(f"gravity = {g!r} is not allowed: gravity must be >= 0")
        d = _reals("gravity_direction", self.gravity_direction)
        norm = math.hypot(*d) if len(d) == 2 else 0.0
        if len(d) != 2 or norm == 0.0:
            raise ValueError(
                f"gravity_direction = {d!r} is not allowed: it must be a nonzero 2-vector"
            )
        # frozen dataclass: object.__setattr__ is the sanctioned way to normalise fields.
        for name in _LINK_FIELDS:
            object.__setattr__(self, name, vals[name])
        object.__setattr__(self, "gravity", g)
        object.__setattr__(self, "gravity_direction", (d[0] / norm, d[1] / norm))

    @property
    def n(self) -> int:
        """Number of links (= joints)."""
        return len(self.masses)

    @classmethod
    def table1(cls, com_fraction: float = 0.5, gravity: float = 9.81) -> ArmParameters:
        """Two-link arm of the paper's Table I.

        ``m1 = m2 = 2.0 kg``, ``l1 = l2 = 0.20 m``, ``I1 = I2 = 0.027 kg m^2``;
        the centres of mass sit at ``com_fraction`` of each link length.
        """
        lengths = (0.20, 0.20)
        return cls(
            masses=(2.0, 2.0),
            lengths=lengths,
            com=tuple(com_fraction * l for l in lengths),
            inertias=(0.027, 0.027),
            gravity=gravity,
        )


class _Evaluator:
    """Call a casadi Function on preallocated numpy buffers.

    A plain ``fn(np_array)`` call spends ~50 us converting arguments through
    SWIG; ``Function.buffer`` evaluates in place in ~2 us.  Each thread gets
    its own buffers (made on its first call), so one model may serve
    simulations running in several threads.
    """

    def __init__(self, fn: ca.Function, matrix: bool = False) -> None:
        self._fn = fn
        self._matrix = matrix
        self._local = threading.local()

    def _buffers(self) -> tuple[list[np.ndarray], np.ndarray, Any]:
        fn = self._fn
        args = [np.zeros(fn.size1_in(i)) for i in range(fn.n_in())]
        rows, cols = fn.size_out(0)
        # Vectors come back 1-D; matrices (also n x 1 ones, e.g. M of a
        # one-link arm) 2-D, column-major as casadi writes them.
        out = np.zeros((rows, cols), order="F") if self._matrix else np.zeros(rows)
        buf, evaluate = fn.buffer()
        for i, arg in enumerate(args):
            buf.set_arg(i, memoryview(arg))
        buf.set_res(0, memoryview(out.reshape(-1, order="F")))
        self._local.state = state = (args, out, evaluate, buf)
        return state

    def __call__(self, *args: np.ndarray) -> np.ndarray:
        try:
            bufs, out, evaluate, _ = self._local.state
        except AttributeError:  # this thread's first call
            bufs, out, evaluate, _ = self._buffers()
        for buf, arg in zip(bufs, args):
            buf[:] = arg
        evaluate()
        return out.copy(order="C")


class ArmModel:
    """Symbolic and numeric dynamics of a planar serial arm.

    Parameters
    ----------
    params : ArmParameters
        Physical parameters; the model is derived once, in the constructor.

    Attributes
    ----------
    params : ArmParameters
    n : int
        Number of joints.
    symbols : dict[str, casadi.SX]
        ``q``, ``qd``, ``tau``, ``tau_ext`` (each ``n x 1``).
    expressions : dict[str, casadi.SX]
        ``M``, ``C``, ``C_qd`` (``C qd``), ``Ct_qd`` (``C^T qd``), ``G``,
        ``kappa``, ``kappa_pose``, ``J``, ``J_pose``, ``Jdot_qd``, ``forward_dynamics``,
        ``kinetic_energy``, ``potential_energy``, ``energy`` in terms of :attr:`symbols`.
    functions : dict[str, casadi.Function]
        The same keys, compiled; inputs are the subset of ``(q, qd, tau,
        tau_ext)`` each expression uses, in that order.  They accept numbers,
        ``DM``, ``SX`` or ``MX`` arguments, so they can be embedded in other
        CasADi graphs.

    Examples
    --------
    >>> import numpy as np
    >>> model = ArmModel(ArmParameters.table1())
    >>> np.round(model.M([0, 0]), 4)
    array([[0.254, 0.087],
           [0.087, 0.047]])
    >>> np.round(model.G([0, 0]), 4)
    array([7.848, 1.962])
    >>> model.kappa([0, np.pi / 2]).round(4)
    array([0.2, 0.2])
    >>> model.functions["M"](ca.SX.sym("q", 2)).shape
    (2, 2)
    """

    def __init__(self, params: ArmParameters) -> None:
        if not isinstance(params, ArmParameters):
            raise TypeError(f"params must be an ArmParameters, got {type(params).__name__}")
        self.params = params
        n = self.n = params.n
        q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
        tau, tau_ext = ca.SX.sym("tau", n), ca.SX.sym("tau_ext", n)
        g, (dx, dy) = params.gravity, params.gravity_direction

        # Forward kinematics: absolute link angle is the cumulative joint sum.
        joint = ca.SX.zeros(2)
        angle = ca.SX(0)
        T, V = ca.SX(0), ca.SX(0)
        for i in range(n):
            angle = angle + q[i]
            u = ca.vertcat(ca.cos(angle), ca.sin(angle))
            p_c = joint + params.com[i] * u
            v_c = ca.jtimes(p_c, q, qd)  # v = (dp/dq) qd
            omega = ca.sum1(qd[: i + 1])
            T += 0.5 * params.masses[i] * ca.dot(v_c, v_c) + 0.5 * params.inertias[i] * omega**2
            V -= params.masses[i] * g * (dx * p_c[0] + dy * p_c[1])
            joint = joint + params.lengths[i] * u
        kappa = joint
        kappa_pose = ca.vertcat(kappa, angle)

        # T is quadratic in qd, so its Hessian is M(q) exactly.  Rebuilding it from
        # the lower triangle makes M symmetric bit-for-bit, not just to rounding.
        M = ca.tril2symm(ca.tril(ca.hessian(T, qd)[0]))
        # dM[i] = dM/dq_i; C_kj = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) qd_i.
        dM = [ca.reshape(ca.jacobian(ca.vec(M), q[i]), n, n) for i in range(n)]
        C = ca.SX.zeros(n, n)
        for k in range(n):
            for j in range(n):
                C[k, j] = sum(
                    0.5 * (dM[i][k, j] + dM[j][k, i] - dM[k][i, j]) * qd[i] for i in range(n)
                )
        G = ca.gradient(V, q)
        J = ca.jacobian(kappa, q)
        symbols = {"q": q, "qd": qd, "tau": tau, "tau_ext": tau_ext}
        expressions = arm_expressions(symbols, M, C, G, kappa, kappa_pose, J, T, V)
        self._compile(symbols, expressions)

    def _compile(self, symbols: dict[str, ca.SX], expressions: dict[str, ca.SX]) -> None:
        """Compile ``expressions`` into :attr:`functions` and the numpy evaluators."""
        self.symbols: dict[str, ca.SX] = symbols
        self.expressions: dict[str, ca.SX] = expressions
        inputs = {
            "M": ("q",),
            "G": ("q",),
            "kappa": ("q",),
            "kappa_pose": ("q",),
            "J": ("q",),
            "J_pose": ("q",),
            "potential_energy": ("q",),
            "rotation": ("q",),
            "J_spatial": ("q",),
            "forward_dynamics": ("q", "qd", "tau", "tau_ext"),
        }
        self.functions: dict[str, ca.Function] = {}
        self._fast: dict[str, _Evaluator] = {}
        self._symbolic: _SymbolicArm | None = None
        for name, expr in self.expressions.items():
            args = inputs.get(name, ("q", "qd"))
            # Dense outputs so the numeric buffers below have a fixed column-major layout.
            self.functions[name] = fn = ca.Function(
                name, [self.symbols[a] for a in args], [ca.densify(expr)], list(args), [name]
            )
            self._fast[name] = _Evaluator(fn, matrix=name in _MATRICES)

    def __repr__(self) -> str:
        if isinstance(self.params, UrdfArm):
            a = self.params
            return f"ArmModel(n={self.n}, urdf={a.source!r}, base={a.base!r}, tip={a.tip!r})"
        return f"ArmModel(n={self.n}, params={self.params!r})"

    @classmethod
    def from_urdf(
        cls,
        path_or_name: str | Path,
        *,
        base: str | None = None,
        tip: str | None = None,
        gravity: float | Sequence[float] | None = None,
    ) -> ArmModel:
        """The serial chain ``base -> tip`` of a URDF, with this class's interface.

        Parameters
        ----------
        path_or_name : str or pathlib.Path
            A URDF file, its XML text, or a standard arm's name (``"panda"``,
            ``"ur5"``, ... see :data:`admittance.blocks.urdf_model.STANDARD_ARMS`;
            these need ``pip install 'admittance[robots]'``).
        base : str, optional
            The chain's first link (fixed to the world); default the URDF's root.
        tip : str, optional
            The chain's last link, whose origin is :meth:`kappa`; default the
            last link before the tree branches
            (:func:`~admittance.blocks.urdf_model.default_tip`).
        gravity : float or 3-sequence, optional
            A magnitude along the base's ``-z`` or a vector in the base frame;
            default 9.81 m/s^2 along ``-z``.

        Returns
        -------
        ArmModel
            ``n`` is the number of revolute, continuous and prismatic joints
            between base and tip; every other joint is locked at 0 and the
            links it carries are loads.  ``params`` is a
            :class:`~admittance.blocks.urdf_model.UrdfArm` (joint names,
            limits, base, tip, gravity).  ``kappa`` is the tip's ``[x, y, z]``
            in the base frame, ``J`` its ``3 x n`` Jacobian; ``kappa_pose``
            adds roll, pitch and yaw, and the extra functions ``rotation``
            and ``J_spatial`` (``6 x n``, linear over angular velocity) give
            the tip's orientation.

        Raises
        ------
        admittance.blocks.urdf_model.UrdfError
            A file that is not a URDF, an unknown link, a tip not below the
            base, a floating or planar joint on the chain.

        Examples
        --------
        >>> panda = ArmModel.from_urdf("panda")
        >>> panda.n, panda.params.tip, panda.params.locked
        (7, 'panda_hand', ('panda_finger_joint1', 'panda_finger_joint2'))
        >>> q = np.zeros(7)
        >>> bool(np.allclose(panda.M(q), panda.M(q).T))
        True
        >>> panda.kappa(q).round(3) + 0.0  # + 0.0: no -0.0
        array([0.088, 0.   , 0.926])
        """
        from .urdf_model import urdf_expressions

        arm, symbols, expressions = urdf_expressions(path_or_name, base=base, tip=tip,
                                                     gravity=gravity)
        model = cls.__new__(cls)
        model.params = arm
        model.n = arm.n
        model._compile(symbols, expressions)
        return model

    @property
    def task_dim(self) -> int:
        """Length of :meth:`kappa`: 2 for a planar arm, 3 for a URDF arm.

        Examples
        --------
        >>> ArmModel(ArmParameters.table1()).task_dim
        2
        """
        return int(self.expressions["kappa"].shape[0])

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The joints' names: the URDF's, or ``joint1 ... jointn`` for a planar arm."""
        if isinstance(self.params, UrdfArm):
            return self.params.joint_names
        return tuple(f"joint{i + 1}" for i in range(self.n))

    @property
    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` joint limits, shape ``(n,)`` each; infinite when there are none.

        Examples
        --------
        >>> ArmModel(ArmParameters.table1()).joint_limits[0]
        array([-inf, -inf])
        """
        if isinstance(self.params, UrdfArm):
            return np.array(self.params.lower), np.array(self.params.upper)
        return np.full(self.n, -np.inf), np.full(self.n, np.inf)

    def on(self, xp: Any) -> Any:
        """The model's methods for the array namespace ``xp`` a block computes with.

        With :mod:`numpy` it is the model itself (fast buffered evaluation,
        numpy arrays); with CasADi's namespace (the compiled backend's
        tracing) an object with the same methods (``M``, ``C``, ``C_qd``, ``Ct_qd``, ``G``,
        ``kappa``, ``kappa_pose``, ``J``, ``J_pose``, ``Jdot_qd``, ``qdd``)
        that calls :attr:`functions` on symbols.  So a block writes each law
        once: ``m = p.model.on(xp); m.M(q) @ qd``.

        Examples
        --------
        >>> import casadi as ca
        >>> from admittance.blocks.namespaces import casadi_xp
        >>> model = ArmModel(ArmParameters.table1())
        >>> model.on(np) is model
        True
        >>> model.on(casadi_xp).M(ca.SX.sym("q", 2)).shape
        (2, 2)
        """
        if xp is np:  # the numeric model is the namespace's own (buffered functions)
            return self
        if self._symbolic is None:
            self._symbolic = _SymbolicArm(self.functions)
        return self._symbolic

    # -- numpy wrappers -------------------------------------------------------------

    def _vec(self, name: str, x: object) -> np.ndarray:
        arr = np.asarray(x, dtype=np.float64)
        if arr.shape not in ((self.n,), (self.n, 1)):
            raise ValueError(f"{name} must have shape ({self.n},), got {arr.shape}")
        return arr.reshape(self.n)

    def M(self, q: Sequence[float] | np.ndarray) -> np.ndarray:
        """Inertia matrix ``M(q)``, shape ``(n, n)``."""
        return self._fast["M"](self._vec("q", q))

    def C(self, q: Sequence[float] | np.ndarray, qd: Sequence[float] | np.ndarray) -> np.ndarray:
        """Coriolis/centrifugal matrix ``C(q, qd)`` (Christoffel form), shape ``(n, n)``."""
        return self._fast["C"](self._vec("q", q), self._vec("qd", qd))

    def C_qd(self, q: Sequence[float] | np.ndarray, qd: Sequence[float] | np.ndarray
             ) -> np.ndarray:
        """``C(q, qd) qd``, shape ``(n,)``, computed without forming ``C``.

        Equal to ``C(q, qd) @ qd`` to rounding and several times cheaper on
        a big arm: it is ``d(M qd)/dq qd - dT/dq``.
        """
        return self._fast["C_qd"](self._vec("q", q), self._vec("qd", qd))

    def Ct_qd(self, q: Sequence[float] | np.ndarray, qd: Sequence[float] | np.ndarray
              ) -> np.ndarray:
        """``C(q, qd)^T qd = dT/dq``, shape ``(n,)``: the momentum observer's drift term.

        Examples
        --------
        >>> model = ArmModel(ArmParameters.table1())
        >>> q, qd = [0.3, -0.2], [1.0, 0.5]
        >>> np.allclose(model.Ct_qd(q, qd), model.C(q, qd).T @ qd)
        True
        """
        return self._fast["Ct_qd"](self._vec("q", q), self._vec("qd", qd))

    def G(self, q: Sequence[float] | np.ndarray) -> np.ndarray:
        """Gravity torque ``G(q) = dV/dq``, shape ``(n,)``."""
        return self._fast["G"](self._vec("q", q))

    def kappa(self, q: Sequence[float] | np.ndarray) -> np.ndarray:
        """End-effector position ``[x, y]``, shape ``(2,)`` (``[x, y, z]`` for a URDF arm)."""
        return self._fast["kappa"](self._vec("q", q))

    def kappa_pose(self, q: Sequence[float] | np.ndarray) -> np.ndarray:
        """End-effector pose ``[x, y, phi]`` with ``phi = sum(q)``, shape ``(3,)``.

        For a URDF arm ``[x, y, z, roll, pitch, yaw]`` (URDF's fixed-axis
        convention), shape ``(6,)``.
        """
        return self._fast["kappa_pose"](self._vec("q", q))

    def J(self, q: Sequence[float] | np.ndarray) -> np.ndarray:
        """Position Jacobian ``d kappa / dq``, shape ``(2, n)`` (``(3, n)`` for a URDF arm)."""
        return self._fast["J"](self._vec("q", q))

    def J_pose(self, q: Sequence[float] | np.ndarray) -> np.ndarray:
        """Pose Jacobian ``d kappa_pose / dq``, shape ``(3, n)``."""
        return self._fast["J_pose"](self._vec("q", q))

    def Jdot_qd(
        self, q: Sequence[float] | np.ndarray, qd: Sequence[float] | np.ndarray
    ) -> np.ndarray:
        """``(d/dt J) qd``, the velocity-product term of the end-effector acceleration."""
        return self._fast["Jdot_qd"](self._vec("q", q), self._vec("qd", qd))

    def qdd(
        self,
        q: Sequence[float] | np.ndarray,
        qd: Sequence[float] | np.ndarray,
        tau: Sequence[float] | np.ndarray,
        tau_ext: Sequence[float] | np.ndarray,
    ) -> np.ndarray:
        """Forward dynamics: ``qdd`` solving ``M qdd = tau - tau_ext - C qd - G``."""
        return self._fast["forward_dynamics"](
            self._vec("q", q),
            self._vec("qd", qd),
            self._vec("tau", tau),
            self._vec("tau_ext", tau_ext),
        )

    forward_dynamics = qdd

    def kinetic_energy(
        self, q: Sequence[float] | np.ndarray, qd: Sequence[float] | np.ndarray
    ) -> float:
        """Kinetic energy ``T(q, qd)`` [J]."""
        return float(self._fast["kinetic_energy"](self._vec("q", q), self._vec("qd", qd))[0])

    def potential_energy(self, q: Sequence[float] | np.ndarray) -> float:
        """Gravitational potential energy ``V(q)`` [J] (zero with all COMs at the base height)."""
        return float(self._fast["potential_energy"](self._vec("q", q))[0])

    def energy(self, q: Sequence[float] | np.ndarray, qd: Sequence[float] | np.ndarray) -> float:
        """Total mechanical energy ``T + V`` [J]."""
        return float(self._fast["energy"](self._vec("q", q), self._vec("qd", qd))[0])


class _SymbolicArm:
    """:meth:`ArmModel.on` for a namespace other than numpy: the CasADi functions."""

    def __init__(self, functions: dict[str, ca.Function]):
        f = functions
        self.M, self.C, self.G = f["M"], f["C"], f["G"]
        self.C_qd, self.Ct_qd = f["C_qd"], f["Ct_qd"]
        self.kappa, self.kappa_pose = f["kappa"], f["kappa_pose"]
        self.J, self.J_pose, self.Jdot_qd = f["J"], f["J_pose"], f["Jdot_qd"]
        self.qdd = self.forward_dynamics = f["forward_dynamics"]


def spd_solve(A: Any, b: Any) -> Any:
    """``A^-1 b`` for a symmetric positive definite ``A``, by ``L D L^T``.

    Written out entry by entry, so on ``SX`` symbols it is straight-line code
    of about ``n^3 / 6 + 2 n^2`` operations with no pivoting (an inertia
    matrix is positive definite, so none is needed).  CasADi's general
    ``solve`` on ``SX`` builds a symbolic QR instead: on the Panda's 7 joints
    the forward dynamics took 23,500 instructions with it and 10,300 with this
    and the differentiated ``C qd``.

    Examples
    --------
    >>> A = ca.DM([[4.0, 1.0], [1.0, 3.0]])
    >>> np.allclose(np.array(spd_solve(A, ca.DM([1.0, 2.0]))).ravel(),
    ...             np.linalg.solve([[4, 1], [1, 3]], [1, 2]))
    True
    """
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    for j in range(n):
        d[j] = A[j, j] - sum(L[j][k] ** 2 * d[k] for k in range(j))
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum(L[i][k] * L[j][k] * d[k] for k in range(j))) / d[j]
    y = [None] * n
    for i in range(n):  # L y = b
        y[i] = b[i] - sum(L[i][k] * y[k] for k in range(i))
    x = [None] * n
    for i in reversed(range(n)):  # D L^T x = y
        x[i] = y[i] / d[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))
    return ca.vertcat(*x)


def arm_expressions(symbols: dict[str, Any], M: Any, C: Any, G: Any, kappa: Any,
                    kappa_pose: Any, J: Any, T: Any, V: Any, bias: Any = None
                    ) -> dict[str, Any]:
    """The expressions every arm model compiles, from its ``M``, ``C``, ``G``,
    kinematics and energies (the planar generator and the URDF reader share it);
    ``bias``, when given, is ``C qd + G`` computed another way (recursive
    Newton-Euler) for the forward dynamics."""
    q, qd, tau, tau_ext = (symbols[k] for k in ("q", "qd", "tau", "tau_ext"))
    # The velocity products by differentiation, not through the n x n matrix C:
    # with C in Christoffel form, C^T qd = dT/dq and C qd = (dM/dt) qd - dT/dq,
    # where (dM/dt) qd = d(M qd)/dq qd.  On the Panda this is 5,200 and 9,000
    # instructions where C(q, qd) alone takes 21,500.
    Ct_qd = ca.gradient(T, q)
    C_qd = ca.jtimes(M @ qd, q, qd) - Ct_qd
    return {
        "M": M,
        "C": C,
        "C_qd": C_qd,
        "Ct_qd": Ct_qd,
        "G": G,
        "kappa": kappa,
        "kappa_pose": kappa_pose,
        "J": J,
        "J_pose": ca.jacobian(kappa_pose, q),
        "Jdot_qd": ca.jtimes(J @ qd, q, qd),  # d/dt(J) qd = d(J qd)/dq qd, qd held fixed
        "forward_dynamics": spd_solve(M, tau - tau_ext - C_qd - G if bias is None
                                      else tau - tau_ext - bias),
        "kinetic_energy": T,
        "potential_energy": V,
        "energy": T + V,
    }


def generate_arm_model(params: ArmParameters) -> ArmModel:
    """Derive the symbolic dynamics of the arm described by ``params``."""
    return ArmModel(params)
