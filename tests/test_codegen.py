"""C code generation for the compiled backend: the on-disk cache, errors, and results.

The compiled backend's JIT writes the RK4 step and its step loops to one C
file, compiles it once per machine and loads it back.  These tests check that
the cache is keyed by the source (same source: no compile; other source: a
new library), that a failing or missing compiler gives a clear error and
leaves nothing half-written, and that the compiled library integrates a
diagram with discrete updates exactly as CasADi's virtual machine does.
The cache's digests, owner and mode checks are tested in test_jit_cache.py.
"""

from __future__ import annotations

import os
import stat
import warnings

import numpy as np
import pytest
from conftest import HAVE_CC, needs_cc, square_plus
from hypothesis import given, settings
from hypothesis import strategies as st

from admittance.blocks import Constant, Gain, Integrator, SampledFunction, Sum
from admittance.diagrams import Diagram, simulate
from admittance.diagrams.codegen import (
    CompilerError,
    cache_dir,
    compile_functions,
    find_compiler,
)
from admittance.diagrams.compiled import BackendWarning


@needs_cc
def test_the_library_is_compiled_once_per_source(jit_cache_dir):
    fns, first = compile_functions([square_plus(1.0)], "t")
    assert float(fns["square_plus"](3.0)) == 10.0
    assert not first.cached and first.library.parent == jit_cache_dir.resolve()
    again, second = compile_functions([square_plus(1.0)], "t")
    assert second.cached and second.library == first.library
    assert float(again["square_plus"](3.0)) == 10.0
    other, third = compile_functions([square_plus(2.0)], "t")  # another source
    assert not third.cached and third.library != first.library
    assert float(other["square_plus"](3.0)) == 11.0
    # the libraries, their sources and digests, no build folders left behind,
    # owner-only folder
    names = sorted(p.name for p in jit_cache_dir.iterdir())
    assert len(names) == 6 and all(n.endswith((".c", ".so", ".dylib", ".sha256"))
                                   for n in names)
    assert stat.S_IMODE(jit_cache_dir.stat().st_mode) & 0o077 == 0
    print(f"compile {first.seconds:.2f} s, from the cache {second.seconds * 1e3:.1f} ms")


def test_a_failing_compiler_is_reported_and_leaves_nothing(jit_cache_dir, tmp_path,
                                                           monkeypatch):
    fake = tmp_path / "badcc"
    fake.write_text("#!/bin/sh\necho 'badcc: error: out of cheese' >&2\nexit 3\n")
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    with pytest.raises(CompilerError, match="exit 3.*out of cheese"):
        compile_functions([square_plus(1.0)], "t")
    assert list(jit_cache_dir.iterdir()) == []


def test_no_compiler_gives_a_clear_error_and_the_vm_runs(monkeypatch, jit_cache_dir):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", "")
    with pytest.raises(CompilerError, match="no C compiler found"):
        find_compiler()
    d = _sampled_loop()
    with pytest.warns(BackendWarning, match="no C compiler found.*virtual machine"):
        res = simulate(d, 1.0, dt=1e-3, backend="compiled", jit=True)
    assert res.meta["backend"] == "compiled" and "library" not in res.meta
    ref = simulate(d, 1.0, dt=1e-3, backend="compiled")
    assert np.array_equal(res["plant.y"], ref["plant.y"])


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("ADMITTANCE_CACHE_DIR", str(tmp_path / "a"))
    assert cache_dir() == tmp_path / "a"
    monkeypatch.delenv("ADMITTANCE_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "admittance" / "jit"


def _sampled_loop() -> Diagram:
    """A first-order plant under a sampled integral controller (discrete state)."""
    d = Diagram("sampled_loop")
    ref = Constant(1.0, name="ref")
    err = Sum("+-", name="err")
    plant_in = Gain(2.0, name="k")
    plant = Integrator(name="plant")
    fb = Gain(0.5, name="leak")
    ctrl = SampledFunction(lambda t, e: 3.0 * e, {"e": ()}, (), period=0.01, name="ctrl")
    total = Sum("+-", name="total")
    d.add(ref, err, plant_in, plant, fb, ctrl, total)
    d.connect(ref.outputs.y, err.inputs.u0)
    d.connect(plant.outputs.y, err.inputs.u1)
    d.connect(err.outputs.y, ctrl.inputs.e)
    d.connect(ctrl.outputs.y, plant_in.inputs.u)
    d.connect(plant_in.outputs.y, total.inputs.u0)
    d.connect(plant.outputs.y, fb.inputs.u)
    d.connect(fb.outputs.y, total.inputs.u1)
    d.connect(total.outputs.y, plant.inputs.u)
    return d


@needs_cc
def test_the_compiled_library_integrates_like_the_virtual_machine(jit_cache_dir):
    d = _sampled_loop().build()
    vm = simulate(d, 2.0, dt=1e-3, backend="compiled")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no fallback allowed here
        jit = simulate(d, 2.0, dt=1e-3, backend="compiled", jit=True)
    assert jit.meta["library_cached"] is False and os.path.exists(jit.meta["library"])
    for key in vm:
        np.testing.assert_allclose(jit[key], vm[key], rtol=1e-12, atol=1e-13)
    num = simulate(d, 2.0, dt=1e-3)
    np.testing.assert_allclose(jit["plant.y"], num["plant.y"], rtol=1e-12, atol=1e-13)
    # a new built diagram (as in a new process) finds the library on disk
    again = simulate(_sampled_loop(), 2.0, dt=1e-3, backend="compiled", jit=True)
    assert again.meta["library_cached"] is True
    assert again.meta["library"] == jit.meta["library"]


@needs_cc
def test_a_compiled_batch_keeps_its_parameters_as_inputs(jit_cache_dir):
    from admittance.diagrams import simulate_batch

    d = Diagram("decay")
    x, k = d.add(Integrator(initial=1.0, name="x"), Gain(-1.0, name="k"))
    d.connect(x.outputs.y, k.inputs.u)
    d.connect(k.outputs.y, x.inputs.u)
    built = d.build()
    gains = [{"k.k": -1.0}, {"k.k": -2.0}, {"k.k": -0.5}]
    vm = simulate_batch(built, 1.0, params=gains)
    c = simulate_batch(built, 1.0, params=gains, jit=True)
    assert c[0].meta["jit"] and not c[0].meta["library_cached"]
    for a, b, g in zip(vm, c, gains):
        np.testing.assert_allclose(b["x.y"], a["x.y"], rtol=1e-13)
        # RK4 at 1 ms on exp(k t): relative error ~ (k h)^4 / 120
        assert abs(b["x.y"][-1] / np.exp(g["k.k"]) - 1) < 1e-12
    # other values, same library: the gains are inputs of the C code
    again = simulate_batch(built, 1.0, params=[{"k.k": -3.0}, {"k.k": -4.0}], jit=True)
    assert again[0].meta["library_cached"] and again[0].meta["library"] == c[0].meta["library"]
    assert abs(again[1]["x.y"][-1] / np.exp(-4.0) - 1) < 1e-10


@needs_cc
def test_a_large_source_warns_and_stale_build_folders_are_removed(jit_cache_dir, monkeypatch):
    import admittance.diagrams.codegen as cg

    jit_cache_dir.mkdir(parents=True)
    stale, fresh = jit_cache_dir / ".build-stale", jit_cache_dir / ".build-fresh"
    stale.mkdir()
    fresh.mkdir()  # a compile running now in another process: kept
    old = stale.stat().st_mtime - 2 * 86400
    os.utime(stale, (old, old))
    monkeypatch.setattr(cg, "LARGE_SOURCE", 10)
    with pytest.warns(cg.CompileWarning, match="may take many minutes.*jit_flags='auto'"):
        compile_functions([square_plus(5.0)], "t")
    assert not stale.exists() and fresh.exists()


def _spy_on_compiles(monkeypatch, refuse: str | None = None) -> list:
    """The compiler commands run from here on (a list that fills up); with ``refuse``,
    a command holding that flag fails as a compiler that does not know it would."""
    import subprocess

    import admittance.diagrams.codegen as cg

    ran = []
    real_run = subprocess.run

    def spy(command, *args, **kwargs):
        ran.append(command)
        if refuse is not None and refuse in command:
            return subprocess.CompletedProcess(command, 1, "", f"unknown {refuse}")
        return real_run(command, *args, **kwargs)

    monkeypatch.setattr(cg.subprocess, "run", spy)
    return ran


@needs_cc
def test_auto_flags_compile_a_large_source_at_O0_and_cache_it(jit_cache_dir, monkeypatch):
    """flags='auto': -O1 for an ordinary source, -O0 beyond LARGE_SOURCE (gcc's -O1 takes
    minutes on the multi-megabyte sources of 7-joint diagrams); the compiled command is
    what ran, and the same key is a cache hit whatever the size decided."""
    import admittance.diagrams.codegen as cg

    ran = _spy_on_compiles(monkeypatch)
    f = square_plus(5.0)
    source = lambda: cg.generate_source([f], "auto_small")  # noqa: E731
    info = cg.cached_library("small", source, "auto_small", flags="auto")
    assert "-O1" in ran[-1] and "-O0" not in ran[-1] and not info.cached
    monkeypatch.setattr(cg, "LARGE_SOURCE", 10)
    with pytest.warns(cg.CompileWarning, match="compiled at -O0"):
        big = cg.cached_library("large", source, "auto_large", flags="auto")
    assert "-O0" in ran[-1] and "-O1" not in ran[-1]
    n = len(ran)
    again = cg.cached_library("large", source, "auto_large", flags="auto")
    assert again.cached and again.library == big.library and len(ran) == n
    loaded, _ = cg.load_library("large", source, "auto_large", [f.name()], flags="auto")
    assert float(loaded[f.name()](-2.0)) == 9.0
    with pytest.raises(ValueError, match="'auto'"):
        cg.cached_library("x", source, "x", flags="-O2")


@needs_cc
def test_auto_O3_flags_follow_the_source_size(jit_cache_dir, monkeypatch):
    """flags='auto-O3' (the matrix graph's default): -O3 up to O3_SOURCE, then as 'auto'
    (-O1, and -O0 beyond LARGE_SOURCE); a key of its own, apart from 'auto'."""
    import admittance.diagrams.codegen as cg

    ran = _spy_on_compiles(monkeypatch)
    f = square_plus(7.0)
    source = lambda: cg.generate_source([f], "auto_o3")  # noqa: E731
    small = cg.cached_library("o3", source, "auto_o3", flags="auto-O3")
    assert "-O3" in ran[-1] and not small.cached
    native = cg.cpu_identity() is not None
    assert ("-march=native" in ran[-1]) == native  # the CPU's instructions where it is known
    other = cg.cached_library("o3", source, "auto_o3", flags="auto")
    assert other.library != small.library and "-O1" in ran[-1] and "-O3" not in ran[-1]
    monkeypatch.setattr(cg, "O3_SOURCE", 10)
    cg.cached_library("o3-mid", source, "auto_o3_mid", flags="auto-O3")
    assert "-O1" in ran[-1] and "-O3" not in ran[-1]
    monkeypatch.setattr(cg, "LARGE_SOURCE", 10)
    with pytest.warns(cg.CompileWarning, match="compiled at -O0"):
        cg.cached_library("o3-big", source, "auto_o3_big", flags="auto-O3")
    assert "-O0" in ran[-1] and "-O1" not in ran[-1]
    with pytest.raises(ValueError, match="'auto' or 'auto-O3'"):
        cg.cached_library("x", source, "x", flags="-O2")


@needs_cc
def test_native_libraries_are_keyed_by_the_cpu_and_fall_back(jit_cache_dir, monkeypatch):
    """'auto-O3' with a known CPU: another CPU gets a library of its own (never one built
    for different instructions); a compiler refusing -march=native still compiles."""
    import admittance.diagrams.codegen as cg

    monkeypatch.setattr(cg, "cpu_identity", lambda: "cpu A")
    f = square_plus(9.0)
    source = lambda: cg.generate_source([f], "native")  # noqa: E731
    a = cg.cached_library("native", source, "native", flags="auto-O3")
    assert cg.cached_library("native", source, "native", flags="auto-O3").cached
    monkeypatch.setattr(cg, "cpu_identity", lambda: "cpu B")
    b = cg.cached_library("native", source, "native", flags="auto-O3")
    assert b.library != a.library and not b.cached
    monkeypatch.setattr(cg, "cpu_identity", lambda: "cpu C")
    ran = _spy_on_compiles(monkeypatch, refuse="-march=native")
    loaded, _ = cg.load_library("native", source, "native", [f.name()], flags="auto-O3")
    assert "-march=native" in ran[0] and "-march=native" not in ran[-1] and "-O3" in ran[-1]
    assert float(loaded[f.name()](2.0)) == 13.0


def test_a_compiler_that_cannot_run_or_a_cache_that_cannot_be_written_falls_back(
        jit_cache_dir, tmp_path, monkeypatch):
    d = _sampled_loop().build()
    ref = simulate(d, 0.5, dt=1e-3, backend="compiled")
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.raises(CompilerError, match="no-such-cc"):
        compile_functions([square_plus(1.0)], "t")
    with pytest.warns(BackendWarning, match="virtual machine"):
        res = simulate(_sampled_loop(), 0.5, dt=1e-3, backend="compiled", jit=True)
    assert res.meta["jit"] is False and "library" not in res.meta  # what ran
    assert np.array_equal(res["plant.y"], ref["plant.y"])
    monkeypatch.delenv("CC")
    if HAVE_CC:
        (tmp_path / "a-file").write_text("")
        monkeypatch.setenv("ADMITTANCE_CACHE_DIR", str(tmp_path / "a-file" / "cache"))
        with pytest.raises(CompilerError, match="cannot compile"):
            compile_functions([square_plus(1.0)], "t")


@needs_cc
@pytest.mark.parametrize("with_digest", [True, False])
def test_a_cached_library_that_does_not_load_is_rebuilt(jit_cache_dir, with_digest):
    """A damaged library fails its digest; one that has a matching digest (copied from
    another machine with it) fails to load: either way it is compiled again."""
    import hashlib

    from admittance.diagrams.codegen import (
        CacheWarning,
        cached_library,
        generate_source,
        load_library,
    )

    fn = square_plus(7.0)
    text = generate_source([fn], "t")
    built = cached_library(text, lambda: text, "t")  # compiled, not loaded in this process
    damaged = built.library.with_suffix(".tmp")
    damaged.write_bytes(b"not a shared library")
    os.replace(damaged, built.library)
    if with_digest:
        built.library.with_name(built.library.name + ".sha256").write_text(
            hashlib.sha256(b"not a shared library").hexdigest())
    why = "does not load" if with_digest else "does not match its recorded digest"
    with pytest.warns(CacheWarning, match=f"(?s){why}.*compiled again"):
        fns, again = load_library(text, lambda: text, "t", ["square_plus"])
    assert not again.cached and again.library == built.library
    assert float(fns["square_plus"](1.0)) == 8.0


@needs_cc
def test_other_parameter_values_reuse_the_library(jit_cache_dir):
    """A sweep over a gain compiles once: the gain is an input of the C code."""
    runs = [simulate(_sampled_loop(), 1.0, dt=1e-3, params={"k.k": k}, backend="compiled",
                     jit=True) for k in (2.0, 3.0)]
    assert runs[0].meta["library"] == runs[1].meta["library"]
    assert runs[1].meta["library_cached"] is True
    for res, k in zip(runs, (2.0, 3.0)):
        num = simulate(_sampled_loop(), 1.0, dt=1e-3, params={"k.k": k})
        np.testing.assert_allclose(res["plant.y"], num["plant.y"], rtol=1e-12, atol=1e-13)
    assert not np.allclose(runs[0]["plant.y"], runs[1]["plant.y"])


# -- the generated source's faster row-times-matrix product --------------------------
# (ncol_x, ncol_y): one row of ncol_x numbers times an ncol_x x ncol_y matrix, with
# widths that are and are not multiples of the four dot products done at once
_PRODUCT_SHAPES = [(1, 1), (1, 5), (2, 3), (7, 4), (7, 9), (49, 49), (84, 13), (3, 0)]


@pytest.fixture(scope="module")
def product_functions(tmp_path_factory):
    """Row-times-matrix products, plain and accumulated (z0 + x y), compiled with the
    flags the matrix graphs get (-O3 and the native flags), and CasADi's own."""
    if not HAVE_CC:
        pytest.skip("no C compiler on this machine")
    import casadi as ca

    from admittance.diagrams.codegen import NATIVE_FLAGS

    fns = []
    for m, n in _PRODUCT_SHAPES:
        x, y, z = ca.MX.sym("x", 1, m), ca.MX.sym("y", m, n), ca.MX.sym("z", 1, n)
        fns.append(ca.Function(f"row_{m}_{n}", [x, y, z], [ca.mtimes(x, y), z + ca.mtimes(x, y)]))
    x, y = ca.MX.sym("x", 3, 4), ca.MX.sym("y", 4, 2)  # not a row: CasADi's loops
    fns.append(ca.Function("block_3_4_2", [x, y], [ca.mtimes(x, y), ca.mtimes(x.T, x)]))
    compiled, _ = compile_functions(fns, "products", flags=("-O3", *NATIVE_FLAGS),
                                    directory=tmp_path_factory.mktemp("jit"))
    return {f.name(): (f, compiled[f.name()]) for f in fns}


def test_the_generated_product_is_the_faster_one():
    import casadi as ca

    from admittance.diagrams.codegen import generate_source

    x, y = ca.MX.sym("x", 1, 5), ca.MX.sym("y", 5, 6)
    text = generate_source([ca.Function("f", [x, y], [ca.mtimes(x, y)])], "f")
    assert "if (!tr && nrow_x == 1) {  /* admittance */" in text  # this CasADi's text matched


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-3, 1.0, 1e8]),
       special=st.sampled_from([None, np.nan, np.inf, -np.inf]))
def test_the_faster_product_gives_casadis_numbers_bit_for_bit(product_functions, seed, scale,
                                                             special):
    rng = np.random.default_rng(seed)
    for name, (vm, c) in product_functions.items():
        args = [rng.normal(0.0, scale, vm.size_in(i)) for i in range(vm.n_in())]
        if special is not None and args[0].size:
            args[0].flat[rng.integers(args[0].size)] = special
        want = [np.array(v, dtype=float) for v in vm(*args)] if vm.n_out() > 1 else \
            [np.array(vm(*args), dtype=float)]
        got = [np.array(v, dtype=float) for v in c(*args)] if c.n_out() > 1 else \
            [np.array(c(*args), dtype=float)]
        for w, g in zip(want, got, strict=True):
            np.testing.assert_array_equal(g, w, err_msg=name)  # NaN where CasADi has NaN
