"""C code generation for the compiled backend, with an on-disk cache of the libraries.

:func:`compile_functions` writes CasADi functions to one C file
(:class:`casadi.CodeGenerator`), compiles it with the system C compiler into a
shared library and loads every function back with :func:`casadi.external`.
The library is stored under :func:`cache_dir`, named by a SHA-256 of a key,
the compiler command and the CasADi version; the key is the C source for
:func:`compile_functions`, and for the compiled backend the serialized
traced functions the source is generated from (:func:`load_library`), so a
cache hit costs no code generation.  The same diagram thus compiles once per
machine: a later process (or a later ``simulate`` call with other initial
states) loads the library in milliseconds.  The C source is kept beside
the library (``<name>_<hash>.c``) for inspection.

When this module creates the cache folder it makes it readable by its owner
only (mode 0700; a folder that already exists keeps its permissions).  Like
any compiled-code cache (numba's, CasADi's own), whoever can write to it can
make this process run code, so do not point ``ADMITTANCE_CACHE_DIR`` at a
shared folder.  A library is compiled under a temporary name and renamed
into place, so two processes compiling the same diagram at once, or an
interrupted compile, cannot leave a half-written library behind; a cached
library that does not load (copied from another machine) is rebuilt.
Without a C compiler nothing can be built or looked up (the key includes the
compiler command): the compiled backend then warns and runs in CasADi's
virtual machine.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from admittance.blocks.errors import AdmittanceError

__all__ = ["LARGE_SOURCE", "CompileInfo", "CompileWarning", "CompilerError", "cache_dir",
           "cached_library", "compile_functions", "find_compiler", "generate_source",
           "load_library"]


class CompilerError(AdmittanceError, RuntimeError):
    """No C compiler was found, or it failed on the generated code."""


@dataclass(frozen=True)
class CompileInfo:
    """What :func:`compile_functions` did: the library, and whether it came from the cache."""

    library: Path
    cached: bool
    seconds: float
    source_chars: int  # 0 when the library came from the cache unread


def cache_dir() -> Path:
    """Where compiled libraries are kept.

    ``$ADMITTANCE_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/admittance/jit``
    (``~/.cache/admittance/jit`` by default).  Deleting the folder is always
    safe: libraries are rebuilt on demand.
    """
    env = os.environ.get("ADMITTANCE_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "admittance" / "jit"


def find_compiler() -> list[str]:
    """The C compiler command: ``$CC`` if set, else the first of ``cc``, ``gcc``, ``clang``.

    Raises
    ------
    CompilerError
        When none is on ``PATH``.
    """
    env = os.environ.get("CC")
    if env:
        return shlex.split(env)
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return [path]
    raise CompilerError("no C compiler found (set CC, or install gcc or clang, e.g. "
                        "'apt-get install gcc'); use jit=False to run in CasADi's "
                        "virtual machine")


#: Sources above this many characters warn before compiling (gcc's time
#: grows faster than linearly with the size of one straight-line function:
#: 0.7 MB took 11 s at -O1, 10.9 MB more than 17 minutes).
LARGE_SOURCE = 4_000_000


class CompileWarning(UserWarning):
    """Compiling the generated code is likely to be slow."""


def _remove_stale_builds(folder: Path, max_age: float = 86400.0) -> None:
    """Delete build folders left by compiles that were killed (older than a day)."""
    now = time.time()
    for stale in folder.glob(".build-*"):
        try:
            if now - stale.stat().st_mtime > max_age:
                shutil.rmtree(stale, ignore_errors=True)
        except OSError:  # removed meanwhile by another process
            pass


def generate_source(functions: Sequence[ca.Function], name: str) -> str:
    """One C file defining ``functions`` (and, once, every function they call)."""
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for fn in functions:
        gen.add(fn)
    return gen.dump()


def cached_library(key: str, source: Callable[[], str], name: str, *,
                   flags: Sequence[str] = ("-O1",), directory: Path | None = None
                   ) -> CompileInfo:
    """The shared library for ``key``, compiled from ``source()`` if the cache lacks it.

    ``key`` must determine the source (the source itself, or what it is
    generated from deterministically); it is hashed with the compiler
    command and the CasADi version.  ``source`` is called only on a miss,
    so a hit costs neither code generation nor the graphs it needs.
    """
    start = time.perf_counter()
    compiler = find_compiler()
    suffix = ".dylib" if sys.platform == "darwin" else ".so"
    # CasADi writes "casadi_copy(0, 0, 0+ i*0)" for an empty argument inside
    # a loop, an integer where a pointer is expected: a warning in gcc < 14,
    # an error in gcc >= 14 unless this diagnostic is switched off.
    command = [*compiler, "-shared", "-fPIC", "-Wno-int-conversion", *flags]
    digest = hashlib.sha256("\0".join([ca.__version__, *command, key]).encode()).hexdigest()
    folder = Path(directory) if directory is not None else cache_dir()
    library = folder / f"{name}_{digest[:24]}{suffix}"
    if library.exists():
        return CompileInfo(library, True, time.perf_counter() - start, 0)
    text = source()
    if len(text) > LARGE_SOURCE:
        warnings.warn(f"the generated C code is {len(text) / 1e6:.1f} MB; compiling it may take "
                      f"many minutes and gigabytes of memory (a 10.9 MB source took over 17 "
                      f"minutes at -O1). For a graph this large, graph='MX' without jit is "
                      f"usually faster overall", CompileWarning, stacklevel=3)
    try:
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        _remove_stale_builds(folder)
        with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
            src = Path(tmp) / f"{name}.c"
            src.write_text(text)
            out = Path(tmp) / f"{name}{suffix}"
            proc = subprocess.run([*command, "-o", str(out), str(src)], capture_output=True,
                                  text=True, check=False)
            if proc.returncode != 0:
                raise CompilerError(f"{' '.join(command)} failed on the generated code "
                                    f"(exit {proc.returncode}): {proc.stderr.strip()[:2000]}")
            os.replace(src, library.with_suffix(".c"))
            os.replace(out, library)  # atomic: a reader sees no library or a whole one
    except OSError as exc:  # a compiler that cannot run, a cache folder that cannot be written
        raise CompilerError(f"cannot compile the generated code with {' '.join(command)} into "
                            f"{folder}: {exc}") from exc
    return CompileInfo(library, False, time.perf_counter() - start, len(text))


def load_library(key: str, source: Callable[[], str], name: str, names: Sequence[str], *,
                 flags: Sequence[str] = ("-O1",), directory: Path | None = None
                 ) -> tuple[dict[str, ca.Function], CompileInfo]:
    """:func:`cached_library`, then the functions ``names`` loaded from it.

    A cached library that does not load (copied from another machine, a
    different libc, a damaged file) is deleted and compiled again once.

    Raises
    ------
    CompilerError
        No compiler, a failed compile, or a library that does not load.
    """
    while True:
        info = cached_library(key, source, name, flags=flags, directory=directory)
        try:
            return {n: ca.external(n, str(info.library)) for n in names}, info
        except RuntimeError as exc:
            if not info.cached:  # just compiled here, and still does not load
                raise CompilerError(f"the library {info.library} does not load: {exc}") from exc
            try:
                info.library.unlink()  # the next pass compiles it again
            except OSError as err:
                raise CompilerError(f"the cached library {info.library} does not load "
                                    f"({exc}) and cannot be removed: {err}") from err


def compile_functions(functions: Sequence[ca.Function], name: str, *,
                      flags: Sequence[str] = ("-O1",), directory: Path | None = None
                      ) -> tuple[dict[str, ca.Function], CompileInfo]:
    """Compile CasADi functions to one shared library (cached) and load them.

    Parameters
    ----------
    functions
        The functions; their names must be distinct C identifiers.
        Functions they call are generated once.
    name
        Stem of the library's file name.
    flags
        Compiler flags (optimization level and the like).
    directory
        Cache folder; default :func:`cache_dir`.

    Returns
    -------
    dict
        ``{function name: casadi.external(...)}``, the same signatures.
    CompileInfo
        The library path, whether it was found in the cache, the seconds spent
        (generating, compiling and loading) and the size of the C source.

    Raises
    ------
    CompilerError
        No compiler, or the compiler failed (its message is included).

    Examples
    --------
    >>> import casadi as ca
    >>> x = ca.SX.sym("x")
    >>> f = ca.Function("square_plus_one", [x], [x * x + 1])
    >>> try:
    ...     fns, info = compile_functions([f], "example")
    ... except CompilerError:          # no C compiler on this machine
    ...     fns = {"square_plus_one": f}
    >>> float(fns["square_plus_one"](3.0))
    10.0
    """
    start = time.perf_counter()
    text = generate_source(functions, name)
    loaded, info = load_library(text, lambda: text, name, [fn.name() for fn in functions],
                                flags=flags, directory=directory)
    return loaded, CompileInfo(info.library, info.cached, time.perf_counter() - start,
                               len(text))
