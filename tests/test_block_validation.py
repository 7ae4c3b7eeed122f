"""Every block and study checks its parameters when it is built (issue 12, item 5).

The known cases that were accepted silently or refused late or misleadingly,
each now refused at construction with the value and the rule; the
non-stabilizing ``K0`` that the policy iteration reported as missing
excitation (or learned the anti-stabilizing Riccati solution from); and a
Hypothesis sweep of random floats (NaN, inf, negatives, huge, tiny) through
the numeric parameters of the constructors: each either builds a block with
finite stored values or raises a project error naming the parameter, never a
stray ``OverflowError``, ``TypeError``, ``LinAlgError`` or ``ControlArgument``.
"""

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from admittance.analysis.adp import (
    RankDeficientDataError,
    linear_system_data,
    policy_iteration,
)
from admittance.analysis.adp_studies import learn_environment
from admittance.analysis.lqr import NotStabilizingError, environment_lqr
from admittance.blocks import (
    AdmittanceError,
    ArmModel,
    ArmParameters,
    BlockError,
    CartesianWall,
    DesiredTrajectory,
    JointDampingStiffness,
    JointMassDampingStiffness,
    MomentumObserver,
    PDGravity,
    SimulationError,
)
from admittance.blocks.admittance import Admittance, PolicyAdmittance
from admittance.blocks.adp_learner import ADPLearner, PolicyState
from admittance.blocks.computed_torque import ComputedTorque
from admittance.blocks.exploration import ExplorationNoise
from admittance.blocks.observer import (
    BANDWIDTH_RANGE,
    ObserverGain,
    bandwidth_gain,
    gain_from_matrices,
    observer_gain,
)
from admittance.blocks.validation import (
    policy_gain,
    positive_definite,
    positive_integer,
    positive_scalar,
    square_matrix,
)

ARM = ArmModel(ArmParameters.table1())
K0 = [[-1.0, 0.1]]


def learner(**change):
    args = {"K0": K0, "Q": 1.0, "R": 1.0, "interval": 0.05, "intervals": 40, **change}
    return ADPLearner(**args, name="learner")


# -- the cases of the issue ----------------------------------------------------------------


def test_an_absurd_observer_bandwidth_is_refused_with_the_rule():
    with pytest.raises(BlockError, match=r"block 'obs': w_o = 1000000000.0 rad/s is outside "
                       r"\[sqrt\(eps\), 1/sqrt\(eps\)\] = \[1.49e-08, 6.71e\+07\]") as err:
        MomentumObserver.from_bandwidth(1e9, ARM, name="obs")
    print(err.value)
    for w_o in (1e200, 1e-12):
        with pytest.raises(ValueError, match=re.escape(f"w_o = {w_o!r} rad/s is outside")) as err:
            bandwidth_gain(2, w_o)
        assert not isinstance(err.value, OverflowError)
    for w_o, match in ((np.nan, "w_o = nan must be finite"), (np.inf, "w_o = inf must be finite"),
                       (-1.0, "w_o = -1.0 must be a positive number"),
                       (True, "w_o = True must be a real number"),
                       ("fast", "w_o = 'fast' must be a real number")):
        with pytest.raises(ValueError, match=match):
            bandwidth_gain(2, w_o)
    # the ends of the range are designed to 1e-10: L1 = sqrt(2) w_o, L2 = -w_o^2
    for w_o in BANDWIDTH_RANGE:
        g = bandwidth_gain(2, w_o)
        assert g.L1[0, 0] == pytest.approx(np.sqrt(2.0) * w_o, rel=1e-10)
        assert g.L2[0, 0] == pytest.approx(-w_o**2, rel=1e-10)
    # the same rule on covariances: Q_tau / R_c = w_o^4 within [eps^2, 1/eps^2]
    with pytest.raises(ValueError, match=r"Q_tau / R_c .* must lie within \[eps\^2, 1/eps\^2\]"):
        observer_gain(2, 1e300, 1.0)
    with pytest.raises(ValueError, match="Q_tau / R_c"):
        observer_gain(1, 1.0, 1e40)


def test_observer_gains_that_overflow_or_were_written_by_hand_with_nan():
    with pytest.raises(ValueError, match=r"A_tau has the eigenvalues \[-1e\+308\]: its rates "
                       r"must be at most 1/sqrt\(eps\) = 6.71e\+07 1/s"):
        bandwidth_gain(1, 100.0, A_tau=-1e308)
    with pytest.raises(ValueError, match="A_tau must be zero .* or Hurwitz"):
        bandwidth_gain(1, 100.0, A_tau=1e308)
    bad = ObserverGain(np.array([[np.nan], [1.0]]), np.array([[np.nan]]), np.array([[1.0]]),
                       np.array([-1.0]), np.zeros((1, 1)))
    one = ArmModel(ArmParameters([1.0], [0.3], [0.15], [0.01]))
    with pytest.raises(BlockError, match="parameter 'gain.L1' has non-finite entries"):
        MomentumObserver(one, bad, name="obs")


@pytest.mark.parametrize(("change", "match"), [
    ({"tol": -1}, r"parameter 'tol' must be a positive number .*, got -1.0"),
    ({"tol": np.nan}, "parameter 'tol' must be finite, got nan"),
    ({"tol": "tight"}, "parameter 'tol' must be a real number"),
    ({"R": 0}, r"parameter 'R' must be positive definite .*smallest eigenvalue is 0"),
    ({"R": 1e-20}, r"parameter 'R' must be positive definite.*singular to working precision"),
    ({"Q": -1}, r"parameter 'Q' must be positive semidefinite .*smallest eigenvalue is -1"),
    ({"K0": [[-1.0, 0.0, 0.1, 0.0], [0.0, -1.0, 0.0, 0.1]], "Q": [[1.0, 0.0], [0.5, 1.0]]},
     r"parameter 'Q' must be a symmetric matrix"),
    ({"max_iter": 0}, r"parameter 'max_iter' must be a positive integer .*, got 0"),
    ({"max_iter": 2.5}, "parameter 'max_iter' must be a positive integer"),
    ({"interval": 0.0}, r"parameter 'interval' must be a positive number \[s\]"),
    ({"interval": np.inf}, "parameter 'interval' must be finite"),
    ({"intervals": 40.0}, "parameter 'intervals' must be a positive integer"),
    ({"intervals": 10**9}, r"'intervals' = 1000000000 makes the learner keep 10,000,000,010"),
    ({"start": np.nan}, "parameter 'start' must be finite"),
    ({"start": -0.5}, "parameter 'start' must be >= 0"),
    ({"decoupled": "yes"}, "parameter 'decoupled' must be True or False"),
    ({"match_observer": 1}, "parameter 'match_observer' must be True or False"),
    ({"free_response": "auto"}, "parameter 'free_response' must be True, False or None"),
    ({"observer": (100.0, 5000.0)}, r"parameter 'observer': the gains .* eigenvalues "
     r"\[-136.603, 36.6025\], which must all have a negative real part"),
    ({"observer": (np.nan, -5000.0)}, "parameter 'L1' has non-finite entries"),
    ({"K0": [[np.nan, 0.1]]}, r"parameter 'K0' has non-finite entries \[\[nan, 0.1\]\]"),
    ({"K0": [[1.0, 2.0, 3.0]]}, r"\(n, 2n\) policy gain, got shape \(1, 3\)"),
])
def test_learner_parameters_are_refused_at_construction(change, match):
    with pytest.raises(BlockError, match=match) as err:
        learner(**change)
    assert err.value.block == "learner"
    print(err.value)


def test_learner_accepts_what_the_policy_iteration_accepts():
    ok = learner(Q=[0.0], R=2.0, tol=1e-300, max_iter=np.int64(5), start=0.0,
                 free_response=None, decoupled=np.bool_(True))
    assert ok.params["tol"] == 1e-300 and ok.params["max_iter"] == 5
    assert isinstance(ok.params["max_iter"], int)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"amplitude": -1.0}, r"parameter 'amplitude' must be >= 0 \(a size; a sign or a shift "
     r"goes in the phases\), got -1.0"),
    ({"amplitude": np.nan}, "parameter 'amplitude' must be finite"),
    ({"amplitudes": [0.1, -0.1], "frequencies": [1.0, 2.0]}, "amplitudes >= 0"),
    ({"amplitudes": []}, "parameter 'amplitudes' must be a non-empty vector"),
    ({"frequencies": [np.inf]}, "parameter 'frequencies' has non-finite entries"),
    ({"frequencies": [-2.0]}, "frequencies >= 0"),
    ({"phases": np.nan}, "parameter 'phases' has non-finite entries"),
    ({"n": True}, "parameter 'n' must be a positive integer"),
    ({"terms": 8.0}, "parameter 'terms' must be a positive integer"),
])
def test_exploration_parameters(kwargs, match):
    with pytest.raises(BlockError, match=match):
        ExplorationNoise(**kwargs)
    assert np.all(ExplorationNoise(amplitude=0.0).params["amplitudes"] == 0.0)  # switched off


def test_policy_gain_says_non_finite_not_shape():
    with pytest.raises(ValueError, match=r"parameter 'K0' has non-finite entries \[\[nan, "
                       r"0.1\]\]: a policy gain must be finite"):
        policy_gain([[np.nan, 0.1]])
    with pytest.raises(ValueError, match=r"must be a finite \(n, 2n\) policy gain, got shape"):
        policy_gain([[1.0, 2.0, 3.0]])
    with pytest.raises(ValueError, match="must be a real"):
        policy_gain("K*")
    with pytest.raises(BlockError, match="block 'adm'.*non-finite"):
        PolicyAdmittance([[np.inf, 0.1]], 0.3, name="adm")
    with pytest.raises(ValueError, match=r"K0 has non-finite entries \[\[nan, 0.1\]\]"):
        policy_iteration(np.zeros((5, 4)), np.zeros((5, 4)), np.zeros((5, 2)), np.eye(2), 1.0,
                         [[np.nan, 0.1]])


# -- a K0 that does not stabilize -----------------------------------------------------------

ENV = environment_lqr(0.01, 1.0, -1.0, 1.0, 1.0)  # eig(A - B K0) = -100 + 100 K1, -1


def _data(K1):
    from admittance.analysis.adp import exploration_noise

    return linear_system_data(ENV.A, ENV.B, [[K1, 0.1]], [0.0, 0.2], np.linspace(0, 2, 41),
                              lambda t: [exploration_noise(t)])


def test_a_slightly_unstable_K0_is_named_instead_of_learning_the_wrong_riccati_solution():
    """K1 = 1.05 puts an eigenvalue of A - B K0 at +5: the data still have full rank, and
    the iteration used to converge to the anti-stabilizing solution (K1 = +2.41)."""
    with pytest.raises(NotStabilizingError, match=r"K0 = \[\[1.05, 0.1\]\] does not stabilize "
                       r"the system that made the data: .*negative eigenvalue") as err:
        policy_iteration(*_data(1.05), ENV.Q, ENV.R, [[1.05, 0.1]])
    message = str(err.value)
    print(message)
    assert "exactly 1 in the open right half plane" in message
    assert "K1 < G_E" in message and "The data grow" in message
    # the stabilizing K0 of the same data-making loop still learns K* (K0 need not be the
    # behaviour policy, but a non-stabilizing one is not allowed as the start either)
    with pytest.raises(NotStabilizingError):
        policy_iteration(*_data(-1.0), ENV.Q, ENV.R, [[1.05, 0.1]])
    res = policy_iteration(*_data(-1.0), ENV.Q, ENV.R, K0)
    assert np.abs(res.K - ENV.K).max() < 1e-8


def test_a_strongly_unstable_K0_is_not_reported_as_missing_excitation_alone():
    with pytest.raises(RankDeficientDataError, match="not excited") as err:
        policy_iteration(*_data(1.5), ENV.Q, ENV.R, [[1.5, 0.1]])
    message = str(err.value)
    print(message)
    assert "The data grow" in message and "does not stabilize" in message
    assert message.index("K1 < G_E") < message.index("richer exploration noise")
    # data that do not grow keep the old message alone
    with pytest.raises(RankDeficientDataError) as err:
        policy_iteration(*(a[:3] for a in _data(-1.0)), ENV.Q, ENV.R, K0)
    assert "grow" not in str(err.value)


@pytest.mark.parametrize(("K1", "rate", "match"), [
    (1.05, 5.0, "does not stabilize the system that made the data"),
    (1.5, 50.0, "not excited. The data grow"),
])
def test_the_learner_names_a_non_stabilizing_K0_and_the_growth_rate(K1, rate, match):
    with pytest.raises(SimulationError, match=match) as err:
        learn_environment(1.0, K0=[[K1, 0.1]], dt=1e-3)
    message = str(err.value)
    print(message)
    estimate = float(message.split("real part of about +")[1].split(" ")[0])
    assert estimate == pytest.approx(rate, rel=0.25)  # eig(A - B K0) = -100 + 100 K1


# -- every other constructor -----------------------------------------------------------------


@pytest.mark.parametrize(("call", "match"), [
    (lambda: Admittance(-1.0, -1.0, -1.0), r"parameter 'mass' must be positive definite"),
    (lambda: Admittance(1.0, [[1.0, 2.0], [-2.0, 1.0]], 1.0), None),  # a skew damping part
    (lambda: Admittance(1.0, 1.0, [[1.0, 0.5], [0.0, 1.0]]),
     "parameter 'stiffness' must be a symmetric matrix"),
    (lambda: Admittance(1e-310, 1.0, 1.0), r"M_d\^-1 G_d and M_d\^-1 C_d overflow"),
    (lambda: Admittance(1.0, -1.0, 1.0), "not stable.*'mass', 'damping', 'stiffness'"),
    (lambda: Admittance(1.0, 1.0, 1.0, n=2.0), "parameter 'n' must be a positive integer"),
    (lambda: Admittance(1.0, 1.0, 1.0, initial=[np.nan] * 4), "parameter 'initial'"),
    (lambda: Admittance.stiffness_only(-2.0), r"stiffness_only with parameter 'stiffness' = "
     r"-2.0 .*'mass' must be positive definite"),
    (lambda: Admittance.stiffness_only(2.0, 1e200), r"parameter 'bandwidth' = 1e\+200.*'mass' "
     "must be invertible"),
    (lambda: Admittance.stiffness_only(2.0, np.inf), "parameter 'bandwidth' must be finite"),
    (lambda: PolicyAdmittance(K0, 0.3, 1e300), r"parameter 'bandwidth' must be <= 1.34078e\+154"),
    (lambda: PolicyAdmittance(K0, [0.3, 0.2]), r"parameter 'q0' must be a finite scalar or "
     r"\(1,\) vector"),
    (lambda: PolicyAdmittance(K0, np.nan), "parameter 'q0' has non-finite"),
    (lambda: PolicyState(0.3, n=0), "parameter 'n' must be a positive integer"),
    (lambda: PolicyState("rest"), "parameter 'q0' must be a real"),
    (lambda: JointDampingStiffness(0.1, 1.0, n=True), "parameter 'n' must be a positive integer"),
    (lambda: CartesianWall(0.1, True, model=ARM), "parameter 'k' must be a real number"),
    (lambda: ComputedTorque(ARM, K=[1.0, np.nan]), "parameter 'K' must have every entry finite "
     "and > 0"),
    (lambda: ComputedTorque(ARM, Lambda=[1.0, 2.0, 3.0]), "'Lambda' must be a scalar or 2 "
     "per-joint values"),
    (lambda: PDGravity(ARM, kp=0.0), "parameter 'kp' must have every entry finite and > 0"),
    (lambda: PDGravity(ARM, kd="stiff"), "parameter 'kd' must be a scalar or 2 per-joint"),
    (lambda: PDGravity("table1"), "parameter 'model' must be an ArmModel"),
    (lambda: DesiredTrajectory.exosystem(0.0, 1e200, 1e200), r"not finite at t = 0: qd_d\(0\)"),
    (lambda: DesiredTrajectory.exosystem(0.0, [1.0, 1.0], U=[[-1e300, 1e300], [0.0, -1e300]]),
     r"not finite at t = 0: qdd_d\(0\)"),
    (lambda: DesiredTrajectory(lambda t: np.nan, np.sin, np.cos),
     "parameter 'position' must return finite real numbers; at t = 0 it returns nan"),
])
def test_block_constructors(call, match):
    if match is None:
        call()
        return
    with pytest.raises(BlockError, match=match) as err:
        call()
    print(err.value)


def test_shared_helpers_name_the_value_and_the_rule():
    with pytest.raises(ValueError, match=r"^n = 0 must be a positive integer \(joints\)$"):
        positive_integer(0, "n", reason="joints")
    with pytest.raises(BlockError, match=r"^block 'b': parameter 'w' must be a positive number "
                       r"\[rad/s\], got -1.0$"):
        positive_scalar(-1, "w", "b", unit="rad/s")
    assert positive_scalar(np.float32(2.0), "w") == 2.0
    with pytest.raises(ValueError, match="must be a real number"):
        positive_scalar(10**400, "w")  # an int beyond the largest float: no OverflowError
    with pytest.raises(BlockError, match=r"parameter 'R' has shape \(3,\)"):
        square_matrix([1.0, 2.0, 3.0], 2, "R", "learner")
    # scale-free by default, check_weight's absolute rule with floor=1
    assert positive_definite(1e-20, 1, "Q_tau")[0, 0] == 1e-20
    with pytest.raises(ValueError, match="singular to working precision"):
        positive_definite(1e-20, 1, "R", floor=1.0)
    # entries near the largest float: no overflow in the symmetrization or eigenvalues
    big = positive_definite([[1e308, 1e308], [1e308, 1.7e308]], 2, "M")
    assert np.all(np.isfinite(big))


# -- random floats through every numeric parameter --------------------------------------------

SPECIAL = [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e308, -1e308, 1.7976931348623157e308,
           5e-324, -5e-324, 1e-300, 1e200, -1e200, 1e9, -1.0]
FLOATS = st.one_of(st.sampled_from(SPECIAL), st.floats(allow_nan=True, allow_infinity=True))

# (parameter name that must appear in a refusal, constructor of one float)
CONSTRUCTORS = [
    ("w_o", lambda x: MomentumObserver.from_bandwidth(x, ARM)),
    ("w_o", lambda x: bandwidth_gain(2, x)),
    ("Q_tau", lambda x: observer_gain(2, x, 1.0)),
    ("R_c", lambda x: observer_gain(2, 1e8, x)),
    ("L1", lambda x: gain_from_matrices(x, -2500.0, n=2)),
    ("L2", lambda x: gain_from_matrices(50.0, x, n=2)),
    ("A_tau", lambda x: bandwidth_gain(2, 100.0, A_tau=x)),
    ("p0", lambda x: MomentumObserver(ARM, p0=x)),
    ("tau0", lambda x: MomentumObserver(ARM, tau0=x)),
    ("K0", lambda x: learner(K0=[[x, 0.1]])),
    ("K0", lambda x: learner(K0=[[-1.0, x]])),
    ("Q", lambda x: learner(Q=x)),
    ("R", lambda x: learner(R=x)),
    ("interval", lambda x: learner(interval=x)),
    ("start", lambda x: learner(start=x)),
    ("tol", lambda x: learner(tol=x)),
    ("max_iter", lambda x: learner(max_iter=x)),
    ("intervals", lambda x: learner(intervals=x)),
    ("L1", lambda x: learner(observer=(x, -5000.0))),
    ("L2", lambda x: learner(observer=(100.0, x))),
    ("q0", lambda x: PolicyState(x)),
    ("amplitude", lambda x: ExplorationNoise(amplitude=x)),
    ("frequencies", lambda x: ExplorationNoise(frequencies=[1.0, x])),
    ("amplitudes", lambda x: ExplorationNoise(frequencies=[1.0], amplitudes=[x])),
    ("phases", lambda x: ExplorationNoise(phases=x)),
    ("mass", lambda x: Admittance(x, 2.0, 4.0)),
    ("damping", lambda x: Admittance(0.1, x, 4.0)),
    ("stiffness", lambda x: Admittance(0.1, 2.0, x)),
    ("stiffness", lambda x: Admittance.stiffness_only(x)),
    ("bandwidth", lambda x: Admittance.stiffness_only(2.0, x)),
    ("K0", lambda x: PolicyAdmittance([[x, 0.7]], 0.3)),
    ("q0", lambda x: PolicyAdmittance(K0, x)),
    ("bandwidth", lambda x: PolicyAdmittance(K0, 0.3, x)),
    ("damping", lambda x: JointDampingStiffness(x, 1.0)),
    ("stiffness", lambda x: JointDampingStiffness(0.01, [[1.0, x], [x, 1.0]])),
    ("q0", lambda x: JointDampingStiffness(0.01, 1.0, x)),
    ("mass", lambda x: JointMassDampingStiffness(x, 0.01, 1.0, model=ARM)),
    ("wall", lambda x: CartesianWall(x, 1000.0, model=ARM)),
    ("k", lambda x: CartesianWall(0.19, x, model=ARM)),
    ("c", lambda x: CartesianWall(0.19, 1000.0, x, model=ARM)),
    ("rest", lambda x: DesiredTrajectory.exosystem(x, 0.2, 1.0)),
    ("amplitude", lambda x: DesiredTrajectory.exosystem(0.3, x, 1.0)),
    ("decay", lambda x: DesiredTrajectory.exosystem(0.3, 0.2, x)),
    ("U", lambda x: DesiredTrajectory.exosystem(0.0, [1.0, 0.5], U=[[-1.0, x], [0.0, -2.0]])),
    ("K", lambda x: ComputedTorque(ARM, K=x)),
    ("Lambda", lambda x: ComputedTorque(ARM, Lambda=[2.0, x])),
    ("kp", lambda x: PDGravity(ARM, kp=x)),
    ("kd", lambda x: PDGravity(ARM, kd=x)),
]


def _finite(value):
    if isinstance(value, ObserverGain):
        return all(np.all(np.isfinite(getattr(value, k))) for k in ("L", "eigenvalues", "A_tau"))
    if isinstance(value, (float, int, np.ndarray, np.number)):
        return bool(np.all(np.isfinite(value)))
    return True  # models, callables


def _check(name, build, x):
    """``build(x)`` makes a block (or gain) with finite stored values, or refuses ``x`` with
    a project error whose message names the parameter."""
    try:
        built = build(x)
    except Exception as exc:  # the type is what is checked
        assert isinstance(exc, AdmittanceError) or type(exc) is ValueError, \
            f"{name} = {x!r}: {type(exc).__name__}: {exc}"
        assert not isinstance(exc, np.linalg.LinAlgError)
        assert name in str(exc), f"{name} = {x!r}: the message does not name it: {exc}"
        return
    if isinstance(built, ObserverGain):
        assert _finite(built), f"{name} = {x!r}: {built}"
        return
    for key, value in built.params.items():
        assert _finite(value), f"{name} = {x!r}: stored {key} = {value!r}"
    if built.state_shape:
        assert np.all(np.isfinite(built.initial_state))


@settings(derandomize=True, max_examples=50, deadline=None)
@given(index=st.integers(0, len(CONSTRUCTORS) - 1), x=FLOATS)
def test_random_floats_build_finite_blocks_or_name_the_parameter(index, x):
    _check(*CONSTRUCTORS[index], x)


@pytest.mark.parametrize(("name", "build"), CONSTRUCTORS,
                         ids=[f"{i}-{n}" for i, (n, _) in enumerate(CONSTRUCTORS)])
def test_every_constructor_sees_every_special_float(name, build):
    """The sweep above samples the pairs; this runs each constructor on every special value."""
    for x in SPECIAL:
        _check(name, build, x)
