"""Exact source discontinuities: a declared jump ends a step and is seen from the left.

Closed form: x' = -x + s(t) with s a step of height a at t_s (off the RK4
grid), x(0) = 0, so x = a (1 - exp(-(t - t_s))) after t_s and 0 before.
Without the left limit RK4 at 1 ms is first order at the jump (~1e-4).
"""

from __future__ import annotations

import numpy as np
import pytest

from admittance.blocks import Gain, Integrator, Signal, Step, Sum
from admittance.diagrams import Diagram, simulate

T_STEP, HEIGHT = 0.50037, 2.5


def lag(source) -> Diagram:
    d = Diagram("lag")
    x, k, s = Integrator(name="x"), Gain(-1.0, name="k"), Sum("++", name="s")
    d.add(source, x, k, s)
    d.connect(source.outputs.y, s.inputs.u0)
    d.connect(x.outputs.y, k.inputs.u)
    d.connect(k.outputs.y, s.inputs.u1)
    d.connect(s.outputs.y, x.inputs.u)
    return d


def exact(t: np.ndarray, t_step: float = T_STEP) -> np.ndarray:
    return np.where(t >= t_step, HEIGHT * (1 - np.exp(-(t - t_step))), 0.0)


SOURCES = [
    pytest.param(lambda: Step(T_STEP, after=HEIGHT, name="src"), id="Step"),
    pytest.param(lambda: Signal(lambda t: HEIGHT * float(t >= T_STEP), (), jumps=[T_STEP],
                                name="src"), id="Signal-with-jumps"),
]


@pytest.mark.parametrize("make", SOURCES)
@pytest.mark.parametrize("options, tol", [
    ({"dt": 1e-3}, 1e-12),
    ({"dt": 1e-3, "backend": "compiled"}, 1e-12),
    ({"solver": "adaptive", "rtol": 1e-11, "atol": 1e-13}, 1e-10),
    ({"solver": "adaptive", "method": "DOP853", "rtol": 1e-12, "atol": 1e-14}, 1e-11),
])
def test_a_declared_jump_keeps_every_solver_exact(make, options, tol):
    if options.get("backend") == "compiled" and make is SOURCES[1].values[0]:
        pytest.skip("a Python comparison in the callable: not traceable")
    res = simulate(lag(make()), 2.0, **options)
    err = np.max(np.abs(res["x.y"] - exact(res.t)))
    assert err < tol, err
    # the step lands exactly on the jump; the row there shows the value after it
    i = int(np.searchsorted(res.t, T_STEP))
    assert res.t[i] == T_STEP and res["src.y"][i] == HEIGHT and res["src.y"][i - 1] == 0


def test_cvodes_restarts_at_the_jump():
    res = simulate(lag(Step(T_STEP, after=HEIGHT, name="src")), 2.0, solver="cvodes",
                   backend="compiled", rtol=1e-11, atol=1e-13)
    assert np.max(np.abs(res["x.y"] - exact(res.t))) < 1e-9


def test_an_undeclared_jump_is_first_order_and_the_declared_one_is_not():
    undeclared = Signal(lambda t: HEIGHT * float(t >= T_STEP), (), name="src")
    declared = Signal(lambda t: HEIGHT * float(t >= T_STEP), (), jumps=[T_STEP], name="src")
    errs = [np.max(np.abs((r := simulate(lag(src), 2.0, dt=1e-3))["x.y"] - exact(r.t)))
            for src in (undeclared, declared)]
    assert errs[0] > 1e-5 and errs[1] < 1e-12, errs


def test_the_jump_follows_a_parameter_override():
    res = simulate(lag(Step(T_STEP, after=HEIGHT, name="src")), 2.0, dt=1e-3,
                   params={"src.time": 0.7311})
    assert np.max(np.abs(res["x.y"] - exact(res.t, 0.7311))) < 1e-12


def test_breakpoints_cut_the_integration_there():
    from admittance.diagrams import CVODES, RK4, Adaptive

    for solver, extra in [(RK4(dt=1e-3, breakpoints=[0.33371]), {}),
                          (Adaptive(breakpoints=[0.33371, 1.5]), {}),
                          (CVODES(breakpoints=[0.33371]), {"backend": "compiled"})]:
        res = simulate(lag(Step(T_STEP, after=HEIGHT, name="src")), 2.0, solver=solver,
                       **extra)
        assert 0.33371 in res.t.tolist(), solver
    with pytest.raises(ValueError, match="breakpoints must be finite"):
        RK4(breakpoints=[float("nan")])
    with pytest.raises(ValueError, match="breakpoints must be a sequence"):
        Adaptive(breakpoints=[object()])


def test_a_hybrid_block_without_a_discrete_state():
    from admittance.blocks import Hybrid

    class Kick(Hybrid):
        """x' = -x, and x += 1 at t = 0.5: no discrete numbers to keep."""

        def __init__(self):
            super().__init__("kick")
            self.add_output("y", (), feedthrough=())
            self.declare_state((), 1.0)
            self.declare_sampling(times=[0.5])

        def output(self, t, x, xd, u, p, xp):
            return x

        def derivative(self, t, x, xd, u, p, xp):
            return -x

        def update(self, t, x, xd, u, p, xp):
            return x + 1.0, xd

    d = Diagram("kick")
    d.add(Kick())
    exact = (np.exp(-0.5) + 1.0) * np.exp(-0.5)
    for backend in ("numeric", "compiled"):
        res = simulate(d, 1.0, dt=1e-3, backend=backend)
        assert abs(res["kick.y"][-1] - exact) < 1e-12
        assert res.events["kick"].tolist() == [0.5]


def test_a_pid_loop_with_setpoint_steps_is_exact_under_rk4():
    """PI on y' = -y + u with two setpoint steps off the 1 ms grid: the closed loop is
    linear, so the exact response is the matrix exponential piece by piece."""
    from scipy.linalg import expm

    from admittance.blocks import PID

    kp, ki = 2.0, 3.0
    steps = [(0.3037, 1.0), (1.5051, -0.5)]
    d = Diagram("pi")
    r1, r2 = Step(steps[0][0], after=steps[0][1], name="r1"), Step(steps[1][0],
                                                                   after=steps[1][1],
                                                                   name="r2")
    ref, pid = Sum("++", name="ref"), PID(kp, ki, 0.0, name="pid")
    y, k, s = Integrator(name="y"), Gain(-1.0, name="k"), Sum("++", name="s")
    d.add(r1, r2, ref, pid, y, k, s)
    d.connect("r1.y", "ref.u0")
    d.connect("r2.y", "ref.u1")
    d.connect("ref.y", "pid.r")
    d.connect("y.y", "pid.y")
    d.connect("y.y", "k.u")
    d.connect("k.y", "s.u0")
    d.connect("pid.u", "s.u1")
    d.connect("s.y", "y.u")
    # state [y, I]: y' = -y + kp (r - y) + I, I' = ki (r - y)
    A = np.array([[-1.0 - kp, 1.0], [-ki, 0.0]])
    B = np.array([kp, ki])

    def exact(t: float) -> float:
        x, t0, r = np.zeros(2), 0.0, 0.0
        for ts, dr in [*steps, (np.inf, 0.0)]:
            t1 = min(t, ts)
            if t1 > t0:  # x' = A x + B r with r constant: x_p = -A^-1 B r
                xp = -np.linalg.solve(A, B * r)
                x = xp + expm(A * (t1 - t0)) @ (x - xp)
                t0 = t1
            if t < ts:
                break
            r += dr
        return float(x[0])

    for backend in ("numeric", "compiled"):
        res = simulate(d, 3.0, dt=1e-3, backend=backend)
        err = max(abs(v - exact(t)) for t, v in zip(res.t[::7], res["y.y"][::7]))
        assert err < 1e-8, (backend, err)
