"""simulate_batch gives, copy for copy, what a loop of simulate calls gives."""


import numpy as np
import pytest
from conftest import needs_cc

from admittance.blocks import Constant, Gain, Integrator, Sine, Step, Sum
from admittance.blocks.errors import BlockError, SimulationError
from admittance.diagrams import Diagram, simulate, simulate_batch


def driven() -> Diagram:
    """A mass-spring-damper tracking a setpoint with steps at 0.3 s and 0.6005 s (off the
    1 ms grid) under a sine disturbance: sources, jumps and feedback."""
    d = Diagram("driven")
    x, v = Integrator(name="x"), Integrator(name="v")
    up, down = Step(0.3, after=1.0, name="up"), Step(0.6005, after=-0.5, name="down")
    ref, err = Sum("++", name="ref"), Sum("+-", name="err")
    k, c = Gain(4.0, name="k"), Gain(-0.4, name="c")
    push, s = Sine(0.3, frequency=1.5, name="push"), Sum("+++", name="s")
    d.add(x, v, up, down, ref, err, k, c, push, s)
    for a, b in [("up.y", "ref.u0"), ("down.y", "ref.u1"), ("ref.y", "err.u0"),
                 ("x.y", "err.u1"), ("err.y", "k.u"), ("v.y", "c.u"), ("k.y", "s.u0"),
                 ("c.y", "s.u1"), ("push.y", "s.u2"), ("s.y", "v.u"), ("v.y", "x.u")]:
        d.connect(a, b)
    return d


def assert_same(run, ref, atol=1e-12):
    """Times, every signal and every state of two results agree to ``atol``."""
    np.testing.assert_allclose(run.t, ref.t, rtol=0, atol=atol)
    assert set(run) == set(ref) and set(run.states) == set(ref.states)
    for name in ref:
        np.testing.assert_allclose(run[name], ref[name], rtol=0, atol=atol, err_msg=name)
    for name in ref.states:
        np.testing.assert_allclose(run.states[name], ref.states[name], rtol=0, atol=atol,
                                   err_msg=name)


def random_copies(n, seed):
    rng = np.random.default_rng(seed)
    params = [{"k.k": float(g), "c.k": float(c)}
              for g, c in zip(rng.uniform(1.0, 20.0, n), rng.uniform(-2.0, -0.1, n))]
    starts = [{"x": float(a), "v": float(b)} for a, b in rng.normal(0.0, 1.0, (n, 2))]
    return params, starts


@pytest.mark.parametrize("log_every", [1, 7])
def test_a_batch_with_sources_and_jumps_equals_a_loop_of_simulate_calls(log_every):
    built = driven().build()
    params, starts = random_copies(9, seed=log_every)
    # 2.5 s: the last interval (1.9 s) runs in chunks longer than simulate's
    runs = simulate_batch(built, 2.5, params=params, initial_states=starts,
                          log_every=log_every)
    assert [r.meta["backend"] for r in runs] == ["compiled-batch"] * 9
    for run, p, x0 in zip(runs, params, starts):
        ref = simulate(built, 2.5, params=p, initial_state=x0, log_every=log_every,
                       backend="compiled")
        assert_same(run, ref)
        assert run.meta["params"] == p
    # the copies differ, and the steps are cut at the jump off the 1 ms grid
    assert abs(runs[0]["x.y"][-1] - runs[1]["x.y"][-1]) > 1e-3
    assert 0.6005 in runs[0].t


@pytest.mark.parametrize("length", [1, 16])
def test_unrolled_chunks_repeated_by_mapaccum_give_the_same_runs(monkeypatch, length):
    """With a smaller instruction budget the long chunks repeat unrolled ones of
    ``length`` steps."""
    import admittance.diagrams.batch as batch
    from admittance.diagrams.backend import traced

    built = driven().build()
    params, starts = random_copies(3, seed=3)
    whole = simulate_batch(built, 0.7, params=params, initial_states=starts)
    per_step = traced(built, False, "SX", ("c.k", "k.k")).step.n_instructions()
    monkeypatch.setattr(batch, "UNROLL_INSTRUCTIONS", length * per_step)
    built = driven().build()  # a fresh trace: the functions are cached per trace
    pieces = simulate_batch(built, 0.7, params=params, initial_states=starts)
    functions = batch._FUNCTIONS[traced(built, False, "SX", ("k.k", "c.k"))]
    assert functions[("steps", length, False)].name() == f"rk4_unrolled_{length}"
    assert functions[("steps", 256, False)].name() == "rk4_batch_256"  # mapaccum of those
    for a, b in zip(whole, pieces):
        assert_same(a, b)


def test_a_ramp_from_a_step_off_the_grid_is_exact():
    """RK4 integrates a piecewise-constant input exactly when its steps end at the jump:
    x(t) = a (t - t_jump) after the jump, for each copy's height a."""
    d = Diagram("ramp")
    s, x = d.add(Step(0.2345, after=1.0, name="s"), Integrator(name="x"))
    g = d.add(Gain(1.0, name="a"))
    d.connect(s.outputs.y, g.inputs.u)
    d.connect(g.outputs.y, x.inputs.u)
    heights = [0.5, 2.0, -3.0]
    runs = simulate_batch(d, 1.0, params=[{"a.k": a} for a in heights])
    for run, a in zip(runs, heights):
        exact = a * np.maximum(run.t - 0.2345, 0.0)
        np.testing.assert_allclose(run["x.y"], exact, rtol=0, atol=1e-13)


def test_an_exponential_decay_per_copy_is_rk4_accurate():
    d = Diagram("decay")
    x, k = d.add(Integrator(initial=1.0, name="x"), Gain(-1.0, name="k"))
    d.connect(x.outputs.y, k.inputs.u)
    d.connect(k.outputs.y, x.inputs.u)
    rates = np.random.default_rng(5).uniform(-5.0, -0.1, 8)
    runs = simulate_batch(d, 2.0, params=[{"k.k": float(r)} for r in rates], dt=1e-3)
    for run, r in zip(runs, rates):
        # RK4's relative error on exp(r t) after time T: T |r|^5 h^4 / 120 to leading order
        predicted = 2.0 * abs(r) ** 5 * 1e-12 / 120
        error = abs(run["x.y"][-1] / np.exp(2.0 * r) - 1)
        assert error <= 1.05 * predicted + 1e-13
        if predicted > 1e-12:
            assert error >= 0.95 * predicted


def test_zero_crossings_and_moved_jumps_run_copy_by_copy():
    d = Diagram("sawtooth")
    one, x = d.add(Constant(1.0, name="one"), Integrator(reset="rising", name="x"))
    tick = d.add(Sine(1.0, frequency=3.0, name="tick"))
    d.connect(one.outputs.y, x.inputs.u)
    d.connect(tick.outputs.y, x.inputs.reset)
    params = [{"tick.frequency": 3.0}, {"tick.frequency": 4.0}]
    runs = simulate_batch(d, 1.0, params=params)
    for run, p in zip(runs, params):
        assert run.meta["backend"] == "compiled"
        assert_same(run, simulate(d, 1.0, params=p, backend="compiled"))
    built = driven().build()
    moved = [{"up.time": 0.3}, {"up.time": 0.45}]
    runs = simulate_batch(built, 1.0, params=moved)
    assert [r.meta["backend"] for r in runs] == ["compiled", "compiled"]
    for run, p in zip(runs, moved):
        assert_same(run, simulate(built, 1.0, params=p, backend="compiled"))


def test_a_copy_that_diverges_is_named():
    d = Diagram("growth")
    x, k = d.add(Integrator(initial=1.0, name="x"), Gain(1.0, name="k"))
    d.connect(x.outputs.y, k.inputs.u)
    d.connect(k.outputs.y, x.inputs.u)
    with pytest.raises(SimulationError, match="copy 1 of the batch"):
        simulate_batch(d, 1.0, params=[{"k.k": 1.0}, {"k.k": 1e6}], dt=1e-2)


@needs_cc
def test_a_jit_batch_equals_a_loop_of_jit_runs(jit_cache_dir):
    built = driven().build()
    params, starts = random_copies(4, seed=11)
    runs = simulate_batch(built, 2.5, params=params, initial_states=starts, jit=True)
    assert runs[0].meta["jit"] and runs[0].meta["backend"] == "compiled-batch"
    for run, p, x0 in zip(runs, params, starts):
        assert_same(run, simulate(built, 2.5, params=p, initial_state=x0, jit=True,
                                  backend="compiled"))


def test_a_copy_that_leaves_a_parameter_out_keeps_the_blocks_value():
    d = Diagram("decay")
    d.add(Integrator(initial=1.0, name="x"), Gain(-1.0, name="rate"))
    d.connect("x.y", "rate.u")
    d.connect("rate.y", "x.u")
    runs = simulate_batch(d, 1.0, params=[{}, {"rate.k": -2.0}, {"rate": {"k": -0.5}}])
    # RK4 at 1 ms against the closed form exp(-k t): its error is ~1e-14 here
    for run, rate in zip(runs, (1.0, 2.0, 0.5)):
        assert abs(run["x.y"][-1] - np.exp(-rate)) < 1e-12
    assert runs[0].meta["backend"] == "compiled-batch"


@pytest.mark.parametrize("params,error,match", [
    ([{}, {"rate.gain": 1.0}], BlockError, r"no parameter 'gain' .*\(in params\[1\]\)"),
    ([{"nope.k": 1.0}], BlockError, r"'nope.k' does not name a block.*\(in params\[0\]\)"),
    ([{}, 3], ValueError, r"params\[1\] \(int\) is not a mapping"),
])
def test_a_bad_override_names_the_copy(params, error, match):
    d = Diagram("decay")
    d.add(Integrator(initial=1.0, name="x"), Gain(-1.0, name="rate"))
    d.connect("x.y", "rate.u")
    d.connect("rate.y", "x.u")
    with pytest.raises(error, match=match):
        simulate_batch(d, 1.0, params=params)
