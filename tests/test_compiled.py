"""The compiled (CasADi) backend gives the numeric backend's results."""

import math
import warnings

import casadi as ca
import numpy as np
import pytest
from conftest import needs_cc
from hypothesis import given, settings
from hypothesis import strategies as st

from admittance.blocks import (
    Constant,
    Function,
    Gain,
    Integrator,
    LinearSystem,
    Logger,
    Product,
    SampledFunction,
    Saturation,
    Signal,
    Sine,
    Step,
    Sum,
    ZeroOrderHold,
)
from admittance.blocks.namespaces import casadi_xp, to_casadi
from admittance.diagrams import Diagram, simulate
from admittance.diagrams.compiled import BackendWarning, CompiledDiagram, UntraceableBlockError


def library_diagram():
    """Every basic block of the library in one loop."""
    d = Diagram("library")
    src = d.add(Sine([1.0, 0.5], frequency=[1.3, 2.0], name="sine"))
    step = d.add(Step(0.0, after=[0.2, -0.1], name="step"))
    sig = d.add(Signal(lambda t: np.array([np.exp(-t), 0.1 * t]), name="sig"))
    add = d.add(Sum("++-", shape=2, name="add"))
    sat = d.add(Saturation(-0.8, 0.8, shape=2, name="sat"))
    prod = d.add(Product("*/", shape=2, name="prod"))
    two = d.add(Constant([2.0, 4.0], name="two"))
    plant = d.add(LinearSystem([[0.0, 1.0], [-4.0, -0.4]], [[0.0, 0.0], [1.0, 0.5]],
                               np.eye(2), np.zeros((2, 2)), name="plant"))
    k = d.add(Gain([[-1.0, 0.2], [0.0, -0.5]], name="k"))
    integ = d.add(Integrator((2, 2), initial=np.eye(2), name="integ"))
    outer = d.add(Signal(lambda t: np.array([[t, 1.0], [0.0, -t]]), name="outer"))
    hold = d.add(ZeroOrderHold(0.05, shape=2, name="hold"))
    sampled = d.add(SampledFunction(lambda t, e: 2.0 * e, {"e": 2}, 2, period=0.1,
                                    name="sampled"))
    d.add(Logger({"u": 2}, name="scope"))
    d.connect(src.outputs.y, add.inputs.u0)
    d.connect(step.outputs.y, add.inputs.u1)
    d.connect(k.outputs.y, add.inputs.u2)
    d.connect(add.outputs.y, sat.inputs.u)
    d.connect(sat.outputs.y, prod.inputs.u0)
    d.connect(two.outputs.y, prod.inputs.u1)
    d.connect(prod.outputs.y, plant.inputs.u)
    d.connect(plant.outputs.y, k.inputs.u)
    d.connect(outer.outputs.y, integ.inputs.u)
    d.connect(sig.outputs.y, hold.inputs.u)
    d.connect(plant.outputs.y, sampled.inputs.e)
    d.connect(sampled.outputs.y, "scope.u")
    return d


def test_every_library_block_gives_the_same_result_in_both_backends():
    d = library_diagram()
    a = simulate(d, 2.0, dt=1e-3)
    b = simulate(d, 2.0, dt=1e-3, backend="compiled")
    assert b.meta["backend"] == "compiled"
    np.testing.assert_array_equal(a.t, b.t)
    worst = 0.0
    for name in a:
        assert a[name].shape == b[name].shape, name
        worst = max(worst, float(np.max(np.abs(a[name] - b[name]))))
    for name in a.states:
        np.testing.assert_allclose(a.states[name], b.states[name], rtol=0, atol=1e-12)
    print(f"numeric vs compiled, every signal: max difference {worst:.1e}")
    assert worst < 1e-12
    assert np.max(np.abs(a["sat.y"])) == pytest.approx(0.8)  # the saturation acted
    np.testing.assert_array_equal(a.events["hold"], b.events["hold"])


def test_robot_environment_and_controller_trace():
    from admittance.analysis.examples import arm_in_contact

    d = arm_in_contact()
    a = simulate(d, 1.0, dt=1e-3)
    b = simulate(d, 1.0, dt=1e-3, backend="compiled")
    assert b.meta["backend"] == "compiled"
    err = np.max(np.abs(a["robot.q"] - b["robot.q"]))
    print(f"arm in contact, numeric vs compiled: {err:.1e} rad")
    assert err < 1e-11


def test_untraceable_block_warns_and_falls_back():
    d = Diagram("python_math")
    d.add(Signal(lambda t: math.exp(-t), shape=(), name="sig"), Integrator(name="i"))
    d.connect("sig.y", "i.u")
    compiled = CompiledDiagram(d.build())  # math.exp on a symbol silently gives NaN ...
    with pytest.raises(UntraceableBlockError, match="block 'sig' cannot be traced"):
        compiled.verify(0.0, np.zeros(1))  # ... which the check against numpy finds
    with pytest.warns(BackendWarning, match="'sig'.*numeric backend instead"):
        res = simulate(d, 1.0, dt=1e-3, backend="compiled")
    assert res.meta["backend"] == "numeric"
    assert res["i.y"][-1] == pytest.approx(1 - math.exp(-1.0), abs=1e-12)


def test_nan_under_the_compiled_backend_is_diagnosed_numerically():
    from admittance.blocks import SimulationError

    d = Diagram("blowup")
    one, den = d.add(Constant(1.0, name="one"), Signal(lambda t: 1.0 - t, shape=(), name="den"))
    div, acc = d.add(Product("*/", name="div"), Integrator(name="acc"))
    d.connect(one.outputs.y, div.inputs.u0)
    d.connect(den.outputs.y, div.inputs.u1)
    d.connect(div.outputs.y, acc.inputs.u)
    with warnings.catch_warnings(), np.errstate(divide="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(SimulationError) as info:
            simulate(d, 2.0, dt=0.125, backend="compiled")
    assert info.value.block == "div" and info.value.time == pytest.approx(1.0)


def test_compiled_backend_requires_rk4_and_reuses_its_functions():
    d = Diagram("decay")
    d.add(Integrator(initial=1.0, name="x"), Gain(-1.0, name="k"))
    d.connect("x.y", "k.u")
    d.connect("k.y", "x.u")
    with pytest.raises(ValueError, match="rk4"):
        simulate(d, 1.0, solver="adaptive", backend="compiled")
    built = d.build()
    simulate(built, 1.0, backend="compiled")
    traced = built.__dict__["_compiled"][False, "SX", ()]
    second = simulate(built, 1.0, backend="compiled")
    # cached on the built diagram: the same traced functions, nothing traced again
    assert built.__dict__["_compiled"] == {(False, "SX", ()): traced}
    assert second.meta["compile_time"] < 0.05  # a trace costs more; this is the lookup + check
    assert second["x.y"][-1] == pytest.approx(math.exp(-1.0), abs=1e-12)


def test_casadi_namespace_shapes_follow_numpy():
    x = ca.SX.sym("x", 6)
    m = casadi_xp.reshape(x, (2, 3))
    f = ca.Function("f", [x], [m])
    np.testing.assert_array_equal(np.asarray(f(np.arange(6.0))),
                                  np.arange(6.0).reshape(2, 3))
    obj = np.array([[x[0], x[1]], [x[2], x[3]]], dtype=object)
    g = ca.Function("g", [x], [to_casadi(obj)])
    np.testing.assert_array_equal(np.asarray(g(np.arange(6.0))), [[0, 1], [2, 3]])
    w = casadi_xp.where(x[0] > 0, 1.0, -1.0)
    assert float(ca.Function("w", [x], [w])(np.ones(6))) == 1.0


def test_cvodes_on_the_compiled_diagram_meets_its_tolerance_with_updates():
    from test_closed_form import mass_spring_damper
    from test_discrete import ResettingIntegrator

    omega, zeta = 2.0, 0.05
    res = simulate(mass_spring_damper(omega, zeta), 10.0, solver="cvodes", backend="compiled",
                   rtol=1e-10, atol=1e-12, log_dt=0.01)
    wd = omega * np.sqrt(1 - zeta**2)
    exact = np.exp(-zeta * omega * res.t) * (np.cos(wd * res.t)
                                             + zeta * omega / wd * np.sin(wd * res.t))
    err = np.max(np.abs(res["x.y"] - exact))
    print(f"CVODES rtol 1e-10 vs analytic: {err:.1e}")
    assert err < 1e-7 and len(res.t) == 1001

    d = Diagram("events")
    one, acc = d.add(Constant(1.0, name="one"), ResettingIntegrator([0.123, 0.5, 0.777]))
    d.connect(one.outputs.y, acc.inputs.u)
    res = simulate(d, 1.0, solver="cvodes", backend="compiled", rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(res.at("acc.last", 0.9), 0.777 - 0.5, atol=1e-9)
    np.testing.assert_allclose(res["acc.integral"][-1], 1.0 - 0.777, atol=1e-9)
    with pytest.raises(ValueError, match="backend='compiled'"):
        simulate(d, 1.0, solver="cvodes")


def test_batch_of_copies_equals_separate_runs():
    from admittance.analysis.examples import arm_in_contact
    from admittance.diagrams import simulate_batch

    d = arm_in_contact()
    stiff = [0.5, 1.0, 4.0]
    q0s = [[2.6, -2.6], [1.0, 0.5], [0.3, 0.0]]
    params = [{"environment.stiffness": k} for k in stiff]
    starts = [{"robot": np.r_[q, 0.0, 0.0]} for q in q0s]
    runs = simulate_batch(d, 0.5, params=params, initial_states=starts, dt=1e-3)
    assert len(runs) == 3 and runs[0].meta["backend"] == "compiled-batch"
    for run, p, x0 in zip(runs, params, starts):
        ref = simulate(d, 0.5, dt=1e-3, params=p, initial_state=x0)
        np.testing.assert_array_equal(run.t, ref.t)
        for name in ("robot.q", "environment.tau_ext", "scope.tau"):
            np.testing.assert_allclose(run[name], ref[name], rtol=0, atol=1e-11)
    # the copies really differ
    assert abs(runs[0]["robot.q"][-1, 0] - runs[2]["robot.q"][-1, 0]) > 1e-3
    # a copy that leaves the parameter out runs with the block's own value (it was
    # refused before: "every copy must override the same parameters")
    mixed = simulate_batch(d, 0.5, params=[{"environment.stiffness": 4.0}, {}], dt=1e-3)
    for run, p in zip(mixed, ({"environment.stiffness": 4.0}, {})):
        ref = simulate(d, 0.5, dt=1e-3, params=p)
        np.testing.assert_allclose(run["robot.q"], ref["robot.q"], rtol=0, atol=1e-11)
    assert abs(mixed[0]["robot.q"][-1, 0] - mixed[1]["robot.q"][-1, 0]) > 1e-6
    with pytest.raises(Exception, match="stiffness"):
        simulate_batch(d, 0.5, params=[{"environment.stiffness": -1.0}])


def test_the_fig2_diagram_traces_and_agrees_with_numpy():
    from admittance.diagrams.fig2 import fig2_diagram

    built = fig2_diagram(None, 1.0).build()
    with warnings.catch_warnings():
        warnings.simplefilter("error", BackendWarning)  # no fallback allowed
        b = simulate(built, 0.6, dt=1e-3, backend="compiled")
    a = simulate(built, 0.6, dt=1e-3)
    assert b.meta["backend"] == "compiled"
    np.testing.assert_array_equal(a.events["learner"], b.events["learner"])
    worst = max(float(np.max(np.abs(a[k] - b[k]))) for k in a)
    print(f"Fig. 2, 0.6 s, numeric vs compiled: {worst:.1e}")
    assert worst < 1e-9
    # the learner's data sums never reach the continuous part: only the
    # policy gain (8 numbers) and the learned flag are passed to each segment
    compiled = built.__dict__["_compiled"][False, "SX", ()]
    total = sum(v.size for v in compiled.engine.xd)
    assert total > 2000 and len(compiled.xd_used) == 9
    # the numeric blocks agree that the other entries do not matter: with every
    # unused entry changed, the numeric outputs and derivative still equal the
    # traced ones, which do not see them (verify raises if any value differs)
    eng = compiled.engine
    saved = [v.copy() for v in eng.xd]
    try:
        flat = np.concatenate([np.ravel(v) for v in eng.xd])
        unused = np.setdiff1d(np.arange(total), compiled.xd_used)
        flat[unused] += np.random.default_rng(0).normal(size=unused.size)
        assert len(saved) == 1  # one hybrid block (the learner) in Fig. 2
        eng.xd = [flat.reshape(saved[0].shape)]
        x = np.zeros(eng.nx)  # the logged state at t = 0.3 s
        for name, sl in eng.state_slices.items():
            x[sl] = np.ravel(b.states[name][int(np.argmin(np.abs(b.t - 0.3)))])
        compiled.verify(0.3, x)
    finally:
        eng.xd = saved


def test_the_matrix_graph_gives_the_numeric_result():
    from admittance.analysis.tracking import tracking_diagram
    from admittance.blocks import RBFLayer

    layer = RBFLayer.grid([0.3, -2.6], [2.6, 0.3], 4, width_factor=1.5)
    built = tracking_diagram("adaptive", "paper", q_layer=layer).build()
    num = simulate(built, 0.3, dt=1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", BackendWarning)
        mx = simulate(built, 0.3, dt=1e-3, backend="compiled", graph="MX")
    assert mx.meta["backend"] == "compiled" and mx.meta["graph"] == "MX"
    worst = max(float(np.max(np.abs(mx[k] - num[k]))) for k in num)
    print(f"MX graph vs numeric, RBF tracking 0.3 s: {worst:.1e}")
    assert worst < 1e-9
    with pytest.raises(ValueError, match="graph must be 'SX', 'MX' or 'auto'"):
        simulate(built, 0.1, backend="compiled", graph="mx")


def test_auto_graph_is_sx_for_small_diagrams_and_mx_for_large_networks():
    """graph='auto' (the default): SX up to AUTO_MX_STATES continuous states, MX above;
    a large network on the MX graph calls its matrix functions and gives the numeric
    result."""
    from admittance.analysis.tracking import tracking_diagram
    from admittance.blocks import RBFLayer
    from admittance.diagrams.backend import AUTO_MX_STATES

    small = tracking_diagram("adaptive", "paper",
                             q_layer=RBFLayer.grid([0.3, -2.6], [2.6, 0.3], 4)).build()
    big = tracking_diagram("adaptive", "paper",
                           q_layer=RBFLayer.grid([0.3, -2.6], [2.6, 0.3], 16,
                                                 width_factor=1.5)).build()
    controller = big.leaf("controller").block
    assert int(np.prod(controller.state_shape)) > AUTO_MX_STATES
    assert sum(controller._sizes) > controller.INLINE_WEIGHTS  # called as kernels
    for built, graph in ((small, "SX"), (big, "MX")):
        num = simulate(built, 0.2, dt=1e-3)
        with warnings.catch_warnings():
            warnings.simplefilter("error", BackendWarning)
            comp = simulate(built, 0.2, dt=1e-3, backend="compiled")
        assert comp.meta["graph"] == graph
        worst = max(float(np.max(np.abs(comp[k] - num[k]))) for k in num)
        assert worst < 1e-9, (graph, worst)
    kinds = {key[1] for key in controller._compiled if key[0] == "kernels"}
    assert kinds == {"MX"}  # the MX graph called the matrix functions


def test_cvodes_needs_continuous_state():
    from admittance.blocks import Constant, Gain

    d = Diagram("no_states")
    c, g = d.add(Constant(1.0, name="c"), Gain(2.0, name="g"))
    d.connect(c.outputs.y, g.inputs.u)
    with pytest.raises(ValueError, match="no continuous state.*solver='rk4'"):
        simulate(d, 1.0, solver="cvodes", backend="compiled")


def test_numeric_overrides_are_traced_once_as_symbols():
    """Fig. 2 (discrete learner) in two environments: one trace, the numeric answers."""
    from admittance.diagrams.fig2 import fig2_diagram

    built = fig2_diagram(None, 1.0).build()
    for damping in (0.01, 0.05):
        params = {"environment.damping": np.eye(2) * damping}
        with warnings.catch_warnings():
            warnings.simplefilter("error", BackendWarning)
            comp = simulate(built, 0.3, dt=1e-3, params=params, backend="compiled")
        num = simulate(built, 0.3, dt=1e-3, params=params)
        worst = max(float(np.max(np.abs(comp[k] - num[k]))) for k in num)
        assert worst < 1e-9, (damping, worst)
    cache = built.__dict__["_compiled"]
    assert list(cache) == [(False, "SX", ("environment.damping",))]
    assert cache[False, "SX", ("environment.damping",)].symbolic == ("environment.damping",)
    # the two runs differ: the parameter really is an input, not the first value baked in
    assert not np.allclose(comp["environment.tau_ext"], simulate(
        built, 0.3, dt=1e-3, params={"environment.damping": np.eye(2) * 0.01},
        backend="compiled")["environment.tau_ext"])


class _FloatGain(Function):
    """Reads its numeric parameter with float(): fine as a constant, NaN as a symbol."""

    def __init__(self):
        super().__init__("float_gain")
        self.add_input("u", ())
        self.add_output("y", ())
        self.add_parameter("k", np.array(2.0))

    def output(self, t, u, p, xp):
        return float(p.k) * u[0]


def test_a_parameter_read_as_a_number_is_baked_in_instead():
    d = Diagram("float_gain")
    g, i = d.add(_FloatGain(), Integrator(initial=1.0, name="i"))
    d.connect(i.outputs.y, g.inputs.u)
    d.connect(g.outputs.y, i.inputs.u)
    with warnings.catch_warnings():
        warnings.simplefilter("error", BackendWarning)  # no numeric fallback needed
        res = simulate(d, 1.0, params={"float_gain.k": -1.5}, backend="compiled")
    assert res.meta["backend"] == "compiled"
    assert abs(float(res["i.y"][-1]) - np.exp(-1.5)) < 1e-11


def test_cvodes_follows_each_value_of_a_symbolic_parameter():
    """The integrators are cached per grid; the parameters must be their inputs."""
    from admittance.analysis.examples import arm_in_contact

    built = arm_in_contact().build()
    for k in (1.0, 5.0):
        p = {"environment.stiffness": k}
        cv = simulate(built, 1.0, solver="cvodes", backend="compiled", params=p, rtol=1e-9,
                      atol=1e-11, log_dt=0.01)
        rk = simulate(built, 1.0, params=p, log_every=10)
        err = float(np.max(np.abs(cv["robot.q"][-1] - rk["robot.q"][-1])))
        print(f"stiffness {k:g}: CVODES vs RK4 1 ms {err:.1e} rad")
        assert err < 1e-7  # RK4's own error at 1 ms is ~1e-9 here


# -- logged rows only (CompiledDiagram.run_logged) ---------------------------------------

_LIBRARY = None


def _library_built():
    global _LIBRARY
    if _LIBRARY is None:
        _LIBRARY = library_diagram().build()
    return _LIBRARY


@settings(max_examples=12, deadline=None)
@given(log_every=st.integers(1, 70), dt=st.sampled_from([1e-3, 7e-4, 2.3e-3]),
       graph=st.sampled_from(["SX", "MX"]))
def test_logged_rows_equal_the_numeric_log_for_any_log_every(log_every, dt, graph):
    """Source jumps (the step at 0.2 s), updates every 0.05 and 0.1 s, any stride: the
    compiled log keeps the numeric log's rows, times and values."""
    built = _library_built()
    a = simulate(built, 0.7, dt=dt, log_every=log_every)
    b = simulate(built, 0.7, dt=dt, log_every=log_every, backend="compiled", graph=graph)
    assert b.meta["backend"] == "compiled"
    np.testing.assert_array_equal(a.t, b.t)
    for name in a:
        np.testing.assert_allclose(b[name], a[name], rtol=0, atol=1e-12, err_msg=name)
    for name in a.states:
        np.testing.assert_allclose(b.states[name], a.states[name], rtol=0, atol=1e-12)


def test_run_logged_returns_the_kept_rows_of_the_full_segment():
    """run_logged against run_segment on one interval: the same rows, bit for bit, and
    the same final state; the first row is kept whatever the phase."""
    compiled = CompiledDiagram(_library_built())
    x0 = compiled.engine.initial_state()
    h, n = 1e-3, 37
    times = 0.01 + h * np.arange(n)
    _, states, ys, x_end = compiled.run_segment(x0, 0.01, h, n)
    for first_step, every in [(0, 5), (3, 5), (12, 1), (1, 100), (0, 37)]:
        kept, s, y, x, ok = compiled.run_logged(x0, times, h, first_step, every)
        want = [0, *[i for i in range(1, n) if (first_step + i) % every == 0]]
        assert ok and kept.tolist() == want
        np.testing.assert_array_equal(s, states[want])
        np.testing.assert_array_equal(y, ys[want])
        np.testing.assert_allclose(x, x_end, rtol=0, atol=1e-15)


def test_a_nan_between_logged_rows_is_caught_and_located():
    """A non-finite state reached between two logged rows ends the run with the step
    located by the numeric re-run, as with every row logged."""
    from admittance.blocks import FunctionBlock, SimulationError

    d = Diagram("blowup")  # dx/dt = log(0.5 - t): NaN after t = 0.5
    clock, one, f = d.add(Integrator(name="clock"), Constant(1.0, name="one"),
                          FunctionBlock(lambda t, u, xp: xp.log(0.5 - u), name="f"))
    x = d.add(Integrator(name="x"))
    d.connect(one.outputs.y, clock.inputs.u)
    d.connect(clock.outputs.y, f.inputs.u)
    d.connect(f.outputs.y, x.inputs.u)
    with np.errstate(invalid="ignore", divide="ignore"), \
            pytest.raises(SimulationError) as info:
        simulate(d, 1.0, backend="compiled", log_every=25)
    assert info.value.block == "f" and 0.499 <= info.value.time <= 0.501


# -- the matrix graph's quiet runs in plain C (diagrams/native_rk4.py) -------------------
def _quiet_pair(built, symbolic=()):
    """The JIT library's quiet runs (plain C) and the same runs as CasADi graphs (VM)."""
    jit = CompiledDiagram(built, jit=True, graph="MX", symbolic=symbolic)
    vm = CompiledDiagram(built, jit=False, graph="MX", symbolic=symbolic)
    return jit, vm


@pytest.fixture(scope="module")
def library_pair():
    """:func:`_quiet_pair` of every library block, the gain ``k.k`` symbolic."""
    return _quiet_pair(_library_built(), symbolic=("k.k",))


@needs_cc
@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), h=st.sampled_from([1e-3, 3.7e-4, 2.5e-2]),
       k=st.sampled_from([1, 4, 16, 64]))
def test_native_quiet_runs_equal_the_matrix_graphs_bit_for_bit(library_pair, seed, h, k):
    """Every library block, discrete states and a symbolic parameter: the C loops give
    the CasADi graph's states exactly (the same operations in the same order)."""
    jit, vm = library_pair
    rng = np.random.default_rng(seed)
    x0 = jit.engine.initial_state() + rng.normal(0.0, 0.3, jit.engine.nx)
    times = 0.01 + h * np.arange(k)
    xd = vm.discrete_values() + rng.normal(0.0, 0.1, vm.discrete_values().shape)
    p = vm.p_value + rng.normal(0.0, 0.1, vm.p_value.shape)
    a = np.array(jit.quiet_segment(k)(x0, times, h, xd, p)[0])
    b = np.array(vm.quiet_segment(k)(x0, times, h, xd, p)[0])
    assert np.isfinite(b).all()
    np.testing.assert_array_equal(a, b)


@needs_cc
def test_native_quiet_runs_with_network_kernels(monkeypatch):
    """The RBF networks called as matrix kernels (taken into the graph): JIT runs and the
    logged simulation equal the virtual machine's and the numeric backend's."""
    from admittance.analysis.tracking import tracking_diagram
    from admittance.blocks.rbf_controller import RBFController

    monkeypatch.setattr(RBFController, "INLINE_WEIGHTS", 0)
    built = tracking_diagram().build()
    jit, vm = _quiet_pair(built)
    x0 = jit.engine.initial_state()
    times = 1e-3 * np.arange(16)
    args = (x0, times, 1e-3, vm.discrete_values(), vm.p_value)
    np.testing.assert_array_equal(np.array(jit.quiet_segment(16)(*args)[0]),
                                  np.array(vm.quiet_segment(16)(*args)[0]))
    a = simulate(built, 0.2, dt=1e-3, log_every=7)
    b = simulate(built, 0.2, dt=1e-3, log_every=7, backend="compiled", graph="MX", jit=True)
    for name in a.states:
        np.testing.assert_allclose(b.states[name], a.states[name], rtol=0, atol=1e-12)


def test_the_run_log_keeps_compiled_states_in_one_reserved_array():
    """Chunks written into the reserved rows, a chunk made elsewhere (copied in), then one
    that does not fit: the stacked states are the rows in order either way, and a view
    of the reserved array while everything fits."""
    from admittance.diagrams.engine import Engine
    from admittance.diagrams.runners import RunLog

    built = _library_built()
    eng = Engine(built)
    ny = int(sum(np.prod(s) for s in built.slot_shapes[: eng.n_out]))
    log = RunLog(eng)
    log.reserve(5)
    a = log.state_rows(2)
    a[:] = 1.0
    log.add_chunk(np.array([0.0, 0.1]), a, np.zeros((2, ny)))
    log.add_chunk(np.array([0.2]), np.full((1, eng.nx), 2.0), np.zeros((1, ny)))
    c = log.state_rows(2)
    c[:] = 3.0
    log.add_chunk(np.array([0.3, 0.4]), c, np.zeros((2, ny)))
    t, X, _, _ = log._columns()
    assert np.shares_memory(X, a) and X.shape == (5, eng.nx)
    np.testing.assert_array_equal(X[:, 0], [1, 1, 2, 3, 3])
    np.testing.assert_array_equal(t, [0.0, 0.1, 0.2, 0.3, 0.4])
    d = log.state_rows(3)  # no room left: an array of its own, stacked at the end
    d[:] = 4.0
    log.add_chunk(np.array([0.5, 0.6, 0.7]), d, np.zeros((3, ny)))
    t, X, _, _ = log._columns()
    assert not np.shares_memory(X, a)
    np.testing.assert_array_equal(X[:, 0], [1, 1, 2, 3, 3, 4, 4, 4])


@needs_cc
@pytest.mark.parametrize(("first_step", "every", "n"), [(0, 5, 37), (3, 7, 37), (1, 100, 37),
                                                        (0, 300, 700), (5, 1000, 700)])
def test_native_logged_rows_equal_the_full_segment_bit_for_bit(first_step, every, n):
    """The C library's logged row (outputs, then up to ROW_STEPS steps) and quiet runs
    against the CasADi graph's full segment: the same kept rows, outputs and final state,
    bit for bit, also for rows further apart than one call of the row takes."""
    compiled = CompiledDiagram(_library_built(), jit=True, graph="MX")
    assert compiled._row_function is not None and n > 256 * (every > 256)
    x0 = compiled.engine.initial_state()
    h = 1e-3
    times = 0.01 + h * np.arange(n)
    _, states, ys, x_end = compiled.run_segment(x0, 0.01, h, n)
    kept, s, y, x, ok = compiled.run_logged(x0, times, h, first_step, every)
    want = [0, *[i for i in range(1, n) if (first_step + i) % every == 0]]
    assert ok and kept.tolist() == want
    np.testing.assert_array_equal(s, states[want])
    np.testing.assert_array_equal(y, ys[want])
    np.testing.assert_array_equal(x, x_end)
