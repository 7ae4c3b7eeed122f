"""Sampled blocks, scheduled events and the step semantics of the simulator."""

import math

import numpy as np
import pytest

from admittance.blocks import (
    Constant,
    Continuous,
    Discrete,
    Hybrid,
    Integrator,
    Logger,
    SampledFunction,
    Sum,
    ZeroOrderHold,
)
from admittance.diagrams import Diagram, simulate


class DiscretePI(Discrete):
    """u_k = kp e_k + ki I_k, I_{k+1} = I_k + T e_k (state [I, u_held])."""

    def __init__(self, kp, ki, period, name="pi"):
        super().__init__(name)
        self.add_input("e")
        self.add_output("u", feedthrough=())
        self.add_parameter("kp", kp)
        self.add_parameter("ki", ki)
        self.add_parameter("T", period)
        self.declare_discrete_state(2, 0.0)
        self.declare_sampling(period)

    def output(self, t, xd, u, p, xp):
        return xd[1]

    def update(self, t, xd, u, p, xp):
        e = u[0]
        return xp.stack([xd[0] + p.T * e, p.kp * e + p.ki * xd[0]])


class FirstOrder(Continuous):
    """x' = -x + u, y = x (scalar ports)."""

    def __init__(self, name="plant"):
        super().__init__(name)
        self.add_input("u")
        self.add_output("y", feedthrough=())
        self.declare_state((), 0.0)

    def output(self, t, x, u, p, xp):
        return x

    def derivative(self, t, x, u, p, xp):
        return u[0] - x


def test_sampled_pi_on_a_continuous_plant_matches_the_hand_written_loop():
    kp, ki, T, r = 2.0, 1.5, 0.05, 1.0
    d = Diagram("sampled_pi")
    ref, err, pi, plant = d.add(Constant(r, name="ref"), Sum("+-", name="err"),
                                DiscretePI(kp, ki, T), FirstOrder())
    # a second sampled block at the same times, reading the same error
    monitor = d.add(SampledFunction(lambda t, e: 10.0 * e, {"e": ()}, (), period=T,
                                    name="monitor"))
    scope = d.add(Logger({"y": (), "u": ()}, name="scope"))
    d.connect(ref.outputs.y, err.inputs.u0)
    d.connect(plant.outputs.y, err.inputs.u1)
    d.connect(err.outputs.y, pi.inputs.e)
    d.connect(err.outputs.y, monitor.inputs.e)
    d.connect(pi.outputs.u, plant.inputs.u)
    d.connect(plant.outputs.y, scope.inputs.y)
    d.connect(pi.outputs.u, scope.inputs.u)
    res = simulate(d, 3.0, dt=1e-3)

    # hand-written: exact discretization of x' = -x + u over one period
    a = math.exp(-T)
    x, integ, ys, us = 0.0, 0.0, [], []
    for _k in range(round(3.0 / T)):
        e = r - x
        u = kp * e + ki * integ
        integ += T * e
        ys.append(x)
        us.append(u)
        x = a * x + (1 - a) * u
    idx = [int(np.argmin(np.abs(res.t - k * T))) for k in range(len(ys))]
    np.testing.assert_allclose(res.t[idx], T * np.arange(len(ys)), atol=1e-12)
    err_y = np.max(np.abs(res["plant.y"][idx] - ys))
    err_u = np.max(np.abs(res["pi.u"][idx] - us))
    print(f"sampled PI vs hand-written loop: max |dy| {err_y:.1e}, max |du| {err_u:.1e}")
    assert err_y < 1e-11 and err_u < 1e-11
    assert len(res.events["pi"]) == 61  # t = 0, 0.05, ..., 3.0 inclusive
    np.testing.assert_array_equal(res.events["monitor"], res.events["pi"])
    np.testing.assert_allclose(res["monitor.y"][idx], 10.0 * (r - np.array(ys)), atol=1e-11)
    np.testing.assert_array_equal(res["scope.y"], res["plant.y"])
    np.testing.assert_array_equal(res["scope.u"], res["pi.u"])


class Counter(Discrete):
    def __init__(self, period, name):
        super().__init__(name)
        self.add_output("n", feedthrough=())
        self.declare_discrete_state((), 0.0)
        self.declare_sampling(period)

    def output(self, t, xd, u, p, xp):
        return xd

    def update(self, t, xd, u, p, xp):
        return xd + 1.0


def test_diagram_with_only_discrete_blocks():
    d = Diagram("discrete_only")
    c = d.add(Counter(0.1, "count"))
    hold = d.add(ZeroOrderHold(0.1, name="hold"))
    d.connect(c.outputs.n, hold.inputs.u)
    res = simulate(d, 1.0, dt=0.1)
    assert res.meta["n_states"] == 0
    # the counter has run k+1 times at t_k; the hold saw the value just before
    k = np.round(res.t / 0.1)
    np.testing.assert_array_equal(res["count.n"], k + 1)
    np.testing.assert_array_equal(res["hold.y"], k)


def test_updates_read_values_just_before_and_are_committed_together():
    # ramp -> hold1 -> hold2, both at the same times: hold2 lags one period
    d = Diagram("semantics")
    one = d.add(Constant(1.0, name="one"))
    ramp = d.add(Integrator(name="ramp"))
    h1, h2 = d.add(ZeroOrderHold(0.25, name="h1"), ZeroOrderHold(0.25, name="h2"))
    d.connect(one.outputs.y, ramp.inputs.u)
    d.connect(ramp.outputs.y, h1.inputs.u)
    d.connect(h1.outputs.y, h2.inputs.u)
    res = simulate(d, 2.0, dt=0.01)
    t = res.t
    tk = np.floor(t / 0.25 + 1e-9) * 0.25  # last sample time at or before t
    np.testing.assert_allclose(res["h1.y"], tk, atol=1e-12)
    np.testing.assert_allclose(res["h2.y"], np.maximum(tk - 0.25, 0.0), atol=1e-12)


class ResettingIntegrator(Hybrid):
    """Integrates u; at each event time stores the integral and resets it to 0."""

    def __init__(self, times, name="acc"):
        super().__init__(name)
        self.add_input("u")
        self.add_output("integral", feedthrough=())
        self.add_output("last", feedthrough=())
        self.declare_state((), 0.0)
        self.declare_discrete_state((), -1.0)
        self.declare_sampling(times=times)

    def output(self, t, x, xd, u, p, xp):
        return x, xd

    def derivative(self, t, x, xd, u, p, xp):
        return u[0]

    def update(self, t, x, xd, u, p, xp):
        return 0.0 * x, x


@pytest.mark.parametrize("solver", ["rk4", "adaptive"])
def test_events_fire_at_exact_times_and_reset_state(solver):
    times = [0.123, 0.5, 0.777]
    d = Diagram("events")
    one = d.add(Constant(1.0, name="one"))
    acc = d.add(ResettingIntegrator(times))
    d.connect(one.outputs.y, acc.inputs.u)
    res = simulate(d, 1.0, solver=solver, dt=0.01)
    np.testing.assert_array_equal(res.events["acc"], times)
    for te in times:
        assert te in res.t  # a log row at the exact event time
    # after each event, "last" holds the integral since the previous one
    np.testing.assert_allclose(res.at("acc.last", 0.6), 0.5 - 0.123, atol=1e-12)
    np.testing.assert_allclose(res.at("acc.last", 0.9), 0.777 - 0.5, atol=1e-12)
    # the state was reset at 0.777 and integrates 1 up to t_final
    np.testing.assert_allclose(res["acc.integral"][-1], 1.0 - 0.777, atol=1e-12)
    # at the event row itself the log shows the value just after the update
    i = int(np.flatnonzero(res.t == 0.5)[0])
    assert res["acc.integral"][i] == 0.0
    assert res.states["acc:discrete"][i] == pytest.approx(0.5 - 0.123)


def test_sample_offsets_and_periods_that_do_not_divide_dt():
    d = Diagram("offsets")
    one = d.add(Constant(1.0, name="one"))
    ramp = d.add(Integrator(name="ramp"))
    hold = d.add(ZeroOrderHold(0.3, offset=0.05, initial=-1.0, name="hold"))
    d.connect(one.outputs.y, ramp.inputs.u)
    d.connect(ramp.outputs.y, hold.inputs.u)
    res = simulate(d, 1.0, dt=0.1)
    np.testing.assert_allclose(res.events["hold"], [0.05, 0.35, 0.65, 0.95], atol=1e-12)
    assert res.at("hold.y", 0.0) == -1.0  # before the first sample: the initial value
    np.testing.assert_allclose(res.at("hold.y", 0.65), 0.65, atol=1e-12)
    # steps land on sample times: no step crosses one
    np.testing.assert_allclose(res["ramp.y"], res.t, atol=1e-12)
