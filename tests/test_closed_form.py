"""Whole diagrams against answers that do not come from the engine."""

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from admittance.blocks import (
    Constant,
    Continuous,
    Function,
    Gain,
    Integrator,
    LinearSystem,
    Saturation,
    Sine,
    Sum,
)
from admittance.diagrams import Diagram, simulate


def test_integrator_of_a_constant_is_a_ramp():
    d = Diagram("ramp")
    c, i = d.add(Constant([2.0, -0.5], name="c"), Integrator(2, initial=[1.0, 0.0], name="i"))
    d.connect(c.outputs.y, i.inputs.u)
    res = simulate(d, 3.0, dt=0.01)
    expected = np.array([1.0, 0.0]) + np.outer(res.t, [2.0, -0.5])
    np.testing.assert_allclose(res["i.y"], expected, rtol=0, atol=1e-12)
    assert res.t[-1] == 3.0
    assert len(res.t) == 301


def mass_spring_damper(omega=2.0, zeta=0.05, x0=1.0):
    """x'' + 2 zeta omega x' + omega^2 x = 0 from integrators, gains and a sum."""
    d = Diagram("msd")
    v = d.add(Integrator(initial=0.0, name="v"))
    x = d.add(Integrator(initial=x0, name="x"))
    kx = d.add(Gain(-omega**2, name="kx"))
    kv = d.add(Gain(-2 * zeta * omega, name="kv"))
    acc = d.add(Sum("++", name="acc"))
    d.connect(v.outputs.y, x.inputs.u)
    d.connect(x.outputs.y, kx.inputs.u)
    d.connect(v.outputs.y, kv.inputs.u)
    d.connect(kx.outputs.y, acc.inputs.u0)
    d.connect(kv.outputs.y, acc.inputs.u1)
    d.connect(acc.outputs.y, v.inputs.u)
    return d


def test_lightly_damped_mass_spring_damper_matches_analytic_solution():
    omega, zeta, x0 = 2.0, 0.05, 1.0
    res = simulate(mass_spring_damper(omega, zeta, x0), 10.0, dt=1e-3)
    wd = omega * np.sqrt(1 - zeta**2)
    t = res.t
    exact = x0 * np.exp(-zeta * omega * t) * (np.cos(wd * t)
                                              + zeta * omega / wd * np.sin(wd * t))
    err = np.max(np.abs(res["x.y"] - exact))
    print(f"mass-spring-damper RK4 1 ms, 10 s: max error {err:.2e}")
    assert err < 1e-8


def test_adaptive_solver_meets_its_tolerance_on_the_same_system():
    omega, zeta = 2.0, 0.05
    res = simulate(mass_spring_damper(omega, zeta), 10.0, solver="adaptive", method="DOP853",
                   rtol=1e-10, atol=1e-12, log_dt=0.01)
    wd = omega * np.sqrt(1 - zeta**2)
    exact = np.exp(-zeta * omega * res.t) * (np.cos(wd * res.t)
                                             + zeta * omega / wd * np.sin(wd * res.t))
    assert np.max(np.abs(res["x.y"] - exact)) < 1e-8
    np.testing.assert_allclose(res.t, np.linspace(0, 10, 1001), atol=1e-12)


def test_linear_diagram_matches_python_control_forced_response():
    # plant 1/(s^2 + 0.6 s + 1) under a PI controller (D != 0, so the controller
    # feeds through), driven by a sine reference.
    plant_tf = ct.tf([1.0], [1.0, 0.6, 1.0])
    pi_tf = ct.tf([2.0, 1.5], [1.0, 0.0])
    d = Diagram("linear")
    r = d.add(Sine(1.0, frequency=1.3, name="r"))
    e = d.add(Sum("+-", name="e"))  # SISO LinearSystems have scalar ports (issue 15)
    pi = d.add(LinearSystem(pi_tf, name="pi"))
    plant = d.add(LinearSystem(plant_tf, name="plant"))
    d.connect(r.outputs.y, e.inputs.u0)
    d.connect(plant.outputs.y, e.inputs.u1)
    d.connect(e.outputs.y, pi.inputs.u)
    d.connect(pi.outputs.y, plant.inputs.u)
    res = simulate(d, 15.0, dt=1e-3)

    closed = ct.feedback(plant_tf * pi_tf, 1)
    # forced_response holds the input piecewise linear between its samples, an
    # O(dt^2) error of its own (measured 6e-8 at dt = 1 ms); on a 10x finer
    # grid that drops to ~1e-9, well below the tolerance.
    t_fine = np.linspace(0.0, 15.0, 150001)
    ref = ct.forced_response(closed, T=t_fine, U=np.sin(1.3 * t_fine)).outputs[::10]
    np.testing.assert_allclose(t_fine[::10], res.t, atol=1e-12)
    err = np.max(np.abs(res["plant.y"] - ref))
    print(f"linear loop vs control.forced_response: max error {err:.2e}")
    assert err < 2e-8


class Pendulum(Continuous):
    """theta'' = -(g/l) sin(theta) - b theta' + u."""

    def __init__(self, name="pendulum"):
        super().__init__(name)
        self.add_input("u")
        self.add_output("theta", feedthrough=())
        self.add_output("omega", feedthrough=())
        self.add_parameter("g_l", 9.81)
        self.add_parameter("b", 0.1)
        self.declare_state(2, [2.5, 0.0])

    def output(self, t, x, u, p, xp):
        return x[0], x[1]

    def derivative(self, t, x, u, p, xp):
        return xp.stack([x[1], -p.g_l * xp.sin(x[0]) - p.b * x[1] + u[0]])


class PD(Function):
    def __init__(self, name="pd"):
        super().__init__(name)
        self.add_input("theta")
        self.add_input("omega")
        self.add_output("u")

    def output(self, t, u, p, xp):
        return -8.0 * (u[0] - 0.5) - 2.0 * u[1]


def nonlinear_loop():
    d = Diagram("nonlinear")
    pend, pd, sat = d.add(Pendulum(), PD(), Saturation(-4.0, 4.0, name="sat"))
    d.connect(pend.outputs.theta, pd.inputs.theta)
    d.connect(pend.outputs.omega, pd.inputs.omega)
    d.connect(pd.outputs.u, sat.inputs.u)
    d.connect(sat.outputs.y, pend.inputs.u)
    return d


def monolithic_pendulum(t, x):
    u = np.clip(-8.0 * (x[0] - 0.5) - 2.0 * x[1], -4.0, 4.0)
    return [x[1], -9.81 * np.sin(x[0]) - 0.1 * x[1] + u]


@pytest.mark.parametrize("solver", ["rk4", "adaptive"])
def test_nonlinear_feedback_loop_matches_monolithic_solve_ivp(solver):
    t_eval = np.linspace(0, 8, 801)
    ref = solve_ivp(monolithic_pendulum, (0, 8), [2.5, 0.0], method="DOP853", rtol=1e-12,
                    atol=1e-12, t_eval=t_eval)
    if solver == "rk4":
        res = simulate(nonlinear_loop(), 8.0, dt=1e-3, log_every=10)
        tol = 1e-6  # RK4 across the saturation's kinks is first-order there
    else:
        res = simulate(nonlinear_loop(), 8.0, solver="adaptive", method="DOP853",
                       rtol=1e-11, atol=1e-12, log_dt=0.01)
        tol = 1e-8
    np.testing.assert_allclose(res.t, t_eval, atol=1e-12)
    err = np.max(np.abs(res["pendulum.theta"] - ref.y[0]))
    print(f"nonlinear loop ({solver}) vs DOP853: max error {err:.2e}")
    assert err < tol
    # the saturation really acted (otherwise this would test a linear loop)
    assert np.max(np.abs(res["sat.y"])) == pytest.approx(4.0)


def test_rk4_converges_at_fourth_order():
    omega, zeta = 2.0, 0.05
    wd = omega * np.sqrt(1 - zeta**2)
    errs = []
    for dt in (0.04, 0.02):
        res = simulate(mass_spring_damper(omega, zeta), 5.0, dt=dt)
        exact = np.exp(-zeta * omega * 5.0) * (np.cos(wd * 5.0)
                                               + zeta * omega / wd * np.sin(wd * 5.0))
        errs.append(abs(res["x.y"][-1] - exact))
    ratio = errs[0] / errs[1]
    print(f"RK4 error ratio for halved step: {ratio:.2f}")
    assert 14 < ratio < 18
