"""Result object: signals by name, save/load round trip, atomic writes, NaN handling."""

import numpy as np
import pytest

from admittance.blocks import (
    Constant,
    Gain,
    Integrator,
    Logger,
    Product,
    Signal,
    SimulationError,
    Sum,
)
from admittance.diagrams import Diagram, SimulationResult, load_result, plot_signals, simulate


def decay():
    d = Diagram("decay")
    x, k = d.add(Integrator(2, initial=[1.0, 2.0], name="x"), Gain(-0.5, shape=2, name="k"))
    d.connect(x.outputs.y, k.inputs.u)
    d.connect(k.outputs.y, x.inputs.u)
    d.add(Logger({"state": 2}, name="scope"))
    d.connect("x.y", "scope.state")
    return d


def test_result_holds_signals_states_and_metadata():
    res = simulate(decay(), 2.0, dt=0.01, log_every=5)
    assert res["x.y"].shape == (len(res.t), 2)
    np.testing.assert_allclose(res.t[:3], [0.0, 0.05, 0.1])
    assert res.t[-1] == 2.0
    np.testing.assert_array_equal(res.states["x"], res["x.y"])
    np.testing.assert_array_equal(res["scope.state"], res["x.y"])
    for key in ("solver", "dt", "version", "wall_time", "n_evaluations", "status"):
        assert key in res.meta
    assert res.meta["solver"] == "rk4" and res.meta["status"] == "ok"
    assert "x.y" in res and len(res) >= 3
    with pytest.raises(KeyError, match="no signal 'x.q'"):
        res["x.q"]


def test_save_and_load_round_trip(tmp_path):
    res = simulate(decay(), 1.0, dt=0.01)
    path = res.save(tmp_path / "run.npz")
    back = load_result(path)
    assert isinstance(back, SimulationResult)
    np.testing.assert_array_equal(back.t, res.t)
    for name in res:
        np.testing.assert_array_equal(back[name], res[name])
    assert back.meta == res.meta
    np.testing.assert_array_equal(back.states["x"], res.states["x"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]


def test_save_is_atomic_and_leaves_no_partial_file(tmp_path, monkeypatch):
    res = simulate(decay(), 0.5, dt=0.01)
    path = res.save(tmp_path / "run.npz")
    before = path.read_bytes()

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", broken)
    with pytest.raises(OSError, match="disk full"):
        res.save(path)
    assert path.read_bytes() == before  # the old file is intact
    assert [p.name for p in tmp_path.iterdir()] == ["run.npz"]  # no temporary left


def test_loading_a_foreign_npz_is_refused(tmp_path):
    np.savez(tmp_path / "other.npz", index=np.frombuffer(b'{"format": "x"}', dtype=np.uint8))
    with pytest.raises(ValueError, match="not an admittance result"):
        load_result(tmp_path / "other.npz")


def test_nan_in_an_output_names_block_port_time_and_keeps_the_partial_result():
    # y = 1 / (1 - t) is infinite at t = 1
    d = Diagram("blowup")
    one = d.add(Constant(1.0, name="one"))
    denom = d.add(Signal(lambda t: np.asarray(1.0 - t), name="denom"))
    div = d.add(Product("*/", name="div"))
    acc = d.add(Integrator(name="acc"))
    d.connect(one.outputs.y, div.inputs.u0)
    d.connect(denom.outputs.y, div.inputs.u1)
    d.connect(div.outputs.y, acc.inputs.u)
    with np.errstate(divide="ignore"), pytest.raises(SimulationError) as info:
        simulate(d, 2.0, dt=0.125)
    err = info.value
    assert err.block == "div" and err.port == "y"
    assert err.time == pytest.approx(1.0)
    msg = str(err)
    assert "block 'div'" in msg and "t = 1 s" in msg and "last finite value" in msg
    assert "u1=0" in msg  # the block's inputs are shown
    partial = err.result
    assert partial.meta["status"] == "failed"
    assert partial.t[-1] < 1.0 and len(partial.t) >= 7
    np.testing.assert_allclose(partial["div.y"][1], 1.0 / (1.0 - 0.125))


def test_divergence_without_a_bad_block_is_reported_as_state_divergence():
    # x' = 1e3 x with dt = 0.1 blows up numerically (every block is finite)
    d = Diagram("unstable")
    x, k = d.add(Integrator(initial=1.0, name="x"), Gain(1e3, name="k"))
    d.connect(x.outputs.y, k.inputs.u)
    d.connect(k.outputs.y, x.inputs.u)
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(SimulationError) as info:
        simulate(d, 100.0, dt=0.1)
    err = info.value
    assert err.block in ("x", "k")
    assert np.all(np.isfinite(err.result["x.y"]))
    assert err.result.t[-1] == pytest.approx(err.time - 0.1, abs=0.11)


def test_adaptive_solver_failure_is_a_simulation_error():
    d = Diagram("finite_escape")  # x' = x^2, x(0) = 1 escapes at t = 1
    x, sq = d.add(Integrator(initial=1.0, name="x"), Product("**", name="sq"))
    d.connect(x.outputs.y, sq.inputs.u0)
    d.connect(x.outputs.y, sq.inputs.u1)
    d.connect(sq.outputs.y, x.inputs.u)
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(SimulationError) as info:
        simulate(d, 2.0, solver="adaptive")
    assert 0.9 < info.value.time <= 1.0 + 1e-6
    assert info.value.result.t[-1] <= info.value.time
    assert np.all(np.isfinite(info.value.result["x.y"]))


def test_plot_signals_draws_one_axis_per_signal():
    res = simulate(decay(), 1.0, dt=0.01)
    fig = plot_signals(res, ["x.y", "k.y"], title="decay")
    assert len(fig.axes) == 2
    assert len(fig.axes[0].lines) == 2  # two components
    fig2 = res.plot("scope")  # a logger name plots its inputs
    assert fig2.axes[0].get_ylabel() == "scope.state"


def test_bad_simulate_arguments():
    d = Diagram("d")
    d.add(Constant(1.0, name="c"), Sum("+", name="s"))
    d.connect("c.y", "s.u0")
    for kwargs, match in (({"solver": "euler"}, "solver must be"), ({"dt": 0.0}, "dt must"),
                          ({"log_every": 0}, "log_every")):
        with pytest.raises(ValueError, match=match):
            simulate(d, 1.0, **kwargs)
    with pytest.raises(ValueError, match="t_final > t_start"):
        simulate(d, -1.0)
