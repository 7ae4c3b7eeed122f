"""Zero-crossing events: located in time, reset the state, recorded in result.events.

References are closed forms: a bouncing ball (h0 = 10 m, g = 9.81, e = 0.8)
bounces at t_1 = sqrt(2 h0 / g), then every 2 e^k v_1 / g later.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from admittance.blocks import (
    BlockDefinitionError,
    BlockError,
    Constant,
    Continuous,
    Function,
    Gain,
    Integrator,
    Source,
    StopSimulation,
)
from admittance.diagrams import Diagram, simulate

H0, G, E = 10.0, 9.81, 0.8


def ball() -> Diagram:
    """Two Integrators, a Constant and a Gain (issue 14)."""
    d = Diagram("ball")
    v = Integrator(initial=0.0, reset="falling", external_initial=True, name="v")
    h = Integrator(initial=H0, name="h")
    d.add(Constant(-G, name="g"), v, h, Gain(-E, name="e"))
    d.connect("g.y", "v.u")
    d.connect("v.y", "h.u")
    d.connect("h.y", "v.reset")
    d.connect("v.y", "e.u")
    d.connect("e.y", "v.x0")
    return d


def relay_loop(h: float = 0.25) -> Diagram:
    """x' = relay(-x), thresholds +-h, outputs +-1, starting on."""
    from admittance.blocks import Relay

    d = Diagram("relay")
    d.add(Relay(h, -h, on_value=1.0, off_value=-1.0, initially_on=True, name="relay"),
          Integrator(initial=0.0, name="x"), Gain(-1.0, name="neg"))
    d.connect("x.y", "neg.u")
    d.connect("neg.y", "relay.u")
    d.connect("relay.y", "x.u")
    return d


def arm_on_floor(k: float = 2000.0, floor: float = -0.25) -> Diagram:
    """The Table I arm falling from q = 0 on an undamped floor (a CartesianWall)."""
    from admittance.blocks import ArmModel, ArmParameters, CartesianWall, Robot

    arm = ArmModel(ArmParameters.table1())
    d = Diagram("floor")
    d.add(Robot(arm, q0=[0.0, 0.0], name="robot"),
          CartesianWall(floor, k, 0.0, model=arm, side=-1, name="floor"))
    d.fix_input("robot.tau", np.zeros(2))
    d.connect("robot.q", "floor.q")
    d.connect("robot.qd", "floor.qd")
    d.connect("floor.tau_ext", "robot.tau_ext")
    return d


def bounce_times(k: int) -> np.ndarray:
    t1 = math.sqrt(2 * H0 / G)
    v1 = G * t1
    times = [t1]
    for j in range(1, k):
        times.append(times[-1] + 2 * E**j * v1 / G)
    return np.array(times)


@pytest.mark.parametrize("options", [
    pytest.param({"dt": 1e-3}, id="rk4-1ms"),
    pytest.param({"dt": 0.05}, id="rk4-50ms"),
    pytest.param({"solver": "adaptive", "rtol": 1e-10, "atol": 1e-12}, id="RK45"),
    pytest.param({"solver": "adaptive", "method": "DOP853", "rtol": 1e-10, "atol": 1e-12},
                 id="DOP853"),
])
def test_bouncing_ball_bounce_times(options):
    res = simulate(ball(), 8.5, **options)
    times = res.events["v"]
    exact = bounce_times(5)
    assert len(times) >= 5
    np.testing.assert_allclose(times[:5], exact, atol=1e-6, rtol=0)
    # the ball never goes below the floor by more than rounding
    assert res["h.y"].min() > -1e-9
    # speed after each bounce: e times the speed before
    for tb in times[:3]:
        i = int(np.flatnonzero(res.t == tb)[-1])  # the row after the reset
        before = res["v.y"][i - 1] if res.t[i - 1] == tb else None
        if before is not None:
            assert res["v.y"][i] == pytest.approx(-E * before, rel=1e-12)


def test_rk4_locates_crossings_far_inside_a_step():
    res = simulate(ball(), 6.0, dt=0.1)  # 100 ms steps: crossings well inside them
    np.testing.assert_allclose(res.events["v"][:3], bounce_times(3), atol=1e-9, rtol=0)


@pytest.mark.parametrize("dt", [1e-3, 0.05])
def test_the_compiled_backend_locates_crossings_too(dt):
    # the traced event values are checked after each compiled segment; the step that
    # crosses runs numerically: the same bounce times as the numeric backend
    numeric = simulate(ball(), 6.0, dt=dt)
    compiled = simulate(ball(), 6.0, dt=dt, backend="compiled")
    assert compiled.meta["backend"] == "compiled"
    np.testing.assert_allclose(compiled.events["v"], numeric.events["v"], atol=1e-12, rtol=0)
    np.testing.assert_allclose(compiled.events["v"][:3], bounce_times(3), atol=1e-9, rtol=0)
    np.testing.assert_allclose(compiled["h.y"], numeric["h.y"], atol=1e-9)
    np.testing.assert_allclose(compiled.t, numeric.t, atol=1e-12, rtol=0)


def test_cvodes_refuses_zero_crossings():
    with pytest.raises(ValueError, match="CVODES .* cannot locate"):
        simulate(ball(), 3.0, solver="cvodes", backend="compiled")


class Fall(Continuous):
    """A free fall that stops the run when it reaches the floor."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.add_output("h", (), feedthrough=())
        self.declare_state(2, [H0, 0.0])
        self.declare_zero_crossings("falling")

    def output(self, t, x, u, p, xp):
        return x[0]

    def derivative(self, t, x, u, p, xp):
        return np.array([x[1], -G])

    def crossing(self, t, x, u, p, xp):
        return [x[0]]

    def on_crossing(self, t, x, u, p, xp, which):
        raise StopSimulation("reached the floor")


@pytest.mark.parametrize("options", [{"dt": 1e-3}, {"solver": "adaptive", "rtol": 1e-10}])
def test_stop_simulation_ends_the_run_at_the_crossing(options):
    d = Diagram("fall")
    d.add(Fall(name="fall"))
    res = simulate(d, 10.0, **options)
    t1 = math.sqrt(2 * H0 / G)
    assert res.meta["status"] == "stopped" and res.meta["stopped_by"] == "fall"
    assert res.t[-1] == pytest.approx(t1, abs=1e-8)
    assert res.events["fall"][0] == pytest.approx(t1, abs=1e-8)
    assert abs(res["fall.h"][-1]) < 1e-6


def test_either_direction_and_rising():
    # x' = 1 from -1 with reset 'rising' on its own value: resets to -1 each time it reaches 0
    d = Diagram("saw")
    x = Integrator(initial=-1.0, reset="rising", name="x")
    d.add(Constant(1.0, name="one"), x)
    d.connect("one.y", "x.u")
    d.connect("x.y", "x.reset")
    res = simulate(d, 3.5, dt=0.03)
    np.testing.assert_allclose(res.events["x"], [1.0, 2.0, 3.0], atol=1e-10)
    assert res["x.y"].max() <= 1e-9


def test_bad_declarations_are_refused():
    with pytest.raises(BlockError, match="reset must be None or one of"):
        Integrator(reset="up")
    with pytest.raises(BlockError, match="needs a reset direction"):
        Integrator(external_initial=True)
    with pytest.raises(BlockDefinitionError, match="may not define crossing"):
        class Clock(Source):
            def output(self, t, p, xp):
                return t

            def crossing(self, t, p, xp):
                return t - 1.0
    with pytest.raises(BlockDefinitionError, match="may not define on_crossing"):
        class Reset(Function):
            def output(self, t, u, p, xp):
                return u[0]

            def on_crossing(self, t, u, p, xp, which):
                return u[0]

    class NoHandler(Continuous):
        def __init__(self):
            super().__init__("nh")
            self.add_output("y", ())
            self.declare_state((), 0.0)
            self.declare_zero_crossings("rising")

        def output(self, t, x, u, p, xp):
            return x

        def derivative(self, t, x, u, p, xp):
            return 1.0

    with pytest.raises(BlockError, match="defines no crossing"):
        NoHandler()


def test_an_arm_falling_on_a_wall_contact_times_and_energy():
    """Contact onset and release are located: RK4 at 1 ms agrees with DOP853 at
    rtol 1e-12, and energy (arm + wall spring) holds to 1e-7 of the largest kinetic
    energy on RK4 (without locating the kinks it was about 1e-4)."""
    from admittance.blocks import ArmModel, ArmParameters

    arm = ArmModel(ArmParameters.table1())
    k, floor = 2000.0, -0.25
    diagram = arm_on_floor
    rk4 = simulate(diagram(), 1.0, dt=1e-3)
    ref = simulate(diagram(), 1.0, solver="adaptive", method="DOP853", rtol=1e-12, atol=1e-14)
    a, b = rk4.events["floor"], ref.events["floor"]
    assert len(a) == len(b) >= 4
    assert abs(a[0] - b[0]) < 1e-9  # the onset (measured: 2.4e-12 s)
    # later crossings carry RK4's O(h^4) global error of the stiff contact (1.3e-9 s)
    assert np.max(np.abs(a - b)) < 1e-8, np.abs(a - b)
    q, qd, y = rk4["robot.q"], rk4["robot.qd"], rk4["robot.x"][:, 1]
    energy = np.array([arm.energy(u, v) for u, v in zip(q, qd)]) \
        + 0.5 * k * np.maximum(floor - y, 0.0) ** 2
    kinetic = max(arm.kinetic_energy(u, v) for u, v in zip(q, qd))
    assert np.abs(energy - energy[0]).max() < 1e-7 * kinetic


@pytest.mark.parametrize("options", [{"dt": 1e-3}, {"dt": 0.07},
                                     {"solver": "adaptive", "rtol": 1e-10, "atol": 1e-12}])
def test_a_relay_with_hysteresis_around_an_integrator_has_its_exact_period(options):
    """x' = relay(-x) with thresholds +-h and outputs +-1: a triangle wave between -h
    and h, switching every 2 h exactly (period 4 h)."""
    h = 0.25
    d = relay_loop(h)
    res = simulate(d, 3.2, **options)
    # on from x = 0 with slope 1: x = h at 0.25 -> -x falls through -h: switch off; then
    # every 2 h = 0.5 s
    times = res.events["relay"]
    np.testing.assert_allclose(times, 0.25 + 0.5 * np.arange(len(times)), atol=1e-9)
    assert len(times) == 6
    assert res["x.y"].max() <= h + 1e-9 and res["x.y"].min() >= -h - 1e-9


def test_a_relay_refuses_inverted_thresholds():
    from admittance.blocks import Relay

    with pytest.raises(BlockError, match="hysteresis needs off <= on"):
        Relay(-1.0, 1.0)


def test_compiled_relay_and_wall_crossings_match_the_numeric_backend():
    for d, T, block in ((relay_loop(), 3.2, "relay"), (arm_on_floor(), 1.0, "floor")):
        a = simulate(d, T, dt=1e-3)
        b = simulate(d, T, dt=1e-3, backend="compiled")
        assert b.meta["backend"] == "compiled"
        assert len(a.events[block]) == len(b.events[block]) >= 4
        np.testing.assert_allclose(b.events[block], a.events[block], atol=1e-10, rtol=0)
