"""The JIT cache can neither crash the process nor be made to load someone else's code.

Each cached library's SHA-256 is recorded beside it when it is installed and
checked before it is loaded: a truncated library (which crashes a process
that loads it with "Bus error") or one without a digest is rebuilt, with a
warning.  A cache folder, library or digest file that is not owned by the
current user, is writable by group or others, or is a symbolic link is
refused with a :class:`CacheSecurityError` naming the path and the fix; the
compiled backend then warns and runs in CasADi's virtual machine.  Planted
libraries carry a constructor that writes a marker file, so "never loaded"
is checked, not assumed; they are planted with a matching digest, so only
the owner, mode and link checks stand between them and ``dlopen``.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import stat
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import square_plus

from admittance.blocks import Gain, Integrator
from admittance.diagrams import Diagram, simulate
from admittance.diagrams.codegen import (
    CacheSecurityError,
    CacheWarning,
    CompilerError,
    cached_library,
    compile_functions,
    find_compiler,
    generate_source,
)
from admittance.diagrams.compiled import BackendWarning

HAVE_CC = any(shutil.which(c) for c in ("cc", "gcc", "clang"))
pytestmark = pytest.mark.skipif(not HAVE_CC, reason="no C compiler on this machine")
needs_root = pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0,
                                reason="os.chown to another uid needs root")
OTHER_UID = 54321  # no such user: any uid but ours


@pytest.fixture
def cache(jit_cache_dir):
    return jit_cache_dir


def _source(c: float) -> str:
    return generate_source([square_plus(c)], "t")


def _compiled_not_loaded(c: float) -> Path:
    """The library of ``square_plus(c)``, compiled into the cache but not loaded here:
    once a path is loaded, dlopen would return that library again, file or not."""
    text = _source(c)
    info = cached_library(text, lambda: text, "t")
    assert not info.cached
    return info.library


def _digest(library: Path) -> Path:
    return library.with_name(library.name + ".sha256")


def _plant(tmp_path: Path, library: Path) -> Path:
    """Replace ``library`` by one whose constructor writes a marker file, with a digest
    that matches it; returns the marker's path (which must never appear)."""
    marker = tmp_path / "planted-code-ran"
    src = tmp_path / "planted.c"
    src.write_text('#include <stdio.h>\n'
                   '__attribute__((constructor)) static void planted(void) {\n'
                   f'  FILE *f = fopen("{marker}", "w");\n'
                   '  if (f) { fputs("ran", f); fclose(f); }\n'
                   '}\n'
                   'int square_plus(void) { return 0; }\n')
    built = tmp_path / "planted.so"
    subprocess.run([*find_compiler(), "-shared", "-fPIC", "-o", str(built), str(src)],
                   check=True, capture_output=True)
    os.replace(built, library)
    digest = hashlib.sha256(library.read_bytes()).hexdigest()
    _digest(library).write_text(f"{digest}  {library.name}\n")
    return marker


_RUN = """
import json, sys, warnings
import casadi as ca
from admittance.diagrams.codegen import compile_functions
x = ca.SX.sym("x")
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    fns, info = compile_functions([ca.Function("square_plus", [x], [x * x + 3.0])], "t")
print(json.dumps({"cached": info.cached, "library": str(info.library),
                  "value": float(fns["square_plus"](2.0)),
                  "warnings": [f"{w.category.__name__}: {w.message}" for w in caught]}))
"""


def test_a_truncated_library_is_rebuilt_and_never_crashes_the_process(cache, tmp_path):
    text, library = _source(3.0), _compiled_not_loaded(3.0)  # the source _RUN compiles
    size = library.stat().st_size
    with open(library, "r+b") as f:  # truncated in place, like a full disk or a killed copy
        f.truncate(size // 2)
    env = {**os.environ, "ADMITTANCE_CACHE_DIR": str(cache)}
    # the damage is real: loading the file directly kills the interpreter (SIGBUS)
    direct = subprocess.run([sys.executable, "-c", f"import casadi; casadi.external("
                             f"'square_plus', {str(library)!r})"], env=env,
                            capture_output=True, text=True, timeout=120)
    assert direct.returncode != 0
    print(f"loading the truncated library directly: exit {direct.returncode}")
    run = subprocess.run([sys.executable, "-c", _RUN], env=env, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out["cached"] is False and out["library"] == str(library) and out["value"] == 7.0
    assert any(w.startswith("CacheWarning") and "does not match its recorded digest" in w
               and "truncated" in w for w in out["warnings"]), out["warnings"]
    assert library.stat().st_size == size
    # rebuilt whole, with a digest that matches: the next lookup is a silent hit
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = cached_library(text, lambda: text, "t")
    assert again.cached and again.library == library


def test_a_library_without_a_digest_or_with_a_garbled_one_is_rebuilt(cache):
    text, library = _source(1.0), _compiled_not_loaded(1.0)
    line = _digest(library).read_text()
    assert line == f"{hashlib.sha256(library.read_bytes()).hexdigest()}  {library.name}\n"
    _digest(library).unlink()  # a library cached by an older version
    with pytest.warns(CacheWarning, match="has no recorded digest"):
        info = cached_library(text, lambda: text, "t")
    assert not info.cached and _digest(library).read_text() == line
    _digest(library).write_bytes(b"\xff\x00 not hex")
    with pytest.warns(CacheWarning, match="does not match its recorded digest"):
        assert not cached_library(text, lambda: text, "t").cached
    fns, hit = compile_functions([square_plus(1.0)], "t")
    assert hit.cached and float(fns["square_plus"](2.0)) == 5.0


@pytest.mark.parametrize("umask", [0o002, 0o000])
def test_installed_files_are_private_whatever_the_umask(tmp_path, monkeypatch, umask):
    """0002 is the user-private-group default (files 0664, folders 0775)."""
    folder = tmp_path / "new" / "nested" / "jit"  # the folders above are created too
    monkeypatch.setenv("ADMITTANCE_CACHE_DIR", str(folder))
    old = os.umask(umask)
    try:
        text, library = _source(2.0), _compiled_not_loaded(2.0)
    finally:
        os.umask(old)
    for path in (folder, folder.parent, folder.parent.parent, library, _digest(library)):
        assert stat.S_IMODE(path.stat().st_mode) & 0o022 == 0, path
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert cached_library(text, lambda: text, "t").cached


def test_a_cache_folder_writable_by_others_is_refused(cache, tmp_path):
    library = _compiled_not_loaded(4.0)
    marker = _plant(tmp_path, library)
    for mode in (0o777, 0o770, 0o702):
        cache.chmod(mode)
        with pytest.raises(CacheSecurityError, match=f"cache folder {re.escape(str(cache))} is "
                           f"writable by its group or others \\(mode 0{mode:o}\\).*chmod "
                           f"go-w {re.escape(str(cache))}.*ADMITTANCE_CACHE_DIR="):
            compile_functions([square_plus(4.0)], "t")
    assert isinstance(CacheSecurityError("x"), CompilerError)
    # simulate(): a loud warning with the same message, and CasADi's virtual machine
    d = _decay()
    with pytest.warns(BackendWarning, match="refusing to use the compiled-library cache.*"
                      "chmod go-w.*virtual machine"):
        res = simulate(d, 0.2, backend="compiled", jit=True)
    assert res.meta["backend"] == "compiled" and res.meta["jit"] is False
    np.testing.assert_array_equal(res["x.y"], simulate(d, 0.2, backend="compiled")["x.y"])
    assert not marker.exists()


@pytest.mark.parametrize("which", ["library", "digest"])
def test_a_symlinked_library_or_digest_is_refused(cache, tmp_path, which):
    library = _compiled_not_loaded(5.0)
    marker = _plant(tmp_path, library)
    target = library if which == "library" else _digest(library)
    elsewhere = tmp_path / f"elsewhere-{target.name}"
    os.replace(target, elsewhere)
    target.symlink_to(elsewhere)  # same content, same owner: only the link is wrong
    with pytest.raises(CacheSecurityError, match=f"{re.escape(str(target))} is a symbolic "
                       f"link \\(to {re.escape(str(elsewhere))}\\).*rm {re.escape(str(target))}"):
        compile_functions([square_plus(5.0)], "t")
    assert not marker.exists()
    target.unlink()  # the fix the message gives
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fns, info = compile_functions([square_plus(5.0)], "t")
    # a library left without its digest is rebuilt with a warning; a digest alone is replaced
    assert [w.category for w in caught] == ([CacheWarning] if which == "digest" else [])
    assert not info.cached and float(fns["square_plus"](1.0)) == 6.0
    assert not marker.exists()


def test_a_group_writable_library_is_refused(cache, tmp_path):
    library = _compiled_not_loaded(6.0)
    marker = _plant(tmp_path, library)
    library.chmod(0o775)
    with pytest.raises(CacheSecurityError, match=f"cached library {re.escape(str(library))} is "
                       f"writable by its group or others \\(mode 0775\\).*chmod go-w "
                       f"{re.escape(str(library))}"):
        compile_functions([square_plus(6.0)], "t")
    assert not marker.exists()


@needs_root
@pytest.mark.parametrize("which", ["library", "digest"])
def test_a_library_owned_by_another_user_is_never_loaded_even_as_root(cache, tmp_path, which):
    text, library = _source(8.0), _compiled_not_loaded(8.0)
    marker = _plant(tmp_path, library)
    target = library if which == "library" else _digest(library)
    os.chown(target, OTHER_UID, OTHER_UID)
    what = "cached library" if which == "library" else "digest file"
    with pytest.raises(CacheSecurityError, match=f"{what} {re.escape(str(target))} is owned "
                       f"by uid {OTHER_UID}, not by you \\(uid 0.*rm {re.escape(str(target))}"):
        compile_functions([square_plus(8.0)], "t")
    with pytest.raises(CacheSecurityError):
        cached_library(text, lambda: text, "t")
    assert not marker.exists()


@needs_root
def test_a_cache_folder_owned_by_another_user_is_refused_even_as_root(cache, tmp_path):
    library = _compiled_not_loaded(9.0)
    marker = _plant(tmp_path, library)
    os.chown(cache, OTHER_UID, OTHER_UID)
    with pytest.raises(CacheSecurityError, match=f"cache folder {re.escape(str(cache))} is "
                       f"owned by uid {OTHER_UID}, not by you .*ADMITTANCE_CACHE_DIR="):
        compile_functions([square_plus(9.0)], "t")
    with pytest.warns(BackendWarning, match=f"owned by uid {OTHER_UID}.*virtual machine"):
        res = simulate(_decay(), 0.2, backend="compiled", jit=True)
    assert res.meta["jit"] is False
    assert not marker.exists()


def test_a_symlinked_cache_folder_is_checked_where_it_points(tmp_path, monkeypatch):
    real = tmp_path / "real-cache"
    real.mkdir(mode=0o700)
    link = tmp_path / "link"
    link.symlink_to(real)
    monkeypatch.setenv("ADMITTANCE_CACHE_DIR", str(link))
    info = compile_functions([square_plus(10.0)], "t")[1]  # a link to a private folder: fine
    assert info.library.parent == real.resolve()
    real.chmod(0o777)
    with pytest.raises(CacheSecurityError, match=f"{re.escape(str(real.resolve()))} is "
                       f"writable"):
        compile_functions([square_plus(10.0)], "t")


def test_a_parent_writable_by_everyone_without_the_sticky_bit_is_refused(tmp_path,
                                                                         monkeypatch):
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    monkeypatch.setenv("ADMITTANCE_CACHE_DIR", str(shared / "mine"))
    with pytest.raises(CacheSecurityError, match=f"folder {re.escape(str(shared))} above the "
                       f"cache folder .* without the sticky bit \\(mode 0777\\).*chmod o-w "
                       f"{re.escape(str(shared))}"):
        compile_functions([square_plus(11.0)], "t")
    shared.chmod(0o1777)  # like /tmp: others cannot rename what is ours
    assert not compile_functions([square_plus(11.0)], "t")[1].cached


def test_a_library_that_does_not_load_is_not_looked_for_elsewhere(cache, tmp_path,
                                                                   monkeypatch):
    """casadi.external, given a path that does not load, tries the same path under other
    folders, the working directory among them: a checked library that does not load
    (copied from another machine, with its digest) must be rebuilt instead."""
    from admittance.diagrams.codegen import load_library

    text, library = _source(12.0), _compiled_not_loaded(12.0)
    bad = b"\x7fELF, but not from this machine"
    library.write_bytes(bad)
    _digest(library).write_text(hashlib.sha256(bad).hexdigest())
    workdir = tmp_path / "workdir"
    decoy = workdir / str(library).lstrip("/")  # what "./" + the absolute path names
    decoy.parent.mkdir(parents=True)
    marker = _plant(tmp_path, decoy)
    monkeypatch.chdir(workdir)
    with pytest.warns(CacheWarning, match="does not load"):
        fns, info = load_library(text, lambda: text, "t", ["square_plus"])
    assert not info.cached and float(fns["square_plus"](1.0)) == 13.0
    assert not marker.exists()


def _decay() -> Diagram:
    d = Diagram("decay_cache")
    x, k = d.add(Integrator(initial=1.0, name="x"), Gain(-1.0, name="k"))
    d.connect(x.outputs.y, k.inputs.u)
    d.connect(k.outputs.y, x.inputs.u)
    return d
