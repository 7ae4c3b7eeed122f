"""Linearize a diagram into a named python-control ``StateSpace``, and find operating points.

:func:`linearize` gives the Jacobians of a diagram at an operating point,
from input points to output signals::

    dx' = A dx + B du,    dy = C dx + D du

*Input points* are signals ``"block.port"`` to which a perturbation ``du``
is added right where the signal is computed, as Simulink's linear analysis
points: every block that reads the signal sees ``y + du`` (an input port
with a fixed value or a default can be named too, and ``du`` is added to
that value; see :mod:`admittance.diagrams.casadi_export`).  *Outputs* are
signals read after the perturbation.

The Jacobians are exact: the diagram is traced on CasADi symbols (the walk
of the compiled backend, :meth:`Engine.trace <admittance.diagrams.Engine.trace>`)
and differentiated by CasADi.  A diagram that cannot be traced (a block
written with numpy-only code) is linearized by central differences of the
numeric engine instead, after a
:class:`~admittance.diagrams.compiled.BackendWarning`.

Conventions
-----------
* The states are every continuous state of the diagram, in block order,
  named ``"<block>.<entry>"`` with the entry names the block declared
  (``robot.q[0]``, ``robot.qd[1]``) or ``"<block>.x[i]"``
  (:func:`~admittance.diagrams.casadi_export.state_names`).
* Inputs and outputs are the entries of the named signals (``ref.y``;
  ``robot.q[0]`` for a vector, ``s[i,j]`` for a matrix).  python-control
  refuses ``"."`` in input and output names (it means ``system.signal`` in
  ``interconnect``), so on the ``StateSpace`` they are written with ``":"``:
  ``ref:y``, ``robot:q[0]`` (:func:`~admittance.diagrams.casadi_export.control_label`).
* Discrete (sampled) blocks are held at their current discrete state (the
  initial one, or ``xd=``): their outputs are constants of the linear
  model and their updates are not part of it.  A hybrid block's
  continuous part is linearized with its discrete state held.
* Time-varying sources are evaluated at ``t``.

Examples
--------
A first-order loop: ``k = 4`` around ``1 / (0.5 s + 1)``, from the
reference to the plant's output:

>>> import control as ct
>>> from admittance.blocks import Gain, Step, Sum
>>> from admittance.diagrams import Diagram, linearize
>>> d = Diagram("loop")
>>> ref, err, k = d.add(Step(0.0, name="ref"), Sum("+-", name="err"), Gain(4.0, name="k"))
>>> plant = d.add(ct.tf([1.0], [0.5, 1.0], inputs="u", outputs="y", name="plant"))
>>> d.connect("ref.y", "err.u0"); d.connect("plant.y", "err.u1")
>>> d.connect("err.y", "k.u"); d.connect("k.y", "plant.u")
>>> T = linearize(d, "ref.y", "plant.y")
>>> T.input_labels, T.output_labels, T.state_labels
(['ref:y'], ['plant:y'], ['plant.x[0]'])
>>> round(float(ct.dcgain(T)), 12), T.poles().real.round(6).tolist()
(0.8, [-10.0])
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import casadi as ca
import control as ct
import numpy as np
import scipy.optimize

from admittance.blocks.errors import BlockError

from .build import BuiltDiagram
from .casadi_export import (
    DiagramTrace,
    NumericPoint,
    SignalPoint,
    _check_trace,
    _state,
    built_of,
    control_label,
    resolve_signals,
    state_names,
)
from .compiled import BackendWarning, UntraceableBlockError
from .diagram import Diagram

__all__ = ["find_operating_point", "linearize"]


def _operating_point(point: NumericPoint, x: Any, u: Any,
                     inputs: Sequence[SignalPoint]) -> tuple[np.ndarray, np.ndarray]:
    """``(x0, u0)`` from ``x`` (None, a dict by block, a vector or an
    ``OperatingPoint``) and ``u`` (the input points' values; default zeros)."""
    nu = sum(p.size for p in inputs)
    if isinstance(x, ct.OperatingPoint):
        if u is None and np.size(x.inputs):  # one found for other input points: u = 0
            u = x.inputs
        x = x.states
    x0 = _state(point.engine, x)
    u0 = np.zeros(nu) if u is None else np.asarray(u, dtype=float).reshape(-1)
    if u0.shape != (nu,):
        raise BlockError(f"u has {u0.size} values; the input points "
                         f"{[p.name for p in inputs]} have {nu} entries")
    return x0, u0


def _labels(points: Sequence[SignalPoint]) -> list[str]:
    return [control_label(n) for p in points for n in p.entries]


class _Model:
    """The diagram at one time, traced (exact) or numeric (central differences):
    ``f(x, u) = (dx, y)`` and its Jacobian."""

    def __init__(self, built: BuiltDiagram, inputs: list[SignalPoint],
                 outputs: list[SignalPoint], t: float, params: Any, xd: Any,
                 graph: str, step: float):
        self.built, self.inputs, self.outputs, self.t = built, inputs, outputs, float(t)
        self.point = NumericPoint(built, inputs, params=params, xd=xd)
        self.nx = self.point.engine.nx
        self.nu = sum(p.size for p in inputs)
        self.step = step
        self.traced = None
        try:
            trace = DiagramTrace(built, inputs, params=params, graph=graph)
            trace.engine.reset_discrete(xd)
            self.xd = trace.discrete_values()
            self.traced = ca.Function("f", [trace.t, trace.x, trace.xd, trace.u, trace.p],
                                      [trace.dx, trace.outputs(outputs)])
            z = ca.vertcat(trace.x, trace.u)
            f = ca.vertcat(trace.dx, trace.outputs(outputs))
            self.jacobian = ca.Function("J", [trace.t, trace.x, trace.xd, trace.u, trace.p],
                                        [ca.densify(ca.jacobian(f, z))])
            self.reason = None
        except UntraceableBlockError as exc:
            self.reason = exc

    def check(self, x: np.ndarray, u: np.ndarray, what: str) -> None:
        """Keep the trace if it agrees with the numeric engine at ``(x, u)``; else warn
        and use central differences."""
        if self.traced is not None:
            try:
                _check_trace(self.traced, self.point, self.t, x, self.xd, u, np.zeros(0),
                             self.outputs)
                return
            except UntraceableBlockError as exc:
                self.reason, self.traced = exc, None
        warnings.warn(f"{self.reason}; {what} uses central differences of the numeric "
                      "engine instead of exact derivatives", BackendWarning, stacklevel=3)

    def f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``[dx; y]`` stacked."""
        if self.traced is not None:
            dx, y = self.traced(self.t, x, self.xd, u, np.zeros(0))
            return np.concatenate([np.asarray(dx, dtype=float).ravel(),
                                   np.asarray(y, dtype=float).ravel()])
        dx, y = self.point.evaluate(self.t, x, u, self.outputs)
        return np.concatenate([dx, y])

    def jac(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``d[dx; y] / d[x; u]``: exact, or central differences with steps
        ``step * max(1, |z_i|)``."""
        if self.traced is not None:
            return np.asarray(self.jacobian(self.t, x, self.xd, u, np.zeros(0)), dtype=float)
        z = np.concatenate([x, u])
        cols = []
        for i in range(z.size):
            h = self.step * max(1.0, abs(z[i]))
            zp, zm = z.copy(), z.copy()
            zp[i] += h
            zm[i] -= h
            fp = self.f(zp[: self.nx], zp[self.nx:])
            fm = self.f(zm[: self.nx], zm[self.nx:])
            cols.append((fp - fm) / (2 * h))
        n_f = self.nx + sum(p.size for p in self.outputs)
        return np.column_stack(cols) if cols else np.zeros((n_f, 0))


def linearize(diagram: Diagram | BuiltDiagram, inputs: str | Sequence[str],
              outputs: str | Sequence[str], *, t: float = 0.0, x: Any = None,
              u: Any = None, params: Mapping[str, Any] | None = None,
              xd: Mapping[str, Any] | None = None, graph: str = "SX",
              step: float = 1e-6, name: str | None = None) -> ct.StateSpace:
    """The diagram linearized at an operating point, from input points to output signals.

    Parameters
    ----------
    diagram
        A :class:`Diagram` or a :class:`BuiltDiagram`.
    inputs
        Input points: signals ``"block.port"`` (perturbation added where the
        signal is computed) or input ports with a fixed value.
    outputs
        Output signals ``"block.port"`` (exported outputs and sink inputs too).
    t
        Time of the operating point.
    x
        The state: ``None`` (every block's initial state), a dict
        ``{block: state}`` overriding some, the whole vector, or a
        ``control.OperatingPoint`` (from :func:`find_operating_point`; its
        inputs, if it has any, are then ``u``).
    u
        Values of the input points at the operating point (default zeros).
    params
        Parameter overrides.
    xd
        Discrete states ``{block: value}`` held during the linearization
        (default: the initial ones).
    graph
        CasADi graph of the trace, ``"SX"`` or ``"MX"``.
    step
        Relative step of the central differences used when the diagram
        cannot be traced.
    name
        Name of the system (default the diagram's).

    Returns
    -------
    control.StateSpace
        ``A, B, C, D`` with states, inputs and outputs named as in the module
        documentation.

    Warns
    -----
    BackendWarning
        The diagram cannot be traced: central differences instead.

    Examples
    --------
    A pendulum ``theta'' = -sin(theta) + tau`` at the top has eigenvalues ±1:

    >>> import numpy as np
    >>> from admittance.blocks import Constant
    >>> from admittance.blocks.state_space import IOSystem
    >>> from admittance.diagrams import Diagram
    >>> d = Diagram("pendulum")
    >>> tau = d.add(Constant(0.0, name="tau"))
    >>> pend = d.add(IOSystem(lambda t, x, u, p: [x[1], -np.sin(x[0]) + u[0]],
    ...                       lambda t, x, u, p: x[0], ["theta", "omega"], ["tau"],
    ...                       ["angle"], name="pend"))
    >>> d.connect("tau.y", "pend.tau")
    >>> top = linearize(d, "tau.y", "pend.angle", x={"pend": [np.pi, 0.0]})
    >>> top.state_labels, np.sort(top.poles().real).round(9).tolist()
    (['pend.theta', 'pend.omega'], [-1.0, 1.0])
    """
    built = built_of(diagram)
    ins = resolve_signals(built, inputs, "input")
    outs = resolve_signals(built, outputs, "output")
    model = _Model(built, ins, outs, t, params, xd, graph, step)
    x0, u0 = _operating_point(model.point, x, u, ins)
    model.check(x0, u0, "linearize")
    J = model.jac(x0, u0)
    nx = model.nx
    A, B, C, D = J[:nx, :nx], J[:nx, nx:], J[nx:, :nx], J[nx:, nx:]
    return ct.ss(A, B, C, D, inputs=_labels(ins), outputs=_labels(outs),
                 states=state_names(built) or None, name=name or built.name)


def _indices(spec: Any, names: list[str], default: list[int], what: str) -> list[int]:
    """Indices from ``spec`` (None: ``default``; ints or names)."""
    if spec is None:
        return list(default)
    if isinstance(spec, (str, int, np.integer)):
        spec = [spec]
    out = []
    for item in spec:
        if isinstance(item, str):
            key = item.replace(":", ".")
            candidates = [n.replace(":", ".") for n in names]
            if key in candidates:
                out.append(candidates.index(key))
                continue
            # a whole signal or block: all its entries
            hits = [i for i, n in enumerate(candidates) if n.startswith(key + "[")
                    or n.startswith(key + ".")]
            if not hits:
                raise BlockError(f"no {what} '{item}' (the {what}s: {', '.join(names)})")
            out += hits
        else:
            i = int(item)
            if not -len(names) <= i < len(names):
                raise BlockError(f"{what} index {i} out of range ({len(names)} {what}s)")
            out.append(i % len(names))
    return sorted(set(out))


def _values(value: Any, n: int, what: str) -> np.ndarray:
    arr = np.zeros(n) if value is None else np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 1 and n != 1:
        arr = np.full(n, float(arr[0]))
    if arr.shape != (n,):
        raise BlockError(f"{what} has {arr.size} values, expected {n}")
    return arr


def find_operating_point(diagram: Diagram | BuiltDiagram, inputs: str | Sequence[str] = (),
                         outputs: str | Sequence[str] = (), *, x0: Any = None,
                         u0: Any = None, y0: Any = None, t: float = 0.0,
                         params: Mapping[str, Any] | None = None,
                         xd: Mapping[str, Any] | None = None, input_indices: Any = None,
                         output_indices: Any = None, state_indices: Any = None,
                         deriv_indices: Any = None, derivs: Any = None,
                         method: str | None = None, graph: str = "SX",
                         tol: float = 1e-10) -> ct.OperatingPoint:
    """An operating point of the diagram: solve for states and inputs with some fixed.

    As :func:`control.find_operating_point`: the unknowns are the states and
    the input points' values; fixed are the states in ``state_indices`` (at
    ``x0``) and the inputs in ``input_indices`` (at ``u0``); the equations are
    ``dx_i/dt = derivs_i`` for ``i`` in ``deriv_indices`` (default every
    state, derivative 0) and ``y_j = y0_j`` for ``j`` in ``output_indices``.

    Parameters
    ----------
    diagram
        A :class:`Diagram` or a :class:`BuiltDiagram`.
    inputs, outputs
        Input points and output signals, as for :func:`linearize`.
    x0
        Initial guess of the state (or the fixed values of ``state_indices``):
        ``None`` (the blocks' initial states), a dict by block or a vector.
    u0
        Input values: fixed ones, and the guess of the free ones (default 0).
    y0
        Desired output values; with ``y0`` the inputs are free by default.
    t, params, xd
        Time, parameter overrides and held discrete states.
    input_indices, output_indices, state_indices, deriv_indices
        Which inputs are fixed (default: all without ``y0``, none with it),
        which outputs are constrained (default: all with ``y0``), which
        states are fixed (default none), which derivatives are constrained
        (default all).  Indices or names (``"pend.theta"``, ``"tau.y"``; a
        block or signal name stands for all its entries).
    derivs
        Desired derivatives (default 0).
    method
        ``"newton"`` (CasADi's root finder; the default when there are as
        many equations as unknowns) or ``"ipopt"`` (CasADi's NLP solver: the
        unknowns closest to the guess that satisfy the equations when there
        are fewer equations, least squares when there are more; the
        default otherwise).
    graph
        CasADi graph of the trace.
    tol
        Largest residual accepted as a solution.

    Returns
    -------
    control.OperatingPoint
        ``states``, ``inputs``, ``outputs`` and ``result`` (a
        :class:`scipy.optimize.OptimizeResult` with ``success``, ``message``,
        ``fun``: the residuals, and ``x``: the unknowns), usable as
        ``linearize(..., x=op)``.

    Warns
    -----
    BackendWarning
        The diagram cannot be traced: scipy's solvers on the numeric engine.
    RuntimeWarning
        No operating point within ``tol`` was found (``result.success`` is
        False).

    Examples
    --------
    The torque that holds a pendulum ``theta'' = -sin(theta) + tau`` at
    ``theta = 0.5``, and the torque-free equilibrium near ``theta = 3``:

    >>> import numpy as np
    >>> from admittance.blocks import Constant
    >>> from admittance.blocks.state_space import IOSystem
    >>> from admittance.diagrams import Diagram
    >>> d = Diagram("pendulum")
    >>> _ = d.add(Constant(0.0, name="tau"),
    ...           IOSystem(lambda t, x, u, p: [x[1], -np.sin(x[0]) + u[0]], None,
    ...                    ["theta", "omega"], ["tau"], 2, name="pend"))
    >>> d.connect("tau.y", "pend.tau")
    >>> op = find_operating_point(d, "tau.y", "pend.y", y0=[0.5, 0.0],
    ...                           output_indices=[0])
    >>> bool(abs(op.inputs[0] - np.sin(0.5)) < 1e-12)
    True
    >>> op = find_operating_point(d, "tau.y", x0=[3.0, 0.0])
    >>> bool(abs(op.states[0] - np.pi) < 1e-12), bool(op.result.success)
    (True, True)
    """
    built = built_of(diagram)
    ins = resolve_signals(built, inputs, "input")
    outs = resolve_signals(built, outputs, "output")
    model = _Model(built, ins, outs, t, params, xd, graph, 1e-6)
    nx, nu = model.nx, model.nu
    ny = sum(p.size for p in outs)
    xs = _state(model.point.engine, x0)
    us = _values(u0, nu, "u0")
    ys = None if y0 is None else _values(y0, ny, "y0")
    xnames, unames = state_names(built), [n for p in ins for n in p.entries]
    ynames = [n for p in outs for n in p.entries]
    fixed_x = _indices(state_indices, xnames, [], "state")
    fixed_u = _indices(input_indices, unames, list(range(nu)) if y0 is None else [], "input")
    eq_y = _indices(output_indices, ynames, list(range(ny)) if y0 is not None else [],
                    "output")
    if eq_y and ys is None:
        raise BlockError("output_indices constrain outputs: give their values y0")
    eq_dx = _indices(deriv_indices, xnames, list(range(nx)), "state")
    dxs = _values(derivs, nx, "derivs")
    free_x = [i for i in range(nx) if i not in fixed_x]
    free_u = [i for i in range(nu) if i not in fixed_u]
    n_free, n_eq = len(free_x) + len(free_u), len(eq_dx) + len(eq_y)
    model.check(xs, us, "find_operating_point")
    target = np.concatenate([dxs[eq_dx], ys[eq_y] if ys is not None else np.zeros(0)])
    rows = eq_dx + [nx + j for j in eq_y]
    z0 = np.concatenate([xs[free_x], us[free_u]])

    def split(z: Any) -> tuple[Any, Any]:
        return z[: len(free_x)], z[len(free_x):]

    if method is None:
        method = "newton" if n_free == n_eq else "ipopt"
    if method not in ("newton", "ipopt"):
        raise ValueError(f"method must be 'newton' or 'ipopt', got {method!r}")
    if model.traced is not None:
        z = _solve_casadi(model, xs, us, free_x, free_u, rows, target, z0, method, n_free,
                          n_eq)
    else:
        z = _solve_numeric(model, xs, us, free_x, free_u, rows, target, z0, n_free, n_eq)
    zx, zu = split(z)
    x_op, u_op = xs.copy(), us.copy()
    x_op[free_x], u_op[free_u] = zx, zu
    f = model.f(x_op, u_op)
    residual = f[rows] - target
    ok = bool(np.all(np.isfinite(residual)) and
              (residual.size == 0 or np.max(np.abs(residual)) <= tol * max(1.0, n_eq)))
    result = scipy.optimize.OptimizeResult(
        x=z, success=ok, fun=residual, method=method,
        message="operating point found" if ok else
        f"no operating point within tol = {tol:g}: largest residual "
        f"{np.max(np.abs(residual)) if residual.size else 0.0:.3g}")
    if not ok:
        warnings.warn(f"find_operating_point: {result.message}", RuntimeWarning,
                      stacklevel=2)
    return ct.OperatingPoint(x_op, u_op, f[nx:], result)


def _solve_casadi(model: _Model, xs: np.ndarray, us: np.ndarray, free_x: list[int],
                  free_u: list[int], rows: list[int], target: np.ndarray, z0: np.ndarray,
                  method: str, n_free: int, n_eq: int) -> np.ndarray:
    z = ca.SX.sym("z", n_free)
    x = ca.SX(ca.DM(xs))
    u = ca.SX(ca.DM(us))
    for k, i in enumerate(free_x):
        x[i] = z[k]
    for k, i in enumerate(free_u):
        u[i] = z[len(free_x) + k]
    dx, y = model.traced(model.t, x, ca.DM(model.xd), u, ca.DM.zeros(0, 1))
    f = ca.vertcat(dx, y)
    g = (f[rows] if rows else ca.SX.zeros(0, 1)) - ca.DM(target)
    if n_free == 0:
        return np.zeros(0)
    if method == "newton" and n_free == n_eq:
        solver = ca.rootfinder("operating_point", "newton", ca.Function("g", [z], [g]),
                               {"error_on_fail": False, "abstol": 1e-14,
                                "max_iter": 100})
        sol = np.asarray(solver(ca.DM(z0)), dtype=float).ravel()
        if np.all(np.isfinite(sol)):
            residual = np.asarray(ca.Function("g", [z], [g])(sol), dtype=float).ravel()
            if residual.size == 0 or np.max(np.abs(residual)) < 1e-9:
                return sol
        # Newton diverged or stalled: the NLP from the same guess
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.tol": 1e-14, "ipopt.max_iter": 500}
    if n_eq > n_free:  # more equations than unknowns: least squares
        nlp = {"x": z, "f": 0.5 * ca.sumsqr(g)}
        solver = ca.nlpsol("operating_point", "ipopt", nlp, opts)
        return np.asarray(solver(x0=z0)["x"], dtype=float).ravel()
    nlp = {"x": z, "f": 0.5 * ca.sumsqr(z - ca.DM(z0)), "g": g}
    solver = ca.nlpsol("operating_point", "ipopt", nlp, opts)
    return np.asarray(solver(x0=z0, lbg=0, ubg=0)["x"], dtype=float).ravel()


def _solve_numeric(model: _Model, xs: np.ndarray, us: np.ndarray, free_x: list[int],
                   free_u: list[int], rows: list[int], target: np.ndarray, z0: np.ndarray,
                   n_free: int, n_eq: int) -> np.ndarray:
    if n_free == 0:
        return np.zeros(0)

    def g(z: np.ndarray) -> np.ndarray:
        x, u = xs.copy(), us.copy()
        x[free_x], u[free_u] = z[: len(free_x)], z[len(free_x):]
        return model.f(x, u)[rows] - target

    if n_free == n_eq:
        sol = scipy.optimize.root(g, z0, tol=1e-14)
        return np.asarray(sol.x, dtype=float)
    if n_eq > n_free:
        return np.asarray(scipy.optimize.least_squares(g, z0, xtol=1e-15, ftol=1e-15).x)
    sol = scipy.optimize.minimize(lambda z: 0.5 * float(np.sum((z - z0) ** 2)), z0,
                                  constraints=[{"type": "eq", "fun": g}], method="SLSQP",
                                  options={"ftol": 1e-14, "maxiter": 500})
    return np.asarray(sol.x, dtype=float)
