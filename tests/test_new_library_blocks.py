"""Blocks from callables (FunctionBlock, ODEBlock), PID, routing and the lookup table
(issue 14, items 4 and 5): each against an independent reference (a closed form, numpy,
scipy, python-control), in the numeric and the compiled backend, and bad parameters
refused at construction with a BlockError naming the parameter."""

import math
import warnings
from itertools import pairwise

import casadi as ca
import control as ct
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from admittance.blocks import (
    PID,
    AdmittanceError,
    AlgebraicLoopError,
    BlockError,
    Constant,
    Demux,
    FunctionBlock,
    LinearSystem,
    Logger,
    LookupTable1D,
    Mux,
    ODEBlock,
    Selector,
    Signal,
    Sine,
    Step,
    Switch,
    evaluate_block,
)
from admittance.blocks.lookup import interpolate
from admittance.blocks.namespaces import casadi_xp
from admittance.diagrams import Diagram, simulate
from admittance.diagrams.compiled import BackendWarning

EPS = np.finfo(float).eps


def both_backends(diagram, t_final, dt=1e-3, **kwargs):
    """The RK4 run in the numeric and the compiled backend, and their largest difference
    over every logged signal and state (the compiled run must not have fallen back)."""
    a = simulate(diagram, t_final, dt=dt, **kwargs)
    b = simulate(diagram, t_final, dt=dt, backend="compiled", **kwargs)
    assert b.meta["backend"] == "compiled"
    worst = 0.0
    for name in a:
        assert a[name].shape == b[name].shape, name
        worst = max(worst, float(np.max(np.abs(a[name] - b[name]), initial=0.0)))
    for name in a.states:
        worst = max(worst, float(np.max(np.abs(a.states[name] - b.states[name]))))
    return a, b, worst


# -- FunctionBlock ------------------------------------------------------------------------------

def test_function_block_calls_fn_with_time_inputs_parameters_and_xp():
    seen = {}

    def fn(t, a, b, k, xp):
        seen["xp"] = xp
        return k * a @ b + t

    f = FunctionBlock(fn, inputs={"a": (2, 3), "b": 3}, outputs=2, params={"k": 2.0})
    A, v = np.arange(6.0).reshape(2, 3), np.array([1.0, -1.0, 0.5])
    out = evaluate_block(f, t=0.25, inputs={"a": A, "b": v})["y"]
    np.testing.assert_array_equal(out, 2.0 * A @ v + 0.25)
    assert seen["xp"] is np
    assert f.params["k"].shape == () and f.outputs["y"].feedthrough is None
    out = evaluate_block(f, inputs={"a": A, "b": v}, params={"k": -1.0})["y"]
    np.testing.assert_array_equal(out, -A @ v)
    # no xp in the signature: not passed; **kwargs receives the parameters
    g = FunctionBlock(lambda t, u, **kw: kw["k"] * u, params={"k": 3.0})
    assert float(evaluate_block(g, inputs={"u": 2.0})["y"]) == 6.0


def test_function_block_several_outputs_and_their_feedthrough():
    f = FunctionBlock(lambda t, a, b: (a + b, 2.0 * a), inputs={"a": (), "b": ()},
                      outputs={"s": (), "d": ()}, feedthrough={"d": ["a"]})
    assert f.outputs["s"].feedthrough is None and f.outputs["d"].feedthrough == ("a",)
    ev = evaluate_block(f, inputs={"a": 1.5, "b": 2.0})
    assert (float(ev["s"]), float(ev["d"])) == (3.5, 3.0)
    one = FunctionBlock(lambda t, u: u, feedthrough=())
    assert one.outputs["y"].feedthrough == ()


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(fn=3.0), "fn must be callable"),
    (dict(fn=lambda t: t), r"called as fn\(t, u\), which its signature \(t\) does not"),
    (dict(fn=lambda t, u, v: u, inputs={"u": ()}), r"fn\(t, u\)"),
    (dict(fn=lambda t, k, u: u, params={"k": 1.0}), r"fn\(t, u, k=\.\.\.\)"),
    (dict(fn=lambda t, u: u, params={"k": 1.0}), "parameter 'k' is not an argument of fn"),
    (dict(fn=lambda t, u, k: u, params={"k": math.nan}), "parameter 'k' has non-finite"),
    (dict(fn=lambda t, u, k: u, params={"k": "big"}), "parameter 'k' must be a real"),
    (dict(fn=lambda t, u, xp: u, params={"xp": 1.0}), "parameter name 'xp' is taken"),
    (dict(fn=lambda t, u: u, params={"u": 1.0}), "parameter name 'u' is taken"),
    (dict(fn=lambda t, u: u, params=[1.0]), "params must be a mapping"),
    (dict(fn=lambda t, u: u, inputs={"u": -2}), r"port 'u'.*positive sizes"),
    (dict(fn=lambda t, u: u, inputs={"u": "two"}), r"port 'u'.*must be an int or a tuple"),
    (dict(fn=lambda t, u: u, inputs=[2]), "inputs must be a mapping"),
    (dict(fn=lambda t, u: u, outputs="big"), "outputs must be a shape"),
    (dict(fn=lambda t, u: u, outputs={}), "at least one output"),
    (dict(fn=lambda t, u: u, outputs={"u": ()}), "'u' names both an input and an output"),
    (dict(fn=lambda t, u: u, feedthrough=["v"]), "feedthrough names input 'v'"),
    (dict(fn=lambda t, u: u, feedthrough={"z": []}), "feedthrough names output 'z'"),
    (dict(fn=lambda t, u: u, feedthrough=3), "feedthrough must be None, a sequence"),
])
def test_function_block_refuses_at_construction(kwargs, match):
    with pytest.raises(BlockError, match=match) as info:
        FunctionBlock(**kwargs, name="f")
    assert info.value.block == "f"


def test_a_wrong_shape_is_named_at_the_first_evaluation():
    f = FunctionBlock(lambda t, u: np.array([u, u]), outputs=3, name="dup")
    with pytest.raises(BlockError, match=r"block 'dup', port 'y': fn \(<lambda>\) returned "
                       r"shape \(2,\); the port declares \(3,\)"):
        evaluate_block(f, inputs={"u": 1.0})
    d = Diagram("wrong")
    d.add(Constant(1.0, name="c"), f, Logger({"v": 3}, name="log"))
    d.connect("c.y", "dup.u")
    d.connect("dup.y", "log.v")
    with pytest.raises(BlockError, match="block 'dup', port 'y'.*shape"):
        simulate(d, 0.1)
    pair = FunctionBlock(lambda t, u: u, outputs={"a": (), "b": ()}, name="pair")
    with pytest.raises(BlockError, match=r"block 'pair': fn .* must return a tuple of 2 values"):
        evaluate_block(pair, inputs={"u": 1.0})
    ode = ODEBlock(lambda t, x: x[:1], initial=[1.0, 2.0], name="ode")
    with pytest.raises(BlockError, match=r"block 'ode', port 'state': f .*returned shape "
                       r"\(1,\); the state has shape \(2,\)"):
        evaluate_block(ode)
    text = FunctionBlock(lambda t, u: "one", name="text")
    with pytest.raises(BlockError, match="block 'text', port 'y'.*not real numbers"):
        evaluate_block(text, inputs={"u": 1.0})


# -- ODEBlock -----------------------------------------------------------------------------------

def test_ode_block_feedthrough_follows_the_output_map():
    f = lambda t, x, u: -x + u  # noqa: E731
    assert ODEBlock(f, inputs={"u": ()}).outputs["y"].feedthrough == ()      # y = x
    assert ODEBlock(f, lambda t, x: 2 * x, inputs={"u": ()}).outputs["y"].feedthrough == ()
    through = ODEBlock(f, lambda t, x, u: x + u, inputs={"u": ()})
    assert through.outputs["y"].feedthrough is None and through.g_takes_inputs
    star = ODEBlock(f, lambda t, x, *u: x, inputs={"u": ()})
    assert star.outputs["y"].feedthrough is None
    ev = evaluate_block(through, inputs={"u": 3.0}, state=1.0)
    assert (float(ev["y"]), float(ev.derivative)) == (4.0, 2.0)


def test_ode_block_closes_a_loop_only_without_feedthrough():
    def loop(g):
        d = Diagram("loop")
        d.add(ODEBlock(lambda t, x, u: u, g, initial=1.0, inputs={"u": ()}, name="p"),
              FunctionBlock(lambda t, e: -2.0 * e, inputs={"e": ()}, name="k"))
        d.connect("p.y", "k.e")
        d.connect("k.y", "p.u")
        return d

    res = simulate(loop(lambda t, x: x), 1.0, dt=1e-3)
    assert res["p.y"][-1] == pytest.approx(math.exp(-2.0), abs=1e-12)
    with pytest.raises(AlgebraicLoopError):
        loop(lambda t, x, u: x + u).build()


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(f=lambda t: t), r"called as f\(t, x\)"),
    (dict(f=lambda t, x: x, inputs={"u": ()}), r"called as f\(t, x, u\)"),
    (dict(f=lambda t, x: x, g=lambda t: t), r"called as g\(t, x\)"),
    (dict(f=lambda t, x: x, g=3), "g must be callable"),
    (dict(f=lambda t, x: x, initial=[1.0, math.inf]), "parameter 'initial' has non-finite"),
    (dict(f=lambda t, x: x, initial=[1.0, 2.0], state_shape=3), "does not broadcast"),
    (dict(f=lambda t, x: x, state_shape=0), "state_shape must have positive sizes"),
    (dict(f=lambda t, x: x, initial=[0.0, 0.0], outputs=()), "without g the output is"),
    (dict(f=lambda t, x, k: x, params={"k": 1.0, "c": 2.0}), "parameter 'c' is not an arg"),
    (dict(f=lambda t, x, **kw: x, params={"x": 1.0}), "parameter name 'x' is taken"),
])
def test_ode_block_refuses_at_construction(kwargs, match):
    with pytest.raises(BlockError, match=match):
        ODEBlock(**kwargs, name="ode")


def test_ode_block_against_the_closed_form_and_solve_ivp():
    # x' = -a x + u with u = 1: x = 1/a + (x0 - 1/a) e^{-a t}
    d = Diagram("first_order")
    d.add(Constant(1.0, name="one"),
          ODEBlock(lambda t, x, u, a: -a * x + u, initial=3.0, inputs={"u": ()},
                   params={"a": 2.0}, name="p"))
    d.connect("one.y", "p.u")
    res = simulate(d, 3.0, solver="adaptive", rtol=1e-11, atol=1e-13, log_dt=0.05)
    exact = 0.5 + 2.5 * np.exp(-2.0 * res.t)
    err = np.max(np.abs(res["p.y"] - exact))
    print(f"ODEBlock first order vs closed form: {err:.1e}")
    assert err < 1e-9
    # a matrix state (Riccati-like x' = -x + x^T x u) against scipy's own solve_ivp
    f = lambda t, x, u, xp: -x + 0.1 * (x.T @ x) * u  # noqa: E731
    d = Diagram("matrix_state")
    d.add(Sine(name="u"), ODEBlock(f, initial=np.eye(2) + 0.5, inputs={"u": ()}, name="m"))
    d.connect("u.y", "m.u")
    res = simulate(d, 2.0, solver="adaptive", rtol=1e-11, atol=1e-13, log_dt=0.1)
    ref = solve_ivp(lambda t, z: f(t, z.reshape(2, 2), math.sin(t), np).ravel(), (0, 2.0),
                    (np.eye(2) + 0.5).ravel(), t_eval=res.t, rtol=1e-11, atol=1e-13)
    err = np.max(np.abs(res.states["m"].reshape(-1, 4) - ref.y.T))
    print(f"ODEBlock matrix state vs solve_ivp: {err:.1e}")
    assert err < 1e-8


def vdp_loop(mu=1.5):
    """Van der Pol from callables, with a FunctionBlock nonlinear damping in the loop."""
    d = Diagram("vdp")
    d.add(ODEBlock(lambda t, x, force, mu, xp: xp.stack([x[1], mu * (1 - x[0] ** 2) * x[1]
                                                         - x[0] + force]),
                   g=lambda t, x: (x[0], x[1]), initial=[2.0, 0.0], inputs={"force": ()},
                   outputs={"q": (), "v": ()}, params={"mu": mu}, name="osc"),
          FunctionBlock(lambda t, v, k, xp: -k * xp.tanh(v), inputs={"v": ()},
                        params={"k": 0.2}, name="damp"))
    d.connect("osc.v", "damp.v")
    d.connect("damp.y", "osc.force")
    return d


def test_callables_trace_into_the_compiled_backend_with_symbolic_parameters():
    d = vdp_loop()
    a, _, worst = both_backends(d, 4.0)
    print(f"Van der Pol from callables, numeric vs compiled: {worst:.1e}")
    assert worst < 1e-12
    ref = solve_ivp(lambda t, x: [x[1], 1.5 * (1 - x[0] ** 2) * x[1] - x[0]
                                  - 0.2 * np.tanh(x[1])],
                    (0, 4.0), [2.0, 0.0], t_eval=a.t, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(a["osc.q"] - ref.y[0])) < 1e-9  # RK4 at 1 ms
    # parameters are overridable, and traced as symbols: one trace for both values
    built = d.build()
    for mu in (0.5, 3.0):
        num = simulate(built, 2.0, params={"osc.mu": mu, "damp.k": 0.0})
        com = simulate(built, 2.0, params={"osc.mu": mu, "damp.k": 0.0}, backend="compiled")
        assert com.meta["backend"] == "compiled"
        assert np.max(np.abs(num["osc.q"] - com["osc.q"])) < 1e-12
        fresh = simulate(vdp_loop(mu), 2.0, params={"damp.k": 0.0})
        np.testing.assert_array_equal(num["osc.q"], fresh["osc.q"])


@pytest.mark.parametrize("kind", ["math", "branch"])
def test_numpy_only_callables_fall_back_to_the_numeric_backend(kind):
    def f(t, x):
        if kind == "math":
            return -math.sin(x)  # math on a symbol: NaN when traced, found by the check
        return -x if x > 0 else x  # a branch on a signal: CasADi refuses
    d = Diagram("numpy_only")
    d.add(ODEBlock(f, initial=1.0, name="ode"))
    with pytest.warns(BackendWarning, match="'ode' cannot be traced.*numeric backend instead"):
        res = simulate(d, 1.0, dt=1e-3, backend="compiled")
    assert res.meta["backend"] == "numeric"
    np.testing.assert_array_equal(res["ode.y"], simulate(d, 1.0, dt=1e-3)["ode.y"])
    g = FunctionBlock(lambda t, u: math.exp(-u), name="fb")
    d = Diagram("numpy_only_function")
    d.add(Signal(lambda t: t, shape=(), name="ramp"), g, Logger({"y": ()}, name="log"))
    d.connect("ramp.y", "fb.u")
    d.connect("fb.y", "log.y")
    with pytest.warns(BackendWarning, match="'fb' cannot be traced"):
        simulate(d, 0.1, backend="compiled")


# -- PID ----------------------------------------------------------------------------------------

K_PLANT, TAU = 2.0, 0.5


def pid_loop(pid, r=1.0):
    """``pid`` on the plant K / (tau s + 1) (a LinearSystem), setpoint step at t = 0."""
    d = Diagram("pid_loop")
    plant = LinearSystem(ct.tf([K_PLANT], [TAU, 1.0]), name="plant")
    d.add(Step(0.0, after=r, name="r"), pid, plant)
    d.connect("r.y", f"{pid.name}.r")
    if plant.outputs["y"].shape == (1,):  # SISO ports as vectors of 1: a Selector, a Mux
        d.add(Selector(0, size=1, name="y"), Mux((), name="u"))
        d.connect("plant.y", "y.u")
        d.connect("y.y", f"{pid.name}.y")
        d.connect(f"{pid.name}.u", "u.u0")
        d.connect("u.y", "plant.u")
    else:
        d.connect("plant.y", f"{pid.name}.y")
        d.connect(f"{pid.name}.u", "plant.u")
    return d


def closed_loop(kp, ki, kd, N, b=1.0, c=1.0):
    """The transfer function R -> Y of the weighted PID on the plant (python-control)."""
    s = ct.tf("s")
    G = ct.tf([K_PLANT], [TAU, 1.0])
    D = kd * N * s / (s + N)
    feedforward = kp * b + ki / s + D * c
    feedback = kp + ki / s + D
    return ct.minreal(feedforward * G / (1 + feedback * G), verbose=False)


@pytest.mark.parametrize(("gains", "weights"), [
    ((1.5, 3.0, 0.0, 100.0), (1.0, 1.0)),   # PI
    ((1.5, 3.0, 0.2, 20.0), (1.0, 1.0)),    # PID with its derivative filter
    ((1.5, 3.0, 0.2, 20.0), (0.5, 0.0)),    # setpoint weights b, c
    ((0.0, 3.0, 0.0, 100.0), (1.0, 1.0)),   # pure integral: no feedthrough
])
def test_pid_closed_loop_step_response_matches_python_control(gains, weights):
    kp, ki, kd, N = gains
    b, c = weights
    pid = PID(kp, ki, kd, N=N, b=b, c=c, name="pid")
    assert pid.outputs["u"].feedthrough == (None if kp or kd else ())
    d = pid_loop(pid)
    res = simulate(d, 6.0, solver="adaptive", rtol=1e-10, atol=1e-12, log_dt=0.01)
    ref = ct.step_response(closed_loop(kp, ki, kd, N, b, c), T=res.t).outputs
    err = np.max(np.abs(np.ravel(res["plant.y"]) - ref))
    print(f"PID {gains} b, c = {weights}: adaptive vs control.step_response {err:.1e}")
    assert err < 1e-7
    assert np.ravel(res["plant.y"])[-1] == pytest.approx(1.0, abs=5e-3)  # integral action
    a, compiled, worst = both_backends(d, 2.0)
    ref = ct.step_response(closed_loop(kp, ki, kd, N, b, c), T=a.t).outputs
    print(f"  RK4 numeric vs compiled {worst:.1e}, vs closed form "
          f"{np.max(np.abs(np.ravel(compiled['plant.y']) - ref)):.1e}")
    assert worst < 1e-12
    assert np.max(np.abs(np.ravel(compiled["plant.y"]) - ref)) < 1e-7


def test_pid_gain_overrides_equal_a_rebuilt_block_in_both_backends():
    built = pid_loop(PID(1.0, 1.0, 0.1, N=30.0, output_limits=(-2.0, 2.0), name="pid")).build()
    new = {"pid.kp": 2.5, "pid.ki": 0.5, "pid.kd": 0.3, "pid.upper": 1.2, "pid.kb": 3.0}
    fresh = simulate(pid_loop(PID(2.5, 0.5, 0.3, N=30.0, output_limits=(-2.0, 1.2), kb=3.0,
                                  name="pid")), 2.0)
    for backend in ("numeric", "compiled"):
        res = simulate(built, 2.0, params=new, backend=backend)
        assert res.meta["backend"] == backend
        assert np.max(np.abs(res["plant.y"] - fresh["plant.y"])) < 1e-12
    with pytest.raises(BlockError, match="parameter 'N' must be a positive number"):
        simulate(built, 0.1, params={"pid.N": 0.0})
    with pytest.raises(BlockError, match="'lower' = 3 must stay below upper = 2"):
        simulate(built, 0.1, params={"pid.lower": 3.0})
    no_derivative = pid_loop(PID(1.0, 1.0, name="pid")).build()
    with pytest.raises(BlockError, match="parameter 'kd' was 0 when the block was built"):
        simulate(no_derivative, 0.1, params={"pid.kd": 0.1})


# Saturated plant: K u with |u| <= 0.4.  r = 0.6 is reachable (u = 0.3 at rest) but
# the first proportional kick (1.5 * 0.6 = 0.9) saturates; r = 1 is not (u would be 0.5).
KP, KI, LIMIT = 1.5, 3.0, 0.4


def windup_loop(anti_windup, r, kb=2.0):
    d = Diagram("windup")
    d.add(Step(0.0, after=r, name="r"),
          PID(KP, KI, output_limits=(-LIMIT, LIMIT), anti_windup=anti_windup, kb=kb,
              name="pid"),
          ODEBlock(lambda t, x, u: (-x + K_PLANT * u) / TAU, initial=0.0, inputs={"u": ()},
                   name="plant"))
    d.connect("r.y", "pid.r")
    d.connect("plant.y", "pid.y")
    d.connect("pid.u", "plant.u")
    return d


def textbook(anti_windup, r, kb=2.0):
    """The PI law with saturation written out (Astrom & Hagglund), states (y, I)."""
    def rhs(t, z):
        y, integral = z
        e = r - y
        v = KP * e + integral
        u = min(max(v, -LIMIT), LIMIT)
        di = KI * e
        if anti_windup == "back-calculation":
            di += kb * (u - v)  # e_s = u - v fed back with gain 1/T_t
        elif anti_windup == "clamping" and v != u and v * di > 0:
            di = 0.0  # conditional integration: no integration further into the limit
        return [(-y + K_PLANT * u) / TAU, di]
    return rhs


def rk4(rhs, t, z0):
    """Classical RK4 on the grid ``t``."""
    z = [np.asarray(z0, dtype=float)]
    for ta, tb in pairwise(t):
        h, x = tb - ta, z[-1]
        k1 = np.asarray(rhs(ta, x))
        k2 = np.asarray(rhs(ta + h / 2, x + h / 2 * k1))
        k3 = np.asarray(rhs(ta + h / 2, x + h / 2 * k2))
        k4 = np.asarray(rhs(tb, x + h * k3))
        z.append(x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
    return np.array(z)


@pytest.mark.parametrize("anti_windup", ["back-calculation", "clamping", None])
@pytest.mark.parametrize("r", [0.6, 1.0])
def test_anti_windup_against_the_textbook_law(anti_windup, r):
    T = 8.0
    if anti_windup == "clamping" and r == 1.0:
        # the integral slides along the limit (a discontinuous right-hand side): an
        # error-controlled solver chatters, so RK4 against the same steps written out
        res = simulate(windup_loop(anti_windup, r), T, dt=2e-3)
        ref_y = rk4(textbook(anti_windup, r), res.t, [0.0, 0.0]).T
    else:
        res = simulate(windup_loop(anti_windup, r), T, solver="adaptive", rtol=1e-10,
                       atol=1e-12, log_dt=0.02)
        ref_y = solve_ivp(textbook(anti_windup, r), (0, T), [0.0, 0.0], t_eval=res.t,
                          rtol=1e-11, atol=1e-13, max_step=0.01, method="DOP853").y
    integral = res.states["pid"][:, 0]
    err = max(np.max(np.abs(res["plant.y"] - ref_y[0])), np.max(np.abs(integral - ref_y[1])))
    print(f"anti-windup {anti_windup}, r = {r}: vs textbook law {err:.1e}, "
          f"final integral {integral[-1]:.6f}")
    assert err < 1e-7
    assert np.max(np.abs(res["pid.u"])) <= LIMIT
    e_ss = r - K_PLANT * LIMIT  # the error left when the output stays saturated
    if r == 1.0:
        if anti_windup is None:  # winds up: I' -> ki e_ss
            slope = (integral[-1] - integral[-51]) / (res.t[-1] - res.t[-51])
            assert slope == pytest.approx(KI * e_ss, rel=1e-5)
        elif anti_windup == "back-calculation":  # bounded: 0 = ki e + kb (u - v)
            v_ss = LIMIT + KI * e_ss / 2.0
            assert integral[-1] == pytest.approx(v_ss - KP * e_ss, abs=1e-7)
        else:  # clamping holds I where v stays at the limit: I = limit - kp e_ss, up to the
            ki_dt_bound = KI * e_ss * 2e-3  # chattering of one step across the limit
            assert integral[-1] == pytest.approx(LIMIT - KP * e_ss, abs=ki_dt_bound)
    else:
        assert res["plant.y"][-1] == pytest.approx(r, abs=1e-4)


def test_anti_windup_reduces_the_overshoot():
    peak = {aw: float(np.max(simulate(windup_loop(aw, 0.6), 8.0, dt=1e-3)["plant.y"]))
            for aw in ("back-calculation", "clamping", None)}
    print("peak output by anti-windup:", peak)
    assert peak[None] > 0.6 + 0.05  # the wound-up integral overshoots
    assert peak["back-calculation"] < peak[None] and peak["clamping"] < peak[None]


def test_pid_one_sided_limits_and_clamping_in_both_backends():
    pid = PID(2.0, 4.0, 0.1, N=50.0, output_limits=(None, 0.45), anti_windup="clamping",
              name="pid")
    assert "lower" not in pid.params and float(pid.params["upper"]) == 0.45
    d = pid_loop(pid, r=0.8)  # reachable (u = 0.4 at rest) after a saturated start
    a, _, worst = both_backends(d, 3.0)
    assert worst < 1e-12
    assert np.max(a["pid.u"]) == pytest.approx(0.45) and np.min(a["pid.u"]) < 0.45


@pytest.mark.parametrize(("kwargs", "name"), [
    (dict(kp=math.nan), "kp"), (dict(ki=math.inf), "ki"), (dict(kd="x"), "kd"),
    (dict(N=0.0), "N"), (dict(N=-5.0), "N"), (dict(kb=-1.0), "kb"),
    (dict(b=math.nan), "b"), (dict(c=math.inf), "c"),
    (dict(initial_integral=math.nan), "initial_integral"),
    (dict(output_limits=(1.0, -1.0)), "output_limits"),
    (dict(output_limits=(0.0, math.inf)), "output_limits"),
    (dict(output_limits=1.0), "output_limits"),
    (dict(anti_windup="conditional"), "anti_windup"),
])
def test_pid_refuses_bad_parameters(kwargs, name):
    with pytest.raises(BlockError, match=f"parameter '{name}'"):
        PID(**kwargs)


# -- routing ------------------------------------------------------------------------------------

def test_mux_and_demux_against_numpy():
    rng = np.random.default_rng(1)
    parts = {"u0": rng.normal(), "u1": rng.normal(size=3), "u2": rng.normal(size=(2, 2))}
    m = Mux((), 3, (2, 2))
    assert m.outputs["y"].shape == (8,)
    y = evaluate_block(m, inputs=parts)["y"]
    np.testing.assert_array_equal(y, np.concatenate([np.ravel(v) for v in parts.values()]))
    ev = evaluate_block(Demux((), 3, (2, 2)), inputs={"u": y})
    for k, v in enumerate(parts.values()):
        np.testing.assert_array_equal(ev[f"y{k}"], v)
    named = Mux(2, 2, names=["q", "qd"])
    assert list(named.inputs) == ["q", "qd"]
    for block, match in ((lambda: Mux(), "at least one shape"),
                         (lambda: Mux(2, -1), "parameter 'shapes' entry 1"),
                         (lambda: Demux(2, "x"), "parameter 'sizes' entry 1"),
                         (lambda: Mux(2, names=["a", "b"]), "parameter 'names' has 2")):
        with pytest.raises(BlockError, match=match):
            block()


def test_selector_against_numpy_indexing():
    u = np.array([10.0, 11.0, 12.0, 13.0])
    for idx in ([3, 0, 0], [-1, 1], [2]):
        np.testing.assert_array_equal(
            evaluate_block(Selector(idx, size=4), inputs={"u": u})["y"], u[idx])
    scalar = Selector(-2, size=4)
    assert scalar.outputs["y"].shape == () and float(evaluate_block(
        scalar, inputs={"u": u})["y"]) == 12.0
    for kwargs, match in ((dict(indices=[4], size=4), "out of range"),
                          (dict(indices=[0.5], size=4), "must hold ints"),
                          (dict(indices=[], size=4), "is empty"),
                          (dict(indices=None, size=4), "int or a sequence"),
                          (dict(indices=[True], size=4), "must hold ints"),
                          (dict(indices=[0], size=0), "parameter 'size'")):
        with pytest.raises(BlockError, match=match):
            Selector(**kwargs)


def test_switch_against_numpy_where():
    rng = np.random.default_rng(2)
    u1, u3 = rng.normal(size=3), rng.normal(size=3)
    s = Switch(0.25, shape=3)
    for c in (0.25, 0.2, 1.0):
        np.testing.assert_array_equal(evaluate_block(s, inputs={"u1": u1, "u2": c, "u3": u3})
                                      ["y"], u1 if c >= 0.25 else u3)
    e = Switch(0.0, shape=3, control_shape=3)
    c = np.array([1.0, -1.0, 0.0])
    np.testing.assert_array_equal(evaluate_block(e, inputs={"u1": u1, "u2": c, "u3": u3})["y"],
                                  np.where(c >= 0.0, u1, u3))
    with pytest.raises(BlockError, match="parameter 'threshold' must be finite"):
        Switch(math.nan)
    with pytest.raises(BlockError, match="parameter 'control_shape'"):
        Switch(0.0, shape=3, control_shape=2)
    with pytest.raises(BlockError, match="parameter 'threshold'"):
        evaluate_block(s, inputs={"u1": u1, "u2": 0.0, "u3": u3}, params={"threshold": "x"})


# -- lookup table -------------------------------------------------------------------------------

def linear_extrapolation(u, x, y):
    """numpy's interp with the end segments extended: the reference for "linear"."""
    out = np.interp(u, x, y)
    lo, hi = u < x[0], u > x[-1]
    out[lo] = y[0] + (y[1] - y[0]) / (x[1] - x[0]) * (u[lo] - x[0])
    out[hi] = y[-1] + (y[-1] - y[-2]) / (x[-1] - x[-2]) * (u[hi] - x[-1])
    return out


@st.composite
def tables(draw):
    n = draw(st.integers(2, 12))
    start = draw(st.floats(-50, 50))
    steps = draw(st.lists(st.floats(1e-3, 10.0), min_size=n - 1, max_size=n - 1))
    x = start + np.concatenate([[0.0], np.cumsum(steps)])
    y = np.array(draw(st.lists(st.floats(-1e3, 1e3), min_size=n, max_size=n)))
    u = np.array(draw(st.lists(st.floats(x[0] - 20, x[-1] + 20), min_size=1, max_size=20)))
    if draw(st.booleans()):
        u = np.concatenate([u, x])  # the breakpoints themselves
    return x, y, u


@settings(derandomize=True, max_examples=200, deadline=None, database=None)
@given(table=tables(), extrapolation=st.sampled_from(["clip", "linear"]))
def test_lookup_table_matches_numpy_interp(table, extrapolation):
    x, y, u = table
    ref = np.interp(u, x, y) if extrapolation == "clip" else linear_extrapolation(u, x, y)
    block = LookupTable1D(x, y, extrapolation, shape=u.shape)
    got = evaluate_block(block, inputs={"u": u})["y"]
    # a few roundings of the largest value involved (measured: up to 2.2 eps max|y|)
    tol = 8 * EPS * (np.max(np.abs(y)) + np.max(np.abs(ref)) + 1.0)
    assert np.max(np.abs(got - ref)) <= tol
    # the same formula traced into CasADi and evaluated
    sym = ca.SX.sym("u", u.size)
    fn = ca.Function("table", [sym], [interpolate(sym, x, y, extrapolation, casadi_xp)])
    traced = np.asarray(fn(u)).ravel()
    assert np.max(np.abs(traced - got)) <= tol


def test_lookup_table_in_both_backends_and_its_parameters():
    x, y = np.array([-1.0, 0.0, 0.5, 2.0]), np.array([1.0, -1.0, 0.0, 3.0])
    d = Diagram("table")
    d.add(Sine(amplitude=[2.5, 1.0], frequency=[1.0, 3.0], name="s"),
          LookupTable1D(x, y, shape=2, name="clip"),
          LookupTable1D(x, y, "linear", shape=2, name="lin"),
          Logger({"a": 2, "b": 2}, name="log"))
    d.connect("s.y", "clip.u")
    d.connect("s.y", "lin.u")
    d.connect("clip.y", "log.a")
    d.connect("lin.y", "log.b")
    a, _, worst = both_backends(d, 3.0)
    assert worst < 1e-12
    u = a["s.y"]
    assert np.max(np.abs(a["clip.y"] - np.interp(u, x, y))) < 1e-14
    assert np.max(np.abs(a["lin.y"] - linear_extrapolation(u.ravel(), x, y).reshape(u.shape))
                  ) < 1e-13
    # y values are parameters (traced as symbols)
    b = simulate(d, 1.0, params={"clip.y_points": -y}, backend="compiled")
    assert b.meta["backend"] == "compiled"
    np.testing.assert_allclose(b["clip.y"], -np.interp(b["s.y"], x, y), rtol=0, atol=1e-14)
    with pytest.raises(BlockError, match="parameter 'x_points' must be strictly increasing"):
        simulate(d, 0.1, params={"clip.x_points": x[::-1]})


@pytest.mark.parametrize(("args", "match"), [
    (([0.0, 1.0], [0.0, 1.0], "nearest"), "parameter 'extrapolation'"),
    (([0.0], [0.0]), "parameter 'x_points' must be a vector of at least 2"),
    (([[0.0, 1.0]], [[0.0, 1.0]]), "parameter 'x_points' must be a vector"),
    (([0.0, 1.0, 1.0], [0.0, 1.0, 2.0]), r"strictly increasing; x_points\[1\] = 1"),
    (([0.0, math.nan], [0.0, 1.0]), "parameter 'x_points' has non-finite"),
    (([0.0, 1.0], [0.0, math.inf]), "parameter 'y_points' has non-finite"),
    (([0.0, 1.0], [0.0, 1.0, 2.0]), "parameter 'y_points' has shape"),
    (([-1e308, 1e308], [0.0, 1.0]), "overflow"),
    (("ab", [0.0, 1.0]), "parameter 'x_points' must be"),
])
def test_lookup_table_refuses_bad_tables(args, match):
    with pytest.raises(BlockError, match=match):
        LookupTable1D(*args)


# -- every new block in one loop, and special floats through every constructor ---------------

def test_every_new_block_in_one_loop_gives_the_same_result_in_both_backends():
    d = Diagram("new_library")
    d.add(Sine([1.0, 0.5], frequency=[1.3, 2.0], name="src"),
          Step(0.3, after=0.8, name="r"),
          Mux((), 2, name="mux"),
          Selector([2, 0], size=3, name="sel"),
          Demux((), (), name="split"),
          Switch(0.0, name="sw"),
          LookupTable1D([-2.0, -0.5, 0.5, 2.0], [-1.0, -0.2, 0.3, 1.5], "linear", name="tab"),
          PID(2.0, 1.0, 0.05, N=40.0, output_limits=(-1.5, 1.5), name="pid"),
          ODEBlock(lambda t, x, u, xp: xp.stack([x[1], -x[0] - 0.4 * x[1] + u]),
                   g=lambda t, x: x[0], initial=[0.2, 0.0], inputs={"u": ()}, outputs=(),
                   name="plant"),
          FunctionBlock(lambda t, a, b, xp: xp.sin(a) * b, inputs={"a": (), "b": ()},
                        name="fb"),
          Logger({"u": (), "y": ()}, name="scope"))
    d.connect("plant.y", "mux.u0")
    d.connect("src.y", "mux.u1")
    d.connect("mux.y", "sel.u")
    d.connect("sel.y", "split.u")
    d.connect("split.y0", "sw.u1")
    d.connect("split.y1", "sw.u2")
    d.connect("r.y", "sw.u3")
    d.connect("sw.y", "tab.u")
    d.connect("tab.y", "pid.r")
    d.connect("plant.y", "pid.y")
    d.connect("pid.u", "fb.a")
    d.connect("split.y1", "fb.b")
    d.connect("pid.u", "plant.u")
    d.connect("pid.u", "scope.u")
    d.connect("fb.y", "scope.y")
    _, b, worst = both_backends(d, 3.0)
    print(f"new blocks, numeric vs compiled: {worst:.1e}")
    assert worst < 1e-12
    assert np.ptp(b["sw.y"]) > 0.5 and np.max(np.abs(b["pid.u"])) == pytest.approx(1.5)


SPECIAL = [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e308, -1e308, 5e-324, 1e-300, -1.0]

CONSTRUCTORS = [
    ("kp", lambda v: PID(v)), ("ki", lambda v: PID(ki=v)), ("kd", lambda v: PID(kd=v)),
    ("N", lambda v: PID(kd=1.0, N=v)), ("kb", lambda v: PID(output_limits=(0, 1), kb=v)),
    ("b", lambda v: PID(b=v)), ("c", lambda v: PID(c=v)),
    ("output_limits", lambda v: PID(output_limits=(v, 1e308))),
    ("output_limits", lambda v: PID(output_limits=(None, v))),
    ("initial_integral", lambda v: PID(initial_integral=v)),
    ("threshold", lambda v: Switch(v)),
    ("x_points", lambda v: LookupTable1D([0.0, v], [0.0, 1.0])),
    ("y_points", lambda v: LookupTable1D([0.0, 1.0], [v, 1.0])),
    ("k", lambda v: FunctionBlock(lambda t, u, k: k * u, params={"k": v})),
    ("initial", lambda v: ODEBlock(lambda t, x: -x, initial=v)),
]


@pytest.mark.parametrize(("name", "build"), CONSTRUCTORS,
                         ids=[f"{i}-{n}" for i, (n, _) in enumerate(CONSTRUCTORS)])
def test_special_floats_build_finite_blocks_or_name_the_parameter(name, build):
    for v in SPECIAL:
        try:
            block = build(v)
        except AdmittanceError as exc:
            assert isinstance(exc, BlockError) and name in str(exc), f"{name} = {v}: {exc}"
            continue
        for key, value in block.params.items():
            assert np.all(np.isfinite(value)), f"{name} = {v}: stored {key} = {value}"
        if block.state_shape is not None:
            assert np.all(np.isfinite(block.initial_state))


def test_callable_blocks_warn_nothing_in_either_backend():
    """Tracing a callable block raises no warning of its own (casadi's numpy notice is
    the compiled backend's to silence)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        both_backends(vdp_loop(), 0.1)
