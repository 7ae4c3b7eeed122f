"""Rigid-body dynamics of a serial arm read from a URDF file, in CasADi.

:func:`urdf_expressions` reads a URDF (a path, the XML text, or the name of a
standard arm of the ``example-robot-data`` package, see :data:`STANDARD_ARMS`)
and returns the ``SX`` expressions of an :class:`~admittance.blocks.robot_model.ArmModel`:
``M``, ``C`` (Christoffel form, so ``Mdot - 2 C`` is skew-symmetric), ``G``,
the tip's position ``kappa`` and its Jacobian ``J``, the energies and the
forward dynamics, in the convention of the paper (eq. 4)::

    M(q) qdd + C(q, qd) qd + G(q) + tau_ext = tau

:meth:`ArmModel.from_urdf <admittance.blocks.robot_model.ArmModel.from_urdf>`
is the public entry point.

*The chain.*  The generalized coordinates are the revolute, continuous and prismatic joints
on the path from ``base`` (default: the URDF's root link) to ``tip``
(default: the last link before the tree branches, see :func:`default_tip`).
Every other joint (the Panda's fingers, a joint past the tip) is locked at 0,
the URDF's neutral, and the links it carries stay on the arm as loads: their
inertia is merged, once and numerically, into the chain body they hang from.
Links upstream of the base are fixed to the world and play no part.  All
quantities are expressed in the base link's frame; gravity is
``9.81 m/s^2`` along the base's ``-z`` unless given.

*The dynamics.*  Each chain body's composite mass, centre of mass and inertia are constants;
with the forward kinematics (a product of constant origins and joint
transforms in ``SX``), ``M = sum_b m_b Jv_b^T Jv_b + Jw_b^T R_b I_b R_b^T Jw_b``
from the geometric Jacobians of the bodies, ``G = -sum_b m_b Jv_b^T g`` and::

    C = 1/2 (Mdot + d(M qd)/dq - d(M qd)/dq^T)

which is the Christoffel matrix ``C_kj = sum_i Gamma_kji qd_i`` written with
two directional derivatives instead of ``n^3`` partial derivatives.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = [
    "STANDARD_ARMS",
    "UrdfArm",
    "UrdfError",
    "default_tip",
    "read_urdf",
    "standard_arm_path",
    "urdf_arm",
    "urdf_expressions",
]

#: Standard arms by name: their URDF's path inside the ``example-robot-data``
#: package's ``robots`` folder (installed by ``pip install admittance[robots]``).
STANDARD_ARMS: dict[str, str] = {
    "panda": "panda_description/urdf/panda.urdf",
    "ur3": "ur_description/urdf/ur3_robot.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "ur10": "ur_description/urdf/ur10_robot.urdf",
    "kinova": "kinova_description/robots/kinova.urdf",
    "xarm7": "xarm_description/urdf/xarm7.urdf",
    "z1": "z1_description/urdf/z1.urdf",
    "so100": "so_arm_description/urdf/so100.urdf",
    "so101": "so_arm_description/urdf/so101.urdf",
    "double_pendulum": "double_pendulum_description/urdf/double_pendulum.urdf",
}

_MOVABLE = ("revolute", "continuous", "prismatic")
_KNOWN = (*_MOVABLE, "fixed", "floating", "planar")


class UrdfError(ValueError):
    """A URDF that cannot be read, or a chain that cannot be built from it."""


@dataclass(frozen=True)
class _Link:
    name: str
    mass: float
    com: np.ndarray  # (3,) in the link frame
    inertia: np.ndarray  # (3, 3) about the COM, link axes


@dataclass(frozen=True)
class _Joint:
    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray  # (4, 4): parent link frame -> joint (= child link) frame at q = 0
    axis: np.ndarray  # (3,) unit, in the joint frame
    lower: float
    upper: float


@dataclass(frozen=True)
class UrdfArm:
    """What a URDF says about one serial chain (the model's ``params``).

    Attributes
    ----------
    name : str
        The ``<robot name>``.
    source : str
        The path the URDF was read from (or ``"<string>"``).
    base, tip : str
        The chain's first and last link.
    joint_names : tuple of str
        The chain's movable joints, base to tip: the coordinates ``q``.
    joint_types : tuple of str
        ``"revolute"``, ``"continuous"`` or ``"prismatic"``, per joint.
    lower, upper : tuple of float
        Joint limits [rad or m]; ``-inf, inf`` for continuous joints.
    locked : tuple of str
        The movable joints off the chain, locked at 0.
    gravity : tuple of float
        The gravity vector in the base frame [m/s^2].
    """

    name: str
    source: str
    base: str
    tip: str
    joint_names: tuple[str, ...]
    joint_types: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    locked: tuple[str, ...]
    gravity: tuple[float, float, float]

    @property
    def n(self) -> int:
        """Number of joints of the chain."""
        return len(self.joint_names)


# -- reading ---------------------------------------------------------------------------


def _floats(text: str | None, default: Sequence[float], what: str) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=float)
    try:
        out = np.array([float(v) for v in text.split()], dtype=float)
    except ValueError:
        raise UrdfError(f"{what} = {text!r} is not a list of numbers") from None
    if out.shape != (len(default),) or not np.all(np.isfinite(out)):
        raise UrdfError(f"{what} = {text!r} must be {len(default)} finite numbers")
    return out


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: ``Rz(y) Ry(p) Rx(r)``."""
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), \
        math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _origin(element: ET.Element | None, what: str) -> np.ndarray:
    T = np.eye(4)
    if element is not None:
        T[:3, :3] = _rpy(*_floats(element.get("rpy"), (0, 0, 0), f"{what} rpy"))
        T[:3, 3] = _floats(element.get("xyz"), (0, 0, 0), f"{what} xyz")
    return T


def standard_arm_path(name: str) -> Path:
    """The URDF of a standard arm of :data:`STANDARD_ARMS`.

    Raises
    ------
    UrdfError
        When the name is unknown or ``example-robot-data`` is not installed.

    Examples
    --------
    >>> standard_arm_path("panda").name
    'panda.urdf'
    """
    if name not in STANDARD_ARMS:
        raise UrdfError(f"{name!r} is neither a URDF file nor a standard arm; "
                        f"standard arms: {', '.join(sorted(STANDARD_ARMS))}")
    from importlib import metadata

    relative = STANDARD_ARMS[name]
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise UrdfError(f"the standard arm {name!r} needs the example-robot-data package: "
                        "pip install 'admittance[robots]'") from None
    for file in dist.files or ():
        if str(file).replace("\\", "/").endswith("robots/" + relative):
            path = Path(str(dist.locate_file(file)))
            if path.is_file():
                return path
    raise UrdfError(f"example-robot-data {dist.version} does not ship {relative}")


def read_urdf(source: str | Path) -> tuple[str, str, dict[str, _Link], list[_Joint]]:
    """Parse a URDF: ``(robot name, source, links, joints)``.

    ``source`` is a standard arm's name, a path, or the XML text itself.
    Only what the dynamics need is read (``<inertial>``, ``<joint>`` origins,
    axes, types and limits); meshes are never opened.
    """
    text: str | None = None
    if isinstance(source, str) and source.lstrip().startswith("<"):
        text, where = source, "<string>"
    else:
        path = Path(source)
        if not path.is_file():
            path = standard_arm_path(str(source))
        where = str(path)
        text = path.read_text(encoding="utf-8")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise UrdfError(f"{where} is not valid XML: {err}") from None
    if root.tag != "robot":
        raise UrdfError(f"{where}: the root element is <{root.tag}>, not <robot>")
    links: dict[str, _Link] = {}
    for el in root.findall("link"):
        name = el.get("name")
        if not name or name in links:
            raise UrdfError(f"{where}: a <link> without a name, or a repeated name {name!r}")
        inertial = el.find("inertial")
        mass, com, inertia = 0.0, np.zeros(3), np.zeros((3, 3))
        if inertial is not None:
            mass_el, I_el = inertial.find("mass"), inertial.find("inertia")
            mass = float(_floats(None if mass_el is None else mass_el.get("value"), (0,),
                                 f"link {name} mass")[0])
            if mass < 0:
                raise UrdfError(f"{where}: link {name} has a negative mass {mass}")
            T = _origin(inertial.find("origin"), f"link {name} inertial origin")
            com = T[:3, 3]
            keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
            vals = [0.0] * 6 if I_el is None else [
                float(_floats(I_el.get(k, "0"), (0,), f"link {name} {k}")[0]) for k in keys]
            ixx, ixy, ixz, iyy, iyz, izz = vals
            I_local = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
            R = T[:3, :3]
            inertia = R @ I_local @ R.T
        links[name] = _Link(name, mass, com, inertia)
    joints: list[_Joint] = []
    for el in root.findall("joint"):
        name, kind = el.get("name", ""), el.get("type", "")
        if kind not in _KNOWN:
            raise UrdfError(f"{where}: joint {name!r} has type {kind!r}, not one of {_KNOWN}")
        parent, child = el.find("parent"), el.find("child")
        if parent is None or child is None:
            raise UrdfError(f"{where}: joint {name!r} needs a <parent> and a <child>")
        pl, cl = parent.get("link", ""), child.get("link", "")
        for link in (pl, cl):
            if link not in links:
                raise UrdfError(f"{where}: joint {name!r} names an unknown link {link!r}")
        axis_el = el.find("axis")
        axis = _floats(None if axis_el is None else axis_el.get("xyz"), (1, 0, 0),
                       f"joint {name} axis")
        norm = float(np.linalg.norm(axis))
        if kind in _MOVABLE and norm == 0.0:
            raise UrdfError(f"{where}: joint {name!r} has a zero axis")
        axis = axis / norm if norm else axis
        lower, upper = -math.inf, math.inf
        limit = el.find("limit")
        if kind in ("revolute", "prismatic") and limit is not None:
            lower = float(limit.get("lower", "0"))
            upper = float(limit.get("upper", "0"))
            if lower == upper == 0.0:  # URDF's "no limits given"
                lower, upper = -math.inf, math.inf
        joints.append(_Joint(name, kind, pl, cl, _origin(el.find("origin"), f"joint {name}"),
                             axis, lower, upper))
    children = [j.child for j in joints]
    if len(set(children)) != len(children):
        raise UrdfError(f"{where}: a link has two parent joints; URDF describes a tree")
    return root.get("name", ""), where, links, joints


def _root(links: dict[str, _Link], joints: list[_Joint], where: str) -> str:
    children = {j.child for j in joints}
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise UrdfError(f"{where}: the links form {len(roots)} trees, not one")
    return roots[0]


def _movable_below(link: str, kids: dict[str, list[_Joint]]) -> bool:
    return any(j.type in _MOVABLE or _movable_below(j.child, kids) for j in kids.get(link, ()))


def default_tip(source: str | Path, base: str | None = None) -> str:
    """The last link before the tree branches, walking down from ``base``.

    Until the first movable joint the walk follows the one child whose subtree
    holds a movable joint (past fixed frames beside it, such as the UR5's
    ``base`` beside its shoulder); after it, it follows lone children and
    stops at the first link with none or with several: the Panda's hand, which
    carries two fingers and a TCP frame, the UR5's ``wrist_3_link``, which
    carries ``ee_link`` and ``tool0``.  An arm with a frame hanging mid-chain
    (a camera mount) stops there: give ``tip`` explicitly.

    Examples
    --------
    >>> default_tip("panda"), default_tip("ur5")
    ('panda_hand', 'wrist_3_link')
    """
    _, where, links, joints = read_urdf(source)
    return _default_tip(links, joints, base or _root(links, joints, where))


def _default_tip(links: dict[str, _Link], joints: list[_Joint], base: str) -> str:
    kids: dict[str, list[_Joint]] = {}
    for j in joints:
        kids.setdefault(j.parent, []).append(j)
    link, moved = base, False
    while True:
        below = kids.get(link, [])
        if moved:  # past the first movable joint: any second child is a branch
            if len(below) != 1:
                return link
            link = below[0].child
            continue
        # before it: follow the one subtree that moves (past fixed frames such as
        # the UR5's "base" beside its shoulder)
        moving = [j for j in below if j.type in _MOVABLE or _movable_below(j.child, kids)]
        if len(moving) != 1:
            return link
        link, moved = moving[0].child, moving[0].type in _MOVABLE


# -- the symbolic chain ----------------------------------------------------------------


def _skew_free_rotation(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rodrigues' rotation by ``angle`` about the unit ``axis``."""
    x, y, z = (float(a) for a in axis)
    c, s = ca.cos(angle), ca.sin(angle)
    v = 1 - c
    return ca.vertcat(
        ca.horzcat(c + x * x * v, x * y * v - z * s, x * z * v + y * s),
        ca.horzcat(y * x * v + z * s, c + y * y * v, y * z * v - x * s),
        ca.horzcat(z * x * v - y * s, z * y * v + x * s, c + z * z * v),
    )


def _gravity_vector(gravity: float | Sequence[float] | None) -> np.ndarray:
    if gravity is None:
        return np.array([0.0, 0.0, -9.81])
    arr = np.asarray(gravity, dtype=float)
    if arr.shape == ():
        if not math.isfinite(float(arr)) or arr < 0:
            raise UrdfError(f"gravity = {gravity!r} must be a finite magnitude >= 0")
        return np.array([0.0, 0.0, -float(arr)])
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise UrdfError(f"gravity = {gravity!r} must be a magnitude or a 3-vector")
    return arr + 0.0


def _resolve(source: str | Path, base: str | None, tip: str | None):
    name, where, links, joints = read_urdf(source)
    root = _root(links, joints, where)
    base = root if base is None else base
    if base not in links:
        raise UrdfError(f"base = {base!r} is not a link of {where}")
    tip = _default_tip(links, joints, base) if tip is None else tip
    if tip not in links:
        raise UrdfError(f"tip = {tip!r} is not a link of {where}")
    by_child = {j.child: j for j in joints}
    path: list[_Joint] = []
    link = tip
    while link != base:
        if link not in by_child:
            raise UrdfError(f"tip = {tip!r} is not below base = {base!r} in {where}")
        path.append(by_child[link])
        link = by_child[link].parent
    path.reverse()
    for j in path:
        if j.type in ("floating", "planar"):
            raise UrdfError(f"joint {j.name!r} on the chain is {j.type}; only revolute, "
                            "continuous and prismatic joints (and fixed ones) are supported")
    chain = [j for j in path if j.type in _MOVABLE]
    if not chain:
        raise UrdfError(f"no movable joint between {base!r} and {tip!r} in {where}")
    return name, where, links, joints, base, tip, path, chain


def urdf_arm(
    source: str | Path,
    *,
    base: str | None = None,
    tip: str | None = None,
    gravity: float | Sequence[float] | None = None,
) -> UrdfArm:
    """The chain's description (joints, limits, base, tip) without its dynamics.

    Cheap (the URDF is parsed, nothing symbolic is built): scenarios use it
    to check lengths and joint limits.  The arguments are those of
    :meth:`ArmModel.from_urdf <admittance.blocks.robot_model.ArmModel.from_urdf>`.

    Examples
    --------
    >>> arm = urdf_arm("panda")
    >>> arm.n, arm.joint_names[0], arm.lower[3], arm.upper[3]
    (7, 'panda_joint1', -3.0718, -0.0698)
    """
    name, where, links, joints, base, tip, _, chain = _resolve(source, base, tip)
    return _describe(name, where, links, joints, base, tip, chain, _gravity_vector(gravity))


def _describe(name, where, links, joints, base, tip, chain, g) -> UrdfArm:
    by_name = {j.name: j for j in joints}
    kids: dict[str, list[_Joint]] = {}
    for j in joints:
        kids.setdefault(j.parent, []).append(j)
    on_chain = {j.name for j in chain}
    locked, stack = [], [base]
    while stack:
        for j in kids.get(stack.pop(), ()):
            if j.name not in on_chain and by_name[j.name].type in _MOVABLE:
                locked.append(j.name)
            stack.append(j.child)
    return UrdfArm(
        name=name, source=where, base=base, tip=tip,
        joint_names=tuple(j.name for j in chain),
        joint_types=tuple(j.type for j in chain),
        lower=tuple(j.lower for j in chain), upper=tuple(j.upper for j in chain),
        locked=tuple(sorted(locked)), gravity=(float(g[0]), float(g[1]), float(g[2])),
    )


def urdf_expressions(
    source: str | Path,
    *,
    base: str | None = None,
    tip: str | None = None,
    gravity: float | Sequence[float] | None = None,
) -> tuple[UrdfArm, dict[str, ca.SX], dict[str, ca.SX]]:
    """The chain's description, symbols and ``SX`` expressions.

    Returns ``(arm, symbols, expressions)`` with the keys of
    :class:`~admittance.blocks.robot_model.ArmModel` (``kappa`` is the tip
    frame's origin ``[x, y, z]``, ``kappa_pose`` adds its roll, pitch and
    yaw) plus ``rotation`` (the tip's 3 x 3 orientation) and ``J_spatial``
    (the 6 x n geometric Jacobian, linear over angular velocity, base frame).

    Examples
    --------
    >>> arm, symbols, expr = urdf_expressions("ur5")
    >>> arm.n, arm.tip, expr["M"].shape
    (6, 'wrist_3_link', (6, 6))
    """
    name, where, links, joints, base, tip, path, chain = _resolve(source, base, tip)
    chain_names = {j.name for j in chain}
    kids: dict[str, list[_Joint]] = {}
    for j in joints:
        kids.setdefault(j.parent, []).append(j)

    # Assign every link below the base to a body (0 = the base, fixed), with its
    # constant pose in that body's frame; locked joints count as fixed at q = 0.
    body_of: dict[str, tuple[int, np.ndarray]] = {base: (0, np.eye(4))}
    chain_index = {j.name: i + 1 for i, j in enumerate(chain)}
    stack = [base]
    while stack:
        parent = stack.pop()
        b, T = body_of[parent]
        for j in kids.get(parent, ()):
            if j.name in chain_names:
                body_of[j.child] = (chain_index[j.name], np.eye(4))
            else:  # fixed, or locked at 0
                body_of[j.child] = (b, T @ j.origin)
            stack.append(j.child)
    n = len(chain)
    mass = np.zeros(n + 1)
    first = np.zeros((n + 1, 3))
    second = np.zeros((n + 1, 3, 3))  # inertia about each body frame's origin
    for lname, (b, T) in body_of.items():
        lk = links[lname]
        R, c = T[:3, :3], T[:3, :3] @ lk.com + T[:3, 3]
        mass[b] += lk.mass
        first[b] += lk.mass * c
        second[b] += R @ lk.inertia @ R.T + lk.mass * (c @ c * np.eye(3) - np.outer(c, c))
    com = [first[b] / mass[b] if mass[b] > 0 else np.zeros(3) for b in range(n + 1)]
    inertia_c = [second[b] - mass[b] * (com[b] @ com[b] * np.eye(3) - np.outer(com[b], com[b]))
                 for b in range(n + 1)]

    q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
    tau, tau_ext = ca.SX.sym("tau", n), ca.SX.sym("tau_ext", n)
    g = _gravity_vector(gravity)

    # Forward kinematics along the path (fixed joints folded into constants).
    R, p = ca.SX.eye(3), ca.SX.zeros(3)
    pending = np.eye(4)  # constant transform since the last chain joint's frame
    axes, origins, frames = [], [], []
    for j in path:
        pending = pending @ j.origin
        if j.name not in chain_names:
            continue
        p = p + R @ ca.DM(pending[:3, 3])
        R = R @ ca.DM(pending[:3, :3])
        pending = np.eye(4)
        i = chain_index[j.name] - 1
        a = R @ ca.DM(j.axis)
        if j.type == "prismatic":
            p = p + a * q[i]
        else:
            R = R @ _skew_free_rotation(j.axis, q[i])
        axes.append(a)
        origins.append(p)
        frames.append((R, p))
    R_tip = R @ ca.DM(pending[:3, :3])
    kappa = p + R @ ca.DM(pending[:3, 3])

    M = ca.SX.zeros(n, n)
    G = ca.SX.zeros(n)
    V = ca.SX(0)
    for b in range(1, n + 1):
        if mass[b] == 0.0 and not np.any(inertia_c[b]):
            continue
        Rb, pb = frames[b - 1]
        c = pb + Rb @ ca.DM(com[b])
        Jv, Jw = ca.SX.zeros(3, n), ca.SX.zeros(3, n)
        for k in range(b):
            if chain[k].type == "prismatic":
                Jv[:, k] = axes[k]
            else:
                Jv[:, k] = ca.cross(axes[k], c - origins[k])
                Jw[:, k] = axes[k]
        Jw_body = Rb.T @ Jw
        M += mass[b] * (Jv.T @ Jv) + Jw_body.T @ ca.DM(inertia_c[b]) @ Jw_body
        G -= mass[b] * (Jv.T @ ca.DM(g))
        V -= mass[b] * ca.dot(ca.DM(g), c)
    M = ca.tril2symm(ca.tril(M))
    Mqd = M @ qd
    dMqd = ca.jacobian(Mqd, q)
    Mdot = ca.reshape(ca.jtimes(ca.vec(M), q, qd), n, n)
    C = 0.5 * (Mdot + dMqd - dMqd.T)
    T_kin = 0.5 * ca.dot(qd, Mqd)
    J = ca.jacobian(kappa, q)
    # Geometric Jacobian of the tip: linear over angular velocity, base frame.
    Jw_tip = ca.SX.zeros(3, n)
    for k in range(n):
        if chain[k].type != "prismatic":
            Jw_tip[:, k] = axes[k]
    roll = ca.atan2(R_tip[2, 1], R_tip[2, 2])
    pitch = ca.atan2(-R_tip[2, 0], ca.sqrt(R_tip[0, 0] ** 2 + R_tip[1, 0] ** 2))
    yaw = ca.atan2(R_tip[1, 0], R_tip[0, 0])
    kappa_pose = ca.vertcat(kappa, roll, pitch, yaw)
    symbols = {"q": q, "qd": qd, "tau": tau, "tau_ext": tau_ext}
    from .robot_model import arm_expressions  # robot_model imports this module

    # The forward dynamics' bias C qd + G by recursive Newton-Euler on a chain of
    # revolute joints: on the Panda 1,700 instructions where M qd differentiated
    # and G take 9,400 (the forward dynamics 10,300 -> 4,600).
    bias = None
    if all(j.type != "prismatic" for j in chain):
        bias = _rnea_bias(q, qd, axes, origins, frames, mass, com, inertia_c, g)
    expressions = {
        **arm_expressions(symbols, M, C, G, kappa, kappa_pose, J, T_kin, V, bias=bias),
        "rotation": R_tip,
        "J_spatial": ca.vertcat(J, Jw_tip),
    }
    arm = _describe(name, where, links, joints, base, tip, chain, g)
    return arm, symbols, expressions


def _rnea_bias(q: ca.SX, qd: ca.SX, axes: list, origins: list, frames: list,
               mass: np.ndarray, com: list, inertia_c: list, g: np.ndarray) -> ca.SX:
    """``C(q, qd) qd + G(q)`` of a chain of revolute joints by recursive Newton-Euler.

    All vectors in the base frame: joint ``i`` turns about ``axes[i]`` through
    ``origins[i]``; body ``b`` (joint ``b - 1``'s child) has its frame
    ``frames[b - 1]``, its mass, its centre of mass ``com[b]`` in that frame and
    its inertia about it ``inertia_c[b]``.  Gravity enters as an upward
    acceleration of the base (``-g``).  With ``qdd = 0`` the torques are the
    bias of ``M qdd + C qd + G = tau``.
    """
    n = len(axes)
    w, dw = ca.SX.zeros(3), ca.SX.zeros(3)  # angular velocity and acceleration
    acc = ca.DM(-np.asarray(g, dtype=float))  # acceleration of the current joint's origin
    forces, moments, arms = [], [], []
    for i in range(n):
        if i > 0:  # the origin of joint i, fixed in body i (joint i - 1's child)
            r = origins[i] - origins[i - 1]
            acc = acc + ca.cross(dw, r) + ca.cross(w, ca.cross(w, r))
        wz = axes[i] * qd[i]
        dw = dw + ca.cross(w, wz)
        w = w + wz
        b = i + 1
        R, p = frames[i]
        c = p + R @ ca.DM(com[b]) - origins[i]  # centre of mass from the joint's origin
        a_c = acc + ca.cross(dw, c) + ca.cross(w, ca.cross(w, c))
        inertia = R @ ca.DM(inertia_c[b]) @ R.T
        forces.append(mass[b] * a_c)
        moments.append(inertia @ dw + ca.cross(w, inertia @ w) + ca.cross(c, mass[b] * a_c))
        arms.append(origins[i + 1] - origins[i] if i + 1 < n else None)
    tau = [None] * n
    f, m = ca.SX.zeros(3), ca.SX.zeros(3)
    for i in reversed(range(n)):  # moments about joint i's origin
        if i + 1 < n:
            m = m + ca.cross(arms[i], f)
        f = f + forces[i]
        m = m + moments[i]
        tau[i] = ca.dot(axes[i], m)
    return ca.vertcat(*tau)
