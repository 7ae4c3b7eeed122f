"""A continuous PID controller with a filtered derivative, output limits and anti-windup."""

from __future__ import annotations

from typing import Any

import numpy as np

from .block import Continuous
from .errors import BlockError
from .validation import finite_scalar, nonnegative_scalar, positive_scalar

__all__ = ["ANTI_WINDUP", "PID"]

#: The anti-windup schemes of :class:`PID`.
ANTI_WINDUP = ("back-calculation", "clamping", None)


class PID(Continuous):
    """PID controller in parallel form, with inputs ``r`` (setpoint) and ``y`` (measurement).

    ::

        v  = kp (b r - y)  +  I  +  kd N (c r - y - xf)      (unsaturated output)
        u  = clip(v, lower, upper)                          (the output, port u)
        I' = ki (r - y)  [+ anti-windup]                    (integral term)
        xf'= N (c r - y - xf)                               (derivative filter)

    so that, without limits, ``U(s) = kp (b R - Y) + ki/s (R - Y) + kd N s /
    (s + N) (c R - Y)``: Simulink's parallel PID with filter coefficient ``N``.
    The state is ``[I, xf]``: ``I`` is the integral term itself (in the output's
    units, not the integral of the error) and ``xf`` the low-passed derivative
    input.

    Parameters
    ----------
    kp, ki, kd
        Proportional, integral and derivative gains (finite reals; negative
        gains serve reverse-acting plants).
    N
        Derivative filter coefficient [rad/s], ``> 0``: the derivative acts
        as ``kd s`` below ``N`` and flattens to ``kd N`` above, i.e. a
        first-order filter of time constant ``1/N`` (default 100, Simulink's).
        Choose it a decade or so above the loop's bandwidth; a fixed-step
        solver needs ``N dt`` below RK4's stability limit (about 2.8).
    output_limits
        ``(lower, upper)`` with ``lower < upper``; either may be ``None`` for
        no limit on that side.  ``None`` (the default): no saturation.
    anti_windup
        What keeps the integral bounded while the output saturates (only acts
        with ``output_limits``):

        ``"back-calculation"`` (the default)
            ``I' = ki (r - y) + kb (u - v)``: the saturation excess is fed
            back to the integral with gain ``kb`` (Astrom and Hagglund's
            back-calculation, ``kb = 1 / T_t``).
        ``"clamping"``
            conditional integration: ``I`` is held while the output is
            saturated and ``ki (r - y)`` would drive it further into the
            limit, and integrates again as soon as the error would bring the
            output back.  This right-hand side is discontinuous: when the
            setpoint cannot be reached, ``I`` slides along the limit
            (``v = upper``) and an error-controlled solver chatters across
            it (8 s of such a loop took 0.8 s with RK4 at 1 ms and over
            200 s with RK45 at ``rtol=1e-6``).  Use RK4, or back-calculation,
            for loops that stay saturated.
        ``None``
            the integral integrates regardless (it winds up).
    kb
        Back-calculation gain [1/s], ``>= 0`` (default 1, Simulink's).  The
        textbook choice is ``1/T_t`` with ``T_t`` between ``T_d = kd/kp``
        and ``T_i = kp/ki``, e.g. ``T_t = sqrt(T_i T_d)``.
    b, c
        Setpoint weights of the proportional and derivative terms (default
        1: both act on the error).  ``c = 0`` avoids the derivative kick of a
        setpoint step, ``b < 1`` reduces overshoot; the integral always acts
        on the error ``r - y``, so the steady state is unchanged.
    initial_integral
        ``I`` at the start (``xf`` starts at 0).
    unit_in, unit_out, name
        Units of ``r`` and ``y``, unit of ``u``, block name.

    Notes
    -----
    The output feeds through from ``r`` and ``y`` unless ``kp = kd = 0``
    (a pure integral controller, whose output is its state); the loop must
    therefore contain a strictly proper plant.  Which terms exist is fixed
    at construction: a parameter override (``simulate(params={"pid.kd":
    ...})``) may change a gain's value but not make a zero ``kd`` (no filter
    dynamics) or a zero ``kp`` and ``kd`` (no feedthrough) nonzero.

    Examples
    --------
    >>> from admittance.blocks import PID, evaluate_block
    >>> pid = PID(2.0, 1.0, 0.5, N=10.0, output_limits=(-1.0, 1.0))
    >>> ev = evaluate_block(pid, inputs={"r": 1.0, "y": 0.8}, state=[0.3, 0.0])
    >>> float(ev["u"])           # v = 2 * 0.2 + 0.3 + 0.5 * 10 * 0.2 = 1.7, clipped
    1.0
    >>> ev.derivative.round(12)  # I' = 1 * 0.2 + 1 * (1 - 1.7), xf' = 10 * 0.2
    array([-0.5,  2. ])
    """

    def __init__(self, kp: float = 1.0, ki: float = 0.0, kd: float = 0.0, *, N: float = 100.0,
                 output_limits: tuple[float | None, float | None] | None = None,
                 anti_windup: str | None = "back-calculation", kb: float = 1.0,
                 b: float = 1.0, c: float = 1.0, initial_integral: float = 0.0,
                 unit_in: str | None = None, unit_out: str | None = None,
                 name: str | None = None):
        super().__init__(name)
        if anti_windup not in ANTI_WINDUP:
            raise BlockError(f"parameter 'anti_windup' must be 'back-calculation', 'clamping' "
                             f"or None, got {anti_windup!r}", block=self.name)
        gains = {"kp": finite_scalar(kp, "kp", self.name),
                 "ki": finite_scalar(ki, "ki", self.name),
                 "kd": finite_scalar(kd, "kd", self.name),
                 "N": positive_scalar(N, "N", self.name, unit="rad/s"),
                 "b": finite_scalar(b, "b", self.name),
                 "c": finite_scalar(c, "c", self.name)}
        lower, upper = _limits(output_limits, self.name)
        self.has_derivative = gains["kd"] != 0.0
        self.direct = gains["kp"] != 0.0 or self.has_derivative  # structure, fixed here
        self.anti_windup = anti_windup if (lower, upper) != (None, None) else None
        self.add_input("r", unit=unit_in, description="setpoint")
        self.add_input("y", unit=unit_in, description="measurement")
        self.add_output("u", unit=unit_out, description="control output (saturated)",
                        feedthrough=None if self.direct else ())
        self.declare_state((2,), [finite_scalar(initial_integral, "initial_integral",
                                                self.name), 0.0])
        for key, value in gains.items():
            self.add_parameter(key, np.asarray(value))
        self.has_lower, self.has_upper = lower is not None, upper is not None
        if self.has_lower:
            self.add_parameter("lower", np.asarray(lower))
        if self.has_upper:
            self.add_parameter("upper", np.asarray(upper))
        kb = nonnegative_scalar(kb, "kb", self.name, unit="1/s")
        if self.anti_windup == "back-calculation":
            self.add_parameter("kb", np.asarray(kb))

    def check_parameter(self, name: str, value: Any) -> Any:
        """Overrides obey the constructor's rules and keep the structure (class notes)."""
        if name == "N":
            return np.asarray(positive_scalar(value, name, self.name, unit="rad/s"))
        if name == "kb":
            return np.asarray(nonnegative_scalar(value, name, self.name, unit="1/s"))
        if name in ("kp", "ki", "kd", "b", "c", "lower", "upper"):
            out = finite_scalar(value, name, self.name)
            if out != 0.0 and ((name == "kd" and not self.has_derivative)
                               or (name == "kp" and not self.direct)):
                raise BlockError(f"parameter '{name}' was 0 when the block was built, so it "
                                 "has no such term (no feedthrough or no derivative filter); "
                                 f"build the PID with {name} != 0 to vary it", block=self.name)
            other = {"lower": "upper", "upper": "lower"}.get(name)
            if other in self.params and (out >= self.params[other] if name == "lower"
                                         else out <= self.params[other]):
                raise BlockError(f"parameter '{name}' = {out:g} must stay "
                                 f"{'below' if name == 'lower' else 'above'} {other} = "
                                 f"{float(self.params[other]):g}", block=self.name)
            return np.asarray(out)
        return super().check_parameter(name, value)

    # -- the law --------------------------------------------------------------------------------
    def _unsaturated(self, x, u, p):
        if not self.direct:
            return x[0]  # must not read r, y: they may not be computed yet
        r, y = u
        v = p.kp * (p.b * r - y) + x[0]
        if self.has_derivative:
            v = v + p.kd * p.N * (p.c * r - y - x[1])
        return v

    def _saturate(self, v, p, xp):
        if self.has_lower:
            v = xp.maximum(v, p.lower)
        if self.has_upper:
            v = xp.minimum(v, p.upper)
        return v

    def output(self, t, x, u, p, xp):
        return self._saturate(self._unsaturated(x, u, p), p, xp)

    def derivative(self, t, x, u, p, xp):
        r, y = u
        w = p.ki * (r - y)
        if self.anti_windup is not None:
            v = self._unsaturated(x, u, p)
            if self.anti_windup == "back-calculation":
                w = w + p.kb * (self._saturate(v, p, xp) - v)
            else:  # clamping: no integration further into a limit
                if self.has_upper:
                    w = xp.where(v > p.upper, xp.minimum(w, 0.0), w)
                if self.has_lower:
                    w = xp.where(v < p.lower, xp.maximum(w, 0.0), w)
        dxf = p.N * (p.c * r - y - x[1]) if self.has_derivative else 0.0 * x[1]
        return xp.stack([w, dxf])


def _limits(limits: Any, block: str) -> tuple[float | None, float | None]:
    if limits is None:
        return None, None
    try:
        lower, upper = limits
    except (TypeError, ValueError):
        raise BlockError(f"parameter 'output_limits' must be a pair (lower, upper) (None for "
                         f"no limit on a side), got {limits!r}", block=block) from None
    def limit(value: Any) -> float | None:
        if value is None:
            return None
        try:
            return finite_scalar(value, "output_limits", block)
        except BlockError as exc:
            raise BlockError(f"{str(exc).split(': ', 1)[1]} (give None for no limit on a "
                             "side)", block=block) from None

    lower, upper = limit(lower), limit(upper)
    if lower is not None and upper is not None and not lower < upper:
        raise BlockError(f"parameter 'output_limits' must have lower < upper, got "
                         f"({lower:g}, {upper:g})", block=block)
    return lower, upper
