"""Arms from URDF (issue 17): ``ArmModel.from_urdf`` against Pinocchio and the planar model."""

from __future__ import annotations

import doctest

import casadi as ca
import numpy as np
import pytest

from admittance.blocks import ArmModel, ArmParameters, Robot, evaluate_block, urdf_model
from admittance.blocks.evaluate import block_parameters
from admittance.blocks.namespaces import casadi_xp
from admittance.blocks.urdf_model import STANDARD_ARMS, UrdfError, default_tip

pin = pytest.importorskip("pinocchio")

TOL = 1e-9


def _origin(xyz=(0, 0, 0), rpy=(0, 0, 0)) -> str:
    return f'<origin xyz="{" ".join(map(str, xyz))}" rpy="{" ".join(map(str, rpy))}"/>'


def _link(name: str, mass: float = 0.0, com=(0, 0, 0), rpy=(0, 0, 0),
          inertia=(0, 0, 0, 0, 0, 0)) -> str:
    if mass == 0.0:
        return f'<link name="{name}"/>'
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    attrs = " ".join(f'{k}="{v}"' for k, v in zip(keys, inertia))
    return (f'<link name="{name}"><inertial>{_origin(com, rpy)}<mass value="{mass}"/>'
            f"<inertia {attrs}/></inertial></link>")


def _joint(name: str, kind: str, parent: str, child: str, xyz=(0, 0, 0), rpy=(0, 0, 0),
           axis=(0, 0, 1), limits: tuple[float, float] | None = None) -> str:
    limit = "" if limits is None else \
        f'<limit lower="{limits[0]}" upper="{limits[1]}" effort="10" velocity="1"/>'
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
            f'<child link="{child}"/>{_origin(xyz, rpy)}'
            f'<axis xyz="{" ".join(map(str, axis))}"/>{limit}</joint>')


def planar_urdf(p: ArmParameters) -> str:
    """The planar arm of ``p`` as a URDF: joints about z, links along x."""
    parts = ['<robot name="planar">', _link("base")]
    parent, offset = "base", 0.0
    for i in range(p.n):
        izz = p.inertias[i]
        parts.append(_link(f"link{i}", p.masses[i], (p.com[i], 0, 0),
                           inertia=(izz, 0, 0, izz, 0, izz)))
        parts.append(_joint(f"j{i}", "continuous", parent, f"link{i}", (offset, 0, 0)))
        parent, offset = f"link{i}", p.lengths[i]
    parts.append(_link("tip"))
    parts.append(_joint("tip_fixed", "fixed", parent, "tip", (offset, 0, 0)))
    parts.append("</robot>")
    return "".join(parts)


#: A spatial arm: revolute, prismatic, revolute about skew axes, tilted inertias,
#: a fixed link on the chain and a branch (a locked gripper joint and a sensor).
SPATIAL = "".join([
    '<robot name="spatial">', _link("world"),
    _link("a", 1.3, (0.01, 0.02, 0.1), (0.1, 0.2, 0.3), (0.02, 0.001, -0.002, 0.03, 0.003, 0.01)),
    _joint("ja", "revolute", "world", "a", (0.1, 0, 0.2), (0, 0, 0.3), (0, 0, 1), (-2, 2)),
    _link("b", 0.8, (0.0, 0.05, 0.02), (0.4, 0, 0), (0.01, 0, 0, 0.012, 0.0, 0.005)),
    _joint("jb", "prismatic", "a", "b", (0, 0, 0.3), (0.2, 0.1, 0), (0.6, 0, 0.8), (-0.1, 0.4)),
    _link("spacer", 0.2, (0, 0, 0.05), inertia=(0.001, 0, 0, 0.001, 0, 0.0005)),
    _joint("jspacer", "fixed", "b", "spacer", (0, 0.1, 0), (0.3, 0, 0)),
    _link("c", 0.5, (0.1, 0, 0), (0, 0.5, 0), (0.002, 0.0001, 0, 0.004, 0, 0.004)),
    _joint("jc", "revolute", "spacer", "c", (0.05, 0, 0.1), (0, 0.4, 0.2), (1, 1, 0), (-3, 3)),
    _link("hand", 0.3, (0.02, 0, 0), inertia=(0.001, 0, 0, 0.001, 0, 0.001)),
    _joint("jhand", "fixed", "c", "hand", (0.2, 0, 0)),
    _link("finger", 0.1, (0, 0.02, 0), inertia=(1e-4, 0, 0, 1e-4, 0, 1e-4)),
    _joint("jfinger", "prismatic", "hand", "finger", (0.05, 0, 0), axis=(0, 1, 0),
           limits=(0, 0.04)),
    _link("sensor", 0.05, (0.01, 0, 0), inertia=(1e-5, 0, 0, 1e-5, 0, 1e-5)),
    _joint("jsensor", "fixed", "hand", "sensor", (0.0, 0, 0.03)),
    "</robot>",
])


def _pinocchio(model: ArmModel, xml: str | None = None):
    """Pinocchio's model of the same chain: other joints locked at their neutral."""
    full = (pin.buildModelFromXML(xml) if xml is not None
            else pin.buildModelFromUrdf(str(model.params.source)))
    keep = set(model.joint_names)
    lock = [i for i in range(1, full.njoints) if full.names[i] not in keep]
    red = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    red.gravity.linear[:] = model.params.gravity
    assert list(red.names)[1:] == list(model.joint_names)
    return red


def _config(red, q: np.ndarray) -> np.ndarray:
    """Pinocchio's configuration of joint angles (continuous joints are cos, sin)."""
    out: list[float] = []
    for i, x in enumerate(q):
        out += [np.cos(x), np.sin(x)] if red.joints[i + 1].nq == 2 else [x]
    return np.array(out)


def _errors(model: ArmModel, red, states: int = 10, seed: int = 0) -> dict[str, float]:
    data = red.createData()
    fid = red.getFrameId(model.params.tip)
    rng = np.random.default_rng(seed)
    err = dict.fromkeys(("M", "Cqd", "C_qd", "Ct_qd", "qdd", "G", "C", "kappa", "J"), 0.0)
    for _ in range(states):
        q, qd = rng.uniform(-np.pi, np.pi, model.n), rng.uniform(-2, 2, model.n)
        c = _config(red, q)
        M = pin.crba(red, data, c)
        M = np.triu(M) + np.triu(M, 1).T
        G = pin.computeGeneralizedGravity(red, data, c)
        Cqd = pin.rnea(red, data, c, qd, np.zeros(model.n)) - G
        C = pin.computeCoriolisMatrix(red, data, c, qd)
        pin.computeJointJacobians(red, data, c)
        pin.framesForwardKinematics(red, data, c)
        J = pin.getFrameJacobian(red, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        tau, tau_ext = rng.normal(0, 10, model.n), rng.normal(0, 5, model.n)
        qdd = pin.aba(red, data, c, qd, tau - tau_ext)
        got = {"M": (model.M(q), M), "Cqd": (model.C(q, qd) @ qd, Cqd), "G": (model.G(q), G),
               "C_qd": (model.C_qd(q, qd), Cqd), "Ct_qd": (model.Ct_qd(q, qd), C.T @ qd),
               # forward dynamics against Pinocchio's articulated-body algorithm
               "qdd": (model.qdd(q, qd, tau, tau_ext), qdd),
               "C": (model.C(q, qd), C), "kappa": (model.kappa(q), data.oMf[fid].translation),
               "J": (model.functions["J_spatial"](q).full(), J)}
        for key, (a, b) in got.items():
            err[key] = max(err[key], float(np.abs(a - b).max()))
    return err


# -- 1. the named arms against Pinocchio ------------------------------------------------


@pytest.fixture(scope="module")
def panda() -> ArmModel:
    return ArmModel.from_urdf("panda")


def test_panda_has_seven_joints_fingers_locked(panda: ArmModel) -> None:
    a = panda.params
    assert panda.n == 7 and a.tip == "panda_hand" and a.base == "panda_link0"
    assert a.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert a.locked == ("panda_finger_joint1", "panda_finger_joint2")
    assert a.gravity == (0.0, 0.0, -9.81)
    lower, upper = panda.joint_limits
    assert lower[3] == -3.0718 and upper[3] == -0.0698


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_named_arm_matches_pinocchio(name: str) -> None:
    model = ArmModel.from_urdf(name)
    err = _errors(model, _pinocchio(model), states=20)
    assert max(err.values()) < TOL, err


@pytest.mark.parametrize("name", sorted(set(STANDARD_ARMS) - {"panda", "ur5"}))
def test_every_standard_arm_matches_pinocchio(name: str) -> None:
    model = ArmModel.from_urdf(name)
    err = _errors(model, _pinocchio(model), states=3)
    assert max(err.values()) < TOL, err


@pytest.mark.parametrize("name", sorted(STANDARD_ARMS))
def test_forward_dynamics_by_newton_euler_equals_the_differentiated_bias(name: str) -> None:
    """Chains of revolute joints get C qd + G by recursive Newton-Euler in the forward
    dynamics; it equals M^-1 (tau - tau_ext - C qd - G) with the differentiated C qd, and
    takes fewer instructions."""
    model = ArmModel.from_urdf(name)
    assert "prismatic" not in model.params.joint_types  # revolute or continuous
    fd, M = model.functions["forward_dynamics"], model.functions["M"]
    assert fd.n_instructions() < M.n_instructions() + model.functions["C_qd"].n_instructions()
    rng = np.random.default_rng(1)
    for _ in range(10):
        q, qd = rng.uniform(-np.pi, np.pi, model.n), rng.uniform(-3, 3, model.n)
        tau, tau_ext = rng.normal(0, 10, model.n), rng.normal(0, 5, model.n)
        want = np.linalg.solve(model.M(q), tau - tau_ext - model.C_qd(q, qd) - model.G(q))
        np.testing.assert_allclose(model.qdd(q, qd, tau, tau_ext), want, rtol=1e-10,
                                   atol=1e-10 * np.abs(want).max())


def test_a_revolute_spatial_arm_matches_pinocchio() -> None:
    """Newton-Euler's bias on skew axes and tilted inertias (SPATIAL, its prismatic joint
    made revolute), against Pinocchio's articulated-body algorithm."""
    text = SPATIAL.replace('type="prismatic"', 'type="revolute"', 1)
    model = ArmModel.from_urdf(text)
    assert model.params.joint_types == ("revolute",) * 3
    err = _errors(model, _pinocchio(model, text), states=20)
    assert max(err.values()) < TOL, err


def test_the_fingers_are_loads(panda: ArmModel) -> None:
    """Without the fingers' masses G changes: they are kept, not dropped."""
    text = open(panda.params.source, encoding="utf-8").read()
    start = text.index('<link name="panda_leftfinger">')
    stop = text.index("</link>", start)
    light = ArmModel.from_urdf(text[:start] + '<link name="panda_leftfinger"/>'
                               + text[stop + len("</link>"):])
    q = np.array([0.1, 0.4, -0.2, -1.5, 0.3, 1.2, 0.5])
    assert np.abs(panda.G(q) - light.G(q)).max() > 1e-3


# -- 2. URDFs written here --------------------------------------------------------------


def test_spatial_arm_matches_pinocchio() -> None:
    model = ArmModel.from_urdf(SPATIAL)
    assert model.n == 3 and model.params.tip == "hand"
    assert model.params.joint_types == ("revolute", "prismatic", "revolute")
    assert model.params.locked == ("jfinger",)
    err = _errors(model, _pinocchio(model, SPATIAL), states=20)
    assert max(err.values()) < TOL, err


@pytest.mark.parametrize("n", [2, 3])
def test_planar_urdf_reproduces_the_planar_generator(n: int) -> None:
    p = ArmParameters(masses=[2.0, 1.5, 1.0][:n], lengths=[0.2, 0.3, 0.25][:n],
                      com=[0.1, 0.12, 0.05][:n], inertias=[0.027, 0.02, 0.01][:n])
    planar = ArmModel(p)
    urdf = ArmModel.from_urdf(planar_urdf(p), gravity=[0.0, -9.81, 0.0])
    assert urdf.n == n and urdf.params.tip == "tip"
    rng = np.random.default_rng(n)
    for _ in range(20):
        q, qd = rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n)
        for a, b in [(urdf.M(q), planar.M(q)), (urdf.C(q, qd), planar.C(q, qd)),
                     (urdf.G(q), planar.G(q)), (urdf.kappa(q)[:2], planar.kappa(q)),
                     (urdf.J(q)[:2], planar.J(q)),
                     (urdf.qdd(q, qd, qd, q), planar.qdd(q, qd, qd, q)),
                     (urdf.energy(q, qd), planar.energy(q, qd))]:
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        assert abs(urdf.kappa_pose(q)[5] - np.angle(np.exp(1j * q.sum()))) < 1e-12


# -- 3. Property 2 and consistency ------------------------------------------------------


@pytest.mark.parametrize("source", ["panda", SPATIAL])
def test_property_2_mdot_minus_2c_is_skew(source: str) -> None:
    model = ArmModel.from_urdf(source)
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(5):
        q, qd = rng.uniform(-2, 2, model.n), rng.uniform(-2, 2, model.n)
        Mdot = (model.M(q + h * qd) - model.M(q - h * qd)) / (2 * h)  # numerical dM/dt
        S = Mdot - 2 * model.C(q, qd)
        scale = max(1.0, np.abs(Mdot).max())
        assert np.abs(S + S.T).max() < 1e-7 * scale
        x = rng.normal(size=model.n)
        assert abs(x @ S @ x) < 1e-7 * scale * (x @ x)


def test_gravity_is_the_potential_gradient_and_kappa_jacobian(panda: ArmModel) -> None:
    q = np.array([0.3, -0.5, 0.2, -1.8, 0.1, 1.5, -0.4])
    h, eye = 1e-6, np.eye(7)
    dV = [(panda.potential_energy(q + h * e) - panda.potential_energy(q - h * e)) / (2 * h)
          for e in eye]
    np.testing.assert_allclose(panda.G(q), dV, atol=1e-6)
    dk = np.column_stack([(panda.kappa(q + h * e) - panda.kappa(q - h * e)) / (2 * h)
                          for e in eye])
    np.testing.assert_allclose(panda.J(q), dk, atol=1e-8)
    R = panda.functions["rotation"](q).full()
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_free_swing_conserves_energy(panda: ArmModel) -> None:
    q, qd, dt = np.array([0.0, 0.3, 0.0, -1.5, 0.0, 1.8, 0.7]), np.zeros(7), 1e-3
    zero = np.zeros(7)

    def f(x):
        return np.concatenate((x[7:], panda.qdd(x[:7], x[7:], zero, zero)))

    x = np.concatenate((q, qd))
    e0 = panda.energy(q, qd)
    for _ in range(300):  # RK4 over 0.3 s
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.abs(x[7:]).max() > 0.1  # it moved
    assert abs(panda.energy(x[:7], x[7:]) - e0) < 1e-8


# -- 4. the interface blocks use --------------------------------------------------------


def test_robot_dynamics_take_a_urdf_arm(panda: ArmModel) -> None:
    robot = Robot(panda, q0=np.zeros(7))
    q = np.array([0.1, 0.2, 0.3, -1.0, 0.1, 1.0, 0.0])
    x = np.concatenate((q, np.zeros(7)))
    p = block_parameters(robot, None)
    xdot = robot.derivative(0.0, x, (panda.G(q), np.zeros(7)), p, np)
    np.testing.assert_allclose(xdot, 0.0, atol=1e-12)  # gravity compensated
    m = panda.on(casadi_xp)
    assert m.M(ca.SX.sym("q", 7)).shape == (7, 7)
    assert m.C(ca.MX.sym("q", 7), ca.MX.sym("qd", 7)).shape == (7, 7)
    assert panda.on(np) is panda
    assert set(panda.functions) >= {"M", "C", "G", "kappa", "J", "Jdot_qd", "forward_dynamics"}
    assert panda.task_dim == 3 and panda.J(q).shape == (3, 7)


def test_robot_block_outputs_take_a_urdf_arm(panda: ArmModel) -> None:
    robot = Robot(panda, q0=np.zeros(7))
    ev = evaluate_block(robot, inputs={"tau": np.zeros(7), "tau_ext": np.zeros(7)})
    assert ev["x"].shape == (3,)


def test_base_tip_and_gravity_options() -> None:
    model = ArmModel.from_urdf(SPATIAL, tip="c", gravity=0.0)
    assert model.n == 3 and model.params.tip == "c"
    np.testing.assert_allclose(model.G([0.1, 0.2, 0.3]), 0.0, atol=0)
    sub = ArmModel.from_urdf(SPATIAL, base="a")
    assert sub.params.joint_names == ("jb", "jc")
    full = ArmModel.from_urdf(SPATIAL)  # the sub-chain's M is the full M's lower block
    np.testing.assert_allclose(full.M([0.0, 0.1, 0.2])[1:, 1:], sub.M([0.1, 0.2]), atol=1e-14)
    assert default_tip(SPATIAL) == "hand" and default_tip(SPATIAL, base="b") == "hand"


@pytest.mark.parametrize(("source", "kwargs", "pattern"), [
    ("no-such-arm", {}, "neither a URDF file nor a standard arm"),
    ("<robot", {}, "not valid XML"),
    ("<model/>", {}, "not <robot>"),
    (SPATIAL, {"tip": "nowhere"}, "tip = 'nowhere' is not a link"),
    (SPATIAL, {"base": "c", "tip": "a"}, "is not below base"),
    (SPATIAL, {"tip": "world"}, "no movable joint"),
    (SPATIAL, {"gravity": [1, 2]}, "magnitude or a 3-vector"),
    (SPATIAL.replace('type="prismatic"', 'type="floating"', 1), {}, "floating"),
    (SPATIAL.replace('type="fixed"', 'type="spherical"', 1), {}, "spherical"),
])
def test_errors_name_the_problem(source: str, kwargs: dict, pattern: str) -> None:
    with pytest.raises(UrdfError, match=pattern):
        ArmModel.from_urdf(source, **kwargs)


def test_module_doctests() -> None:
    result = doctest.testmod(urdf_model)
    assert result.attempted > 0 and result.failed == 0


# -- 5. scenarios -----------------------------------------------------------------------

PANDA_HOME = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]


def _panda_scenario(**robot) -> dict:
    return {"robot": {"description": "panda", "q0": PANDA_HOME, **robot},
            "environment": {"rest": PANDA_HOME},
            "desired": {"amplitude": [0.1] * 7},
            "inner_loop": {"q_centres": 3, "qd_centres": 3}}


def test_scenario_with_a_description() -> None:
    from admittance.analysis.scenario import parse_scenario

    s = parse_scenario(_panda_scenario())
    assert s.n_joints == 7 and s["robot"]["description"] == "panda"
    assert not {"masses", "lengths", "inertias", "com_fraction"} & set(s["robot"])
    again = parse_scenario(s.as_dict())  # the round trip the CLI and sweeps make
    assert again.as_dict() == s.as_dict()


def test_scenario_description_path_is_relative_to_the_file(tmp_path) -> None:
    from admittance.analysis.scenario import load_scenario

    (tmp_path / "arm.urdf").write_text(SPATIAL, encoding="utf-8")
    (tmp_path / "s.toml").write_text(
        '[robot]\ndescription = "arm.urdf"\nq0 = [0.1, 0.0, 0.2]\n'
        "[environment]\nrest = [0.1, 0.1, 0.2]\n[desired]\namplitude = [0.1, 0.1, 0.1]\n",
        encoding="utf-8")
    s = load_scenario(tmp_path / "s.toml")
    assert s["robot"]["description"] == str((tmp_path / "arm.urdf").resolve())
    assert s.n_joints == 3


@pytest.mark.parametrize(("change", "key", "pattern"), [
    ({"robot": {"masses": [1.0] * 7}}, "robot.description", "robot.masses cannot be given"),
    ({"robot": {"masses": [1.0] * 7, "com_fraction": 0.4}}, "robot.description",
     "robot.masses, robot.com_fraction cannot"),
    ({"robot": {"description": "nao"}}, "robot.description", "neither a standard arm"),
    ({"robot": {"description": 7}}, "robot.description", "must be a string"),
    ({"robot": {"q0": [0.0] * 6}}, "robot.q0", "has 6 entries, the arm 'panda' has 7"),
    ({"environment": {"rest": [0.0] * 2}}, "environment.rest", "has 2 entries"),
    ({"desired": {"amplitude": [0.1] * 8}}, "desired.amplitude", "has 8 entries"),
    ({"robot": {"q0": [0.0] * 7}}, "robot.q0[3]", "outside its limits"),
    ({"environment": {"rest": [*PANDA_HOME[:5], -0.5, 0.8]}}, "environment.rest[5]",
     "panda_joint6 is outside"),
    ({"desired": {"amplitude": [0.1, 2.2, 0, 0, 0, 0, 0]}}, "desired.amplitude[1]",
     r"environment.rest \+ desired.amplitude = 1.9"),
])
def test_scenario_description_errors_name_the_key(change: dict, key: str, pattern: str) -> None:
    from admittance.analysis.scenario import ScenarioError, parse_scenario

    data = _panda_scenario()
    for section, keys in change.items():
        data.setdefault(section, {}).update(keys)
    with pytest.raises(ScenarioError, match=pattern) as info:
        parse_scenario(data)
    assert info.value.key == key


def test_robots_page_examples_run() -> None:
    from pathlib import Path

    page = Path(__file__).resolve().parents[1] / "docs" / "robots.rst"
    result = doctest.testfile(str(page), module_relative=False,
                              optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


def test_the_shipped_panda_scenario_learns_k_star_on_seven_joints() -> None:
    """docs/scenarios/panda.toml, its learning run shortened (computed-torque inner loop,
    15 intervals of 50 ms): the ADP outer loop learns the 7 x 14 K* of python-control's
    LQR within 1e-6 over the whole gain (the --quick reproduction: 1.4e-8 and 2.7e-8)."""
    from pathlib import Path

    import control as ct

    from admittance.analysis import reproduce as rp
    from admittance.analysis.lqr import environment_matrices
    from admittance.analysis.scenario import load_scenario, parse_scenario

    path = Path(__file__).resolve().parents[1] / "docs" / "scenarios" / "panda.toml"
    data = load_scenario(path).as_dict()
    assert data["robot"]["description"] == "panda" and data["inner_loop"]["basis"] == "per_joint"
    data["inner_loop"]["controller"] = "computed_torque"
    data["learning"].update(intervals=15, interval=0.05, start=0.3)
    data["durations"]["after_learning"] = 0.05
    s = parse_scenario(data)
    assert s.n_joints == 7
    study = rp.run_learning(s, 1.0, reference=False)
    def per_joint(key: str) -> np.ndarray:
        return np.diag(np.broadcast_to(np.asarray(s.get(key), dtype=float), (7,)))

    A, B = environment_matrices(per_joint("environment.damping"),
                                per_joint("environment.stiffness"),
                                -float(s.get("desired.decay")) * np.eye(7))
    Qx = np.kron([[1.0, -1.0], [-1.0, 1.0]], np.eye(7))
    K_star, _, _ = ct.lqr(A, B, Qx, s.get("cost.R") * np.eye(7))
    assert study.K.shape == (7, 14)
    np.testing.assert_allclose(study.lqr.K, K_star, atol=1e-9)
    assert np.linalg.norm(study.K - K_star) < 1e-6
