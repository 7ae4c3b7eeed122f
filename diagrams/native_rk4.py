"""RK4 runs in plain C around a diagram's generated right-hand side.

The compiled backend's quiet runs (:meth:`CompiledDiagram.run_logged`: the
steps between two logged rows, which return only their last state) are, on
a matrix (``MX``) graph, CasADi functions whose every vector operation is a
loop of its own: one RK4 step makes 13 passes over the state to form the
stage points and the weighted sum of the slopes.  :func:`quiet_run_source`
writes the same runs as C loops that make one pass per stage (stage point
and running sum together) and call the generated ``rhs`` four times per
step, straight into the slope buffer.  The arithmetic is
:func:`~admittance.diagrams.runners.rk4_step`'s, operation for operation and
in the same order (``x + (h/2) k1``, ..., ``x + (h/6) (((k1 + 2 k2) + 2 k3)
+ k4)``), so the states are the ones the CasADi graph gives, bit for bit (a
test checks it).

The functions follow CasADi's C API for external functions (``name``,
``name_n_in``, ``name_sparsity_in``, ``name_work``, ...), so
:func:`casadi.external` loads them like the generated ones; they take their
work memory from the caller (thread-safe like the rest of the library).
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence

__all__ = ["SOURCE_KEY", "native_wrappers_known", "quiet_run_source", "row_source",
           "static_name"]


def static_name(source: str, name: str) -> str | None:
    """The generated file's internal (``static``) C function behind the exported ``name``.

    The runs call it directly rather than through the exported symbol, which
    another library loaded with global symbols could stand in for.  ``None``
    when the wrapper is not written the way CasADi 3.6-3.7 writes it.

    Examples
    --------
    >>> import casadi as ca
    >>> from admittance.diagrams.codegen import generate_source
    >>> x = ca.SX.sym("x")
    >>> static_name(generate_source([ca.Function("rhs", [x], [2 * x])], "f"), "rhs")
    'casadi_f0'
    """
    found = re.search(rf"CASADI_SYMBOL_EXPORT int {re.escape(name)}\(const casadi_real\*\* arg, "
                      r"casadi_real\*\* res, casadi_int\* iw, casadi_real\* w, int mem\)\s*\{\s*"
                      r"return (casadi_f\d+)\(arg, res, iw, w, mem\);", source)
    return found.group(1) if found else None


_RUN = """
/* RK4 runs that return the last state only (admittance.diagrams.native_rk4). */
static int admittance_rk4_core(const casadi_real* x0, const casadi_real* times, casadi_real h,
                               const casadi_real* xd, const casadi_real* p, casadi_int steps,
                               casadi_real* out, const casadi_real** fa, casadi_real** fr,
                               casadi_int* iw, casadi_real* w) {{
  const casadi_int nx = {nx};
  const casadi_real c = 0.5 * h, c6 = h / 6.0;
  casadi_real *restrict x = w, *restrict xs = w + nx, *restrict k = w + 2 * nx;
  casadi_real *restrict acc = w + 3 * nx, *wf = w + 4 * nx, t, ts;
  casadi_int i, j;
  for (i = 0; i < nx; ++i) x[i] = x0 ? x0[i] : 0;
  fa[2] = xd;
  fa[3] = p;
  for (j = 0; j < steps; ++j) {{
    t = times ? times[j] : 0;
    ts = t;  /* k1 = f(t, x) */
    fa[0] = &ts; fa[1] = x; fr[0] = k;
    if ({rhs}(fa, fr, iw, wf, 0)) return 1;
    for (i = 0; i < nx; ++i) {{ acc[i] = k[i]; xs[i] = x[i] + c * k[i]; }}
    ts = t + 0.5 * h;  /* k2 = f(t + h/2, x + (h/2) k1) */
    fa[0] = &ts; fa[1] = xs; fr[0] = k;
    if ({rhs}(fa, fr, iw, wf, 0)) return 1;
    for (i = 0; i < nx; ++i) {{ acc[i] = acc[i] + 2.0 * k[i]; xs[i] = x[i] + c * k[i]; }}
    fa[0] = &ts; fa[1] = xs; fr[0] = k;  /* k3 = f(t + h/2, x + (h/2) k2) */
    if ({rhs}(fa, fr, iw, wf, 0)) return 1;
    for (i = 0; i < nx; ++i) {{ acc[i] = acc[i] + 2.0 * k[i]; xs[i] = x[i] + h * k[i]; }}
    ts = t + h;  /* k4 = f(t + h, x + h k3) */
    fa[0] = &ts; fa[1] = xs; fr[0] = k;
    if ({rhs}(fa, fr, iw, wf, 0)) return 1;
    for (i = 0; i < nx; ++i) x[i] = x[i] + c6 * (acc[i] + k[i]);
  }}
  if (out) for (i = 0; i < nx; ++i) out[i] = x[i];
  return 0;
}}

static int admittance_rk4_run(const casadi_real** arg, casadi_real** res, casadi_int* iw,
                              casadi_real* w, casadi_int steps) {{
  return admittance_rk4_core(arg[0], arg[1], arg[2] ? arg[2][0] : 0, arg[3], arg[4], steps,
                             res[0], arg + 5, res + 1, iw, w);
}}

static const casadi_int admittance_rk4_s_x[3] = {{{nx}, 1, 1}};
static const casadi_int admittance_rk4_s_h[3] = {{1, 1, 1}};
static const casadi_int admittance_rk4_s_xd[3] = {{{nxd}, 1, 1}};
static const casadi_int admittance_rk4_s_p[3] = {{{np}, 1, 1}};
"""

# A logged row: the outputs at (t_0, x_0), then n <= kmax RK4 steps (n an input).
_ROW = """
static const casadi_int admittance_rk4_s_y[3] = {{{ny}, 1, 1}};
static const casadi_int admittance_rk4_s_trow[3] = {{1, {kmax}, 1}};
"""
_ROW_BODY = """  const casadi_real **fa = arg + 6;
  casadi_real **fr = res + 2;
  casadi_real t0 = arg[1] ? arg[1][0] : 0, nf = arg[5] ? arg[5][0] : 0;
  casadi_int n = nf > {kmax} ? {kmax} : (nf > 0 ? (casadi_int) nf : 0);
  if (res[0]) {{
    fa[0] = &t0; fa[1] = arg[0]; fa[2] = arg[3]; fa[3] = arg[4]; fr[0] = res[0];
    if ({outputs}(fa, fr, iw, w, 0)) return 1;
  }}
  return admittance_rk4_core(arg[0], arg[1], arg[2] ? arg[2][0] : 0, arg[3], arg[4], n,
                             res[1], fa, fr, iw, w);"""

# A quiet run of k steps.
_QUIET = """
static const casadi_int admittance_rk4_s_t{k}[3] = {{1, {k}, 1}};
"""
_QUIET_BODY = "  return admittance_rk4_run(arg, res, iw, w, {k});"

# CasADi's C API of an external function, around a body that evaluates it.
_EXTERNAL = """
CASADI_SYMBOL_EXPORT int {name}(const casadi_real** arg, casadi_real** res, casadi_int* iw,
                                casadi_real* w, int mem) {{
{body}
}}
CASADI_SYMBOL_EXPORT int {name}_checkout(void) {{ return 0; }}
CASADI_SYMBOL_EXPORT void {name}_release(int mem) {{ }}
CASADI_SYMBOL_EXPORT void {name}_incref(void) {{ }}
CASADI_SYMBOL_EXPORT void {name}_decref(void) {{ }}
CASADI_SYMBOL_EXPORT casadi_int {name}_n_in(void) {{ return {n_in}; }}
CASADI_SYMBOL_EXPORT casadi_int {name}_n_out(void) {{ return {n_out}; }}
CASADI_SYMBOL_EXPORT casadi_real {name}_default_in(casadi_int i) {{ return 0; }}
CASADI_SYMBOL_EXPORT const char* {name}_name_in(casadi_int i) {{
  static const char* names[{n_in}] = {{{in_names}}};
  return i >= 0 && i < {n_in} ? names[i] : 0;
}}
CASADI_SYMBOL_EXPORT const char* {name}_name_out(casadi_int i) {{
  static const char* names[{n_out}] = {{{out_names}}};
  return i >= 0 && i < {n_out} ? names[i] : 0;
}}
CASADI_SYMBOL_EXPORT const casadi_int* {name}_sparsity_in(casadi_int i) {{
  static const casadi_int* sp[{n_in}] = {{{in_sparsity}}};
  return i >= 0 && i < {n_in} ? sp[i] : 0;
}}
CASADI_SYMBOL_EXPORT const casadi_int* {name}_sparsity_out(casadi_int i) {{
  static const casadi_int* sp[{n_out}] = {{{out_sparsity}}};
  return i >= 0 && i < {n_out} ? sp[i] : 0;
}}
CASADI_SYMBOL_EXPORT int {name}_work(casadi_int *sz_arg, casadi_int* sz_res, casadi_int *sz_iw,
                                     casadi_int *sz_w) {{
  if (sz_arg) *sz_arg = {sz_arg};
  if (sz_res) *sz_res = {sz_res};
  if (sz_iw) *sz_iw = {sz_iw};
  if (sz_w) *sz_w = {sz_w};
  return 0;
}}
CASADI_SYMBOL_EXPORT int {name}_work_bytes(casadi_int *sz_arg, casadi_int* sz_res,
                                           casadi_int *sz_iw, casadi_int *sz_w) {{
  if (sz_arg) *sz_arg = {sz_arg}*sizeof(const casadi_real*);
  if (sz_res) *sz_res = {sz_res}*sizeof(casadi_real*);
  if (sz_iw) *sz_iw = {sz_iw}*sizeof(casadi_int);
  if (sz_w) *sz_w = {sz_w}*sizeof(casadi_real);
  return 0;
}}
"""

#: The inputs every run takes, with their sparsity arrays (the times' one is per function).
_RUN_INPUTS = [("x0", "admittance_rk4_s_x"), ("t", None), ("h", "admittance_rk4_s_h"),
               ("xd", "admittance_rk4_s_xd"), ("p", "admittance_rk4_s_p")]


def _external(name: str, body: str, inputs: Sequence[tuple[str, str]],
              outputs: Sequence[tuple[str, str]], sizes: dict[str, int]) -> str:
    """``body`` wrapped as the external function ``name``: its inputs and outputs as
    ``(label, sparsity array)`` pairs, its work sizes ``sz_arg``, ``sz_res``, ``sz_iw``,
    ``sz_w``."""
    def names(pairs):
        return ", ".join(f'"{label}"' for label, _ in pairs)

    def arrays(pairs):
        return ", ".join(sparsity for _, sparsity in pairs)

    return _EXTERNAL.format(name=name, body=body, n_in=len(inputs), n_out=len(outputs),
                            in_names=names(inputs), out_names=names(outputs),
                            in_sparsity=arrays(inputs), out_sparsity=arrays(outputs),
                            **sizes)


_KNOWN: bool | None = None


def native_wrappers_known() -> bool:
    """Whether this CasADi writes its exported wrappers the way :func:`static_name`
    reads them (checked once, on a one-line function)."""
    global _KNOWN
    if _KNOWN is None:
        import casadi as ca

        from .codegen import generate_source

        x = ca.SX.sym("x")
        _KNOWN = static_name(generate_source([ca.Function("probe", [x], [x])], "probe"),
                             "probe") is not None
    return _KNOWN


#: A digest of the C templates above, part of the library's cache key: an edited
#: template never loads a library built from the old one.
SOURCE_KEY = hashlib.sha256("".join([_RUN, _ROW, _ROW_BODY, _QUIET, _QUIET_BODY,
                                     _EXTERNAL, repr(_RUN_INPUTS)]).encode()).hexdigest()[:16]


def quiet_run_source(rhs: str, nx: int, nxd: int, np_: int, rhs_work: Sequence[int],
                     lengths: Sequence[int], prefix: str = "rk4_quiet_") -> str:
    """C for the quiet runs ``prefix + str(k)`` of each length ``k`` in ``lengths``.

    Each is ``(x0[nx], t[1 x k], h, xd[nxd], p[np_]) -> x_k``, like
    :meth:`CompiledDiagram._quiet_function`.  ``rhs`` is the C name of the
    generated right-hand side ``(t, x, xd, p) -> dx`` (defined earlier in the
    same file; :func:`static_name`) and ``rhs_work`` its ``(sz_arg, sz_res,
    sz_iw, sz_w)``.  Append the text to the generated source.

    Examples
    --------
    >>> text = quiet_run_source("rhs", 3, 0, 0, (4, 1, 0, 10), (1, 4))
    >>> "rk4_quiet_4_work" in text and "admittance_rk4_run(arg, res, iw, w, 4)" in text
    True
    """
    sz_arg, sz_res, sz_iw, sz_w = (int(v) for v in rhs_work)
    sizes = {"sz_arg": 5 + sz_arg, "sz_res": 1 + sz_res, "sz_iw": sz_iw,
             "sz_w": 4 * int(nx) + sz_w}
    text = _RUN.format(nx=int(nx), nxd=int(nxd), np=int(np_), rhs=rhs)
    for k in (int(k) for k in lengths):
        inputs = [(label, sp or f"admittance_rk4_s_t{k}") for label, sp in _RUN_INPUTS]
        text += _QUIET.format(k=k) + _external(f"{prefix}{k}", _QUIET_BODY.format(k=k), inputs,
                                               [("x", "admittance_rk4_s_x")], sizes)
    return text


def row_source(rhs: str, outputs: str, nx: int, ny: int, rhs_work: Sequence[int],
               outputs_work: Sequence[int], max_steps: int, name: str = "rk4_row") -> str:
    """C for ``name``: ``(x0[nx], t[1 x max_steps], h, xd, p, n) -> (y0[ny], x_n)``.

    A logged row in one call: the outputs at ``(t[0], x0)`` (the generated
    ``outputs``, static name ``outputs``), then ``n`` (at most ``max_steps``)
    RK4 steps as :func:`quiet_run_source`'s, which it needs in the same file.
    ``rhs_work`` and ``outputs_work`` are the two functions' ``(sz_arg,
    sz_res, sz_iw, sz_w)``.

    Examples
    --------
    >>> "rk4_row_work" in row_source("f1", "f2", 3, 2, (4, 1, 0, 10), (4, 1, 0, 5), 16)
    True
    """
    r = [int(v) for v in rhs_work]
    o = [int(v) for v in outputs_work]
    sizes = {"sz_arg": 6 + max(r[0], o[0]), "sz_res": 2 + max(r[1], o[1]),
             "sz_iw": max(r[2], o[2]), "sz_w": max(4 * int(nx) + r[3], o[3])}
    inputs = [(label, sp or "admittance_rk4_s_trow") for label, sp in _RUN_INPUTS]
    inputs.append(("n", "admittance_rk4_s_h"))  # a number, as CasADi passes every input
    kmax = int(max_steps)
    return _ROW.format(ny=int(ny), kmax=kmax) + _external(
        name, _ROW_BODY.format(kmax=kmax, outputs=outputs), inputs,
        [("y0", "admittance_rk4_s_y"), ("x", "admittance_rk4_s_x")], sizes)
