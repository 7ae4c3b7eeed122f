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

Loading a library runs its code, so the cache is checked the way ssh checks
``~/.ssh`` and ccache its cache, before anything in it is used:

* **The cache folder** (symbolic links in its path resolved) must be owned
  by the current user (``os.getuid()``, root included: a folder or file
  owned by another uid is refused even when running as root) and not
  writable by its group or others (``mode & 0o022 == 0``); no folder above
  it may be writable by everyone without the sticky bit (``/tmp`` is fine).
  When this module creates the folder (and any folder above it) it makes
  it private (mode 0700).
* **A cached library and its digest file** must be regular files (not
  symbolic links: they are looked at with ``lstat`` and opened with
  ``O_NOFOLLOW``), owned by the current user and not writable by group or
  others.

Anything else raises :class:`CacheSecurityError` (a :class:`CompilerError`)
naming the path, the owner or mode found and the fix (``chmod go-w PATH``,
``rm PATH``, or ``ADMITTANCE_CACHE_DIR`` pointing at a folder you own).  The
low-level functions here raise it; ``simulate(..., backend="compiled",
jit=True)`` turns it, like any :class:`CompilerError`, into a
:class:`~admittance.diagrams.compiled.BackendWarning` carrying the same
message and runs in CasADi's virtual machine.

**Digests.**  When a library is installed in the cache its SHA-256 is
written beside it, in ``<library>.sha256`` (``sha256sum`` format, so
``sha256sum -c *.sha256`` run in the folder checks them all), and it is
checked before every load.  A library whose digest is missing (written by
an older version) or does not match (a truncated or damaged file, which
would crash the process with "Bus error" when loaded) is never loaded: it
is deleted and compiled again, after a :class:`CacheWarning` saying why.
Hashing costs under 1 ms per MB (0.15 ms for a 56 kB library whose cached
load takes 5 ms in all; 3.4 ms for 5 MB).

A library is compiled in a private build folder inside the cache and
renamed into place (its digest first), under an exclusive ``flock`` of the
cache folder that lookups take too; so two processes compiling the same
diagram at once, or an interrupted compile, cannot leave a half-written
library, or a library and a digest that do not belong together.  Installed
files are never writable by group or others, whatever the ``umask``.  A
cached library that does not load (copied from another machine) is
rebuilt, after a :class:`CacheWarning`; it is opened by its checked path
only (``casadi.external`` alone, given a path that does not load, goes on
to try the same name under other folders, the working directory among
them).  Without a C compiler nothing can be built or looked up (the key
includes the compiler command): the compiled backend then warns and runs in
CasADi's virtual machine.  Deleting the cache folder is always safe.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shlex
import shutil
import stat
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None  # type: ignore[assignment]

import casadi as ca

from admittance.blocks.errors import AdmittanceError

__all__ = [
    "LARGE_SOURCE",
    "NATIVE_FLAGS",
    "O3_SOURCE",
    "RUNTIME_OVERRIDES",
    "CacheSecurityError",
    "CacheWarning",
    "CompileInfo",
    "CompileWarning",
    "CompilerError",
    "cache_dir",
    "cached_library",
    "compile_functions",
    "cpu_identity",
    "find_compiler",
    "generate_source",
    "load_library",
]


class CompilerError(AdmittanceError, RuntimeError):
    """No C compiler was found, it failed on the generated code, or the cache cannot be used."""


class CacheSecurityError(CompilerError):
    """The cache folder, or a library or digest file in it, could run someone else's code.

    It is not owned by the current user, is writable by its group or others,
    or is a symbolic link (see the module's documentation).  The message names
    the path, what was found and the fix.
    """


class CacheWarning(UserWarning):
    """A cached library is not loaded but compiled again (the message says why)."""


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

#: ``flags="auto-O3"`` compiles at ``-O3`` up to this many characters, then as
#: ``"auto"`` does (the Panda's Fig. 2 matrix graph, 550 kB: 8.0 s at -O3).
O3_SOURCE = 2_000_000


def cpu_identity() -> str | None:
    """This machine's processor as ``/proc/cpuinfo`` describes it (vendor, family,
    model, feature flags), or ``None`` where there is no such file.

    A library compiled for the CPU it is built on (``-march=native``) is keyed
    by it, so a cache folder shared by several machines (a home directory on
    a cluster) never hands one CPU's library to another.
    """
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return None
    keys = ("vendor_id", "cpu family", "model", "model name", "flags",  # x86
            "CPU implementer", "CPU architecture", "CPU part", "Features")  # arm
    found: dict[str, str] = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key in keys and key not in found:
            found[key] = value.strip()
    return repr(sorted(found.items())) if found else None


#: What ``flags="auto-O3"`` adds to ``-O3`` where :func:`cpu_identity` is known:
#: the CPU's own instructions (AVX2 and the like), without fusing multiplies and
#: adds, so the results stay those of the separate operations CasADi wrote.
NATIVE_FLAGS = ("-march=native", "-ffp-contract=off")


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


_UNSAFE_MODE = 0o022  # group- or other-writable
_SET_ENV = ("point ADMITTANCE_CACHE_DIR at a folder you own, e.g. a new one (created with "
            "mode 0700): ADMITTANCE_CACHE_DIR=$HOME/.cache/admittance-jit; or run with "
            "jit=False")


def _user(uid: int) -> str:
    """``uid 1000 'alice'``, or ``uid 1000`` for a uid without a name."""
    try:
        import pwd

        return f"uid {uid} '{pwd.getpwuid(uid).pw_name}'"
    except (ImportError, KeyError):
        return f"uid {uid}"


def _refuse(what: str, path: Path, found: str, fix: str) -> CacheSecurityError:
    return CacheSecurityError(
        f"refusing to use the compiled-library cache: {what} {path} {found}, and loading a "
        f"library runs its code. {fix}")


def _check_private(path: Path, st: os.stat_result, what: str, *, folder: bool) -> None:
    """Raise :class:`CacheSecurityError` unless ``st`` (of ``path``) is owned by the
    current user and is not writable by its group or others."""
    if not hasattr(os, "getuid"):  # Windows: no POSIX owners or modes to check
        return
    uid, mode = os.getuid(), stat.S_IMODE(st.st_mode)
    if st.st_uid != uid:
        found = f"is owned by {_user(st.st_uid)}, not by you ({_user(uid)})"
        fix = (f"Fix: {_SET_ENV}." if folder else
               f"This module did not write it: remove it (rm {path}) and it is compiled "
               f"again.")
    elif mode & _UNSAFE_MODE:
        found = f"is writable by its group or others (mode {mode:04o})"
        fix = (f"Fix: chmod go-w {path}, or {_SET_ENV}." if folder
               else f"Fix: chmod go-w {path}, or remove it (rm {path}) and it is compiled "
                    f"again.")
    else:
        return
    raise _refuse(what, path, found, fix)


def _private_folder(folder: Path) -> Path:
    """``folder`` with its symbolic links resolved, created (mode 0700, and so are the
    folders above it that this creates) if missing.

    Raises :class:`CacheSecurityError` when a folder above it is writable by
    everyone without the sticky bit (anyone could swap the cache folder), and
    ``OSError`` when it cannot be created.
    """
    real = Path(os.path.realpath(folder))
    missing, path = [], real  # mkdir(parents=True) would make the parents 0777 & ~umask
    while not os.path.lexists(path):
        missing.append(path)
        path = path.parent
    for path in reversed(missing):
        path.mkdir(mode=0o700, exist_ok=True)
    if hasattr(os, "getuid"):
        for parent in real.parents:
            mode = os.stat(parent).st_mode
            if mode & stat.S_IWOTH and not mode & stat.S_ISVTX:
                raise _refuse("the folder", parent, f"above the cache folder {real} is "
                              f"writable by everyone without the sticky bit (mode "
                              f"{stat.S_IMODE(mode):04o}), so anyone can replace the cache "
                              f"folder", f"Fix: chmod o-w {parent}, or {_SET_ENV}.")
    return real


@contextmanager
def _locked(folder: Path) -> Iterator[None]:
    """Check the cache folder (owner and mode) and hold an exclusive lock on it.

    Lookups and installs take the lock, so a library and its digest are always
    seen together; on a file system without locks the body runs unlocked (a
    concurrent install may then cause a redundant rebuild, never a bad load).
    """
    if not hasattr(os, "getuid"):  # Windows: no owners, no flock
        yield
        return
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
    try:
        _check_private(folder, os.fstat(fd), "the cache folder", folder=True)
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX)
            except OSError:
                pass
        yield
    finally:
        os.close(fd)  # releases the lock


def _digest_path(library: Path) -> Path:
    return library.with_name(library.name + ".sha256")


def _open_private(path: Path, what: str) -> int | None:
    """A read-only descriptor of ``path`` if it exists, after checking that it is a
    regular file (not a symbolic link) owned by the current user and not writable
    by others; ``None`` when it does not exist."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    if stat.S_ISLNK(st.st_mode):
        raise _refuse(what, path, f"is a symbolic link (to {os.readlink(path)}), not a file "
                      f"this module wrote", f"Remove it (rm {path}) and it is compiled again.")
    if not stat.S_ISREG(st.st_mode):
        raise _refuse(what, path, "is not a regular file",
                      f"Remove it (rm -r {path}) and it is compiled again.")
    # O_NOFOLLOW: a symbolic link put there since the lstat is not followed
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise _refuse(what, path, "is not a regular file",
                          f"Remove it (rm -r {path}) and it is compiled again.")
        _check_private(path, st, what, folder=False)
    except BaseException:
        os.close(fd)
        raise
    return fd


def _sha256(fd: int) -> str:
    """The SHA-256 of the open file ``fd`` (which is closed)."""
    with os.fdopen(fd, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _cache_hit(library: Path) -> str | None:
    """``None`` when ``library`` is cached and matches its recorded digest; else why it
    is not used (``""`` when it is not there).  Call under :func:`_locked`.

    Raises :class:`CacheSecurityError` for a library or digest file that is a
    symbolic link, not a regular file, not owned by the current user or
    writable by others.
    """
    fd = _open_private(library, "the cached library")
    if fd is None:
        return ""
    try:
        sidecar = _open_private(_digest_path(library), "the digest file")
    except BaseException:
        os.close(fd)
        raise
    if sidecar is None:
        os.close(fd)
        return (f"has no recorded digest {_digest_path(library).name} (written by an older "
                f"version, or the digest was removed)")
    with os.fdopen(sidecar, "rb") as f:
        words = f.read(4096).split()
    recorded = words[0].decode("ascii", "replace").lower() if words else ""
    actual = _sha256(fd)
    if recorded != actual:
        return (f"does not match its recorded digest (SHA-256 {actual[:16]}..., recorded "
                f"{recorded[:16] or 'nothing'}...): the file is truncated or damaged, and "
                f"loading it could crash the process")
    return None


def _discard(library: Path) -> None:
    """Remove a cached library and its digest (the next lookup compiles it again)."""
    for path in (library, _digest_path(library)):
        path.unlink(missing_ok=True)


# CasADi's dense matrix product, as its code generator writes it (CasADi 3.6-3.7):
# every output entry is one chain of multiply-adds, each waiting on the last.
_MTIMES_HEAD = (
    "void casadi_mtimes_dense(const casadi_real* x, casadi_int nrow_x, casadi_int ncol_x,\n"
    "    const casadi_real* y, casadi_int ncol_y, casadi_real* z, casadi_int tr) {\n"
    "  casadi_int i, j, k;\n")
_MTIMES_DENSE = _MTIMES_HEAD + "  if (tr) {"

# The same function, but a row times a matrix (the RBF networks' outputs, z^T W) runs
# four of its dot products side by side.  Each is still summed from its own start
# value in the order k = 0, 1, ..., so every number is the same as CasADi's; only
# the CPU no longer waits on one addition before starting the next (on the 7-joint
# Fig. 2 loop these products were a sixth of the step).
_MTIMES_DENSE_ROWS = _MTIMES_HEAD + """  if (!tr && nrow_x == 1) {  /* admittance */
    const casadi_real *y0, *y1, *y2, *y3;
    casadi_real s0, s1, s2, s3, xk;
    for (i=0; i+4<=ncol_y; i+=4) {
      y0 = y + i*ncol_x; y1 = y0 + ncol_x; y2 = y1 + ncol_x; y3 = y2 + ncol_x;
      s0 = z[i]; s1 = z[i+1]; s2 = z[i+2]; s3 = z[i+3];
      for (k=0; k<ncol_x; ++k) {
        xk = x[k];
        s0 += xk * y0[k]; s1 += xk * y1[k]; s2 += xk * y2[k]; s3 += xk * y3[k];
      }
      z[i] = s0; z[i+1] = s1; z[i+2] = s2; z[i+3] = s3;
    }
    for (; i<ncol_y; ++i) {
      for (k=0; k<ncol_x; ++k) z[i] += x[k] * y[k + i*ncol_x];
    }
    return;
  }
  if (tr) {"""

#: A digest of the changes :func:`generate_source` makes to CasADi's output (part of
#: every cache key, so an edited override never loads a library built with the old one).
RUNTIME_OVERRIDES = hashlib.sha256(_MTIMES_DENSE_ROWS.encode()).hexdigest()[:16]


def generate_source(functions: Sequence[ca.Function], name: str) -> str:
    """One C file defining ``functions`` (and, once, every function they call).

    CasADi's dense matrix product is replaced by one that computes a row times
    a matrix four dot products at a time (see ``_MTIMES_DENSE_ROWS``: the same
    operations in the same order, so the same numbers; a test compares them
    bit for bit).  A CasADi whose product reads differently is left as it is.
    """
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for fn in functions:
        gen.add(fn)
    return gen.dump().replace(_MTIMES_DENSE, _MTIMES_DENSE_ROWS, 1)


def cached_library(key: str, source: Callable[[], str], name: str, *,
                   flags: Sequence[str] | str = ("-O1",), directory: Path | None = None
                   ) -> CompileInfo:
    """The shared library for ``key``, compiled from ``source()`` if the cache lacks it.

    ``flags="auto-O3"`` compiles a source of up to :data:`O3_SOURCE` at
    ``-O3`` (for code that is loops over vectors, which -O3 vectorizes), a
    larger one as ``"auto"`` does; where :func:`cpu_identity` is known it
    adds :data:`NATIVE_FLAGS` and keys the library by the CPU too (and
    compiles without them if the compiler refuses them).
    ``flags="auto"`` compiles at ``-O1``, or at ``-O0`` when the source is
    larger than :data:`LARGE_SOURCE` (gcc took 48 s at -O0 for the 9.4 MB of
    the Panda's Fig. 2 diagram, and had not finished after 14 minutes at
    -O1); the choice follows from the source, so the cache needs no more in
    its key.

    ``key`` must determine the source (the source itself, or what it is
    generated from deterministically); it is hashed with the compiler
    command and the CasADi version.  ``source`` is called only on a miss,
    so a hit costs neither code generation nor the graphs it needs.

    The cache folder, the library and its digest file are checked first
    (owner, mode, no symbolic links); a library whose recorded SHA-256 is
    missing or differs is deleted and compiled again, after a
    :class:`CacheWarning`.  The returned path has symbolic links resolved.

    Raises
    ------
    CacheSecurityError
        The cache folder, or a file in it, is not owned by the current user,
        is writable by others, or is a symbolic link.
    CompilerError
        No compiler, a failed compile, or a cache folder that cannot be written.
    """
    start = time.perf_counter()
    compiler = find_compiler()
    suffix = ".dylib" if sys.platform == "darwin" else ".so"
    # CasADi writes "casadi_copy(0, 0, 0+ i*0)" for an empty argument inside
    # a loop, an integer where a pointer is expected: a warning in gcc < 14,
    # an error in gcc >= 14 unless this diagnostic is switched off.
    auto = isinstance(flags, str)
    if auto and flags not in ("auto", "auto-O3"):
        raise ValueError("flags must be a sequence of compiler flags, 'auto' or 'auto-O3', "
                         f"got {flags!r}")
    command = [*compiler, "-shared", "-fPIC", "-Wno-int-conversion",
               *([f"<{flags}>"] if auto else flags)]
    cpu = cpu_identity() if flags == "auto-O3" or any(
        "native" in f for f in ([] if auto else flags)) else None
    native = flags == "auto-O3" and cpu is not None
    digest = hashlib.sha256("\0".join([ca.__version__, RUNTIME_OVERRIDES, *command, key,
                                        *([cpu] if cpu else [])]).encode()).hexdigest()
    requested = Path(directory) if directory is not None else cache_dir()
    try:
        folder = _private_folder(requested)
        library = folder / f"{name}_{digest[:24]}{suffix}"
        with _locked(folder):
            why = _cache_hit(library)
            if why is None:
                return CompileInfo(library, True, time.perf_counter() - start, 0)
            if why:
                warnings.warn(f"the cached library {library} {why}; it is deleted and "
                              f"compiled again", CacheWarning, stacklevel=3)
                _discard(library)
    except OSError as exc:  # a cache folder that cannot be created or read
        raise CompilerError(f"cannot compile the generated code with {' '.join(command)} into "
                            f"{requested}: {exc}") from exc
    text = source()
    if auto:
        o3 = flags == "auto-O3" and len(text) <= O3_SOURCE
        level = ["-O3", *(NATIVE_FLAGS if native else ())] if o3 else \
            ["-O0" if len(text) > LARGE_SOURCE else "-O1"]
        command = [*command[:-1], *level]
    if len(text) > LARGE_SOURCE:
        how = ("it is compiled at -O0, which takes about a minute where -O1 takes many "
               "(measured: 48 s against more than 14 minutes for 9.4 MB); the code then runs "
               "slower than at -O1, so the numeric backend may be as fast" if auto else
               f"compiling it with {' '.join(flags)} may take many minutes and gigabytes of "
               "memory (a 10.9 MB source took over 17 minutes at -O1; jit_flags='auto' "
               "compiles so large a source at -O0)")
        warnings.warn(f"the generated C code is {len(text) / 1e6:.1f} MB: {how}",
                      CompileWarning, stacklevel=3)
    try:
        _remove_stale_builds(folder)
        with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
            src = Path(tmp) / f"{name}.c"
            src.write_text(text)
            out = Path(tmp) / f"{name}{suffix}"
            proc = subprocess.run([*command, "-o", str(out), str(src)], capture_output=True,
                                  text=True, check=False)
            if proc.returncode != 0 and NATIVE_FLAGS[0] in command and auto:
                # a compiler that does not know -march=native (some clang on arm)
                command = [c for c in command if c not in NATIVE_FLAGS]
                proc = subprocess.run([*command, "-o", str(out), str(src)],
                                      capture_output=True, text=True, check=False)
            if proc.returncode != 0:
                raise CompilerError(f"{' '.join(command)} failed on the generated code "
                                    f"(exit {proc.returncode}): {proc.stderr.strip()[:2000]}")
            # whatever the umask, nothing installed is writable by group or others
            os.chmod(out, stat.S_IMODE(os.stat(out).st_mode) & ~_UNSAFE_MODE & 0o7777)
            fd = os.open(out, os.O_RDONLY)
            sidecar = Path(tmp) / "digest"
            sidecar.write_text(f"{_sha256(fd)}  {library.name}\n")
            os.chmod(sidecar, 0o644)
            with _locked(folder):  # the digest first: a reader sees no library or both
                os.replace(src, library.with_suffix(".c"))
                os.replace(sidecar, _digest_path(library))
                os.replace(out, library)  # atomic: a reader sees no library or a whole one
    except OSError as exc:  # a compiler that cannot run, a cache folder that cannot be written
        raise CompilerError(f"cannot compile the generated code with {' '.join(command)} into "
                            f"{folder}: {exc}") from exc
    return CompileInfo(library, False, time.perf_counter() - start, len(text))


def load_library(key: str, source: Callable[[], str], name: str, names: Sequence[str], *,
                 flags: Sequence[str] = ("-O1",), directory: Path | None = None
                 ) -> tuple[dict[str, ca.Function], CompileInfo]:
    """:func:`cached_library`, then the functions ``names`` loaded from it.

    Only a library that passed :func:`cached_library`'s checks (or was just
    compiled) is loaded.  A cached library that does not load (copied from
    another machine, a different libc) is deleted and compiled again once,
    after a :class:`CacheWarning`.

    Raises
    ------
    CacheSecurityError
        The cache cannot be trusted (see :func:`cached_library`); nothing is loaded.
    CompilerError
        No compiler, a failed compile, or a library that does not load.
    """
    while True:
        info = cached_library(key, source, name, flags=flags, directory=directory)
        try:
            # dlopen the checked path first: for a library that does not load,
            # casadi.external would go on to try the same name under other
            # folders (the working directory among them)
            ctypes.CDLL(str(info.library))
            return {n: ca.external(n, str(info.library)) for n in names}, info
        except (OSError, RuntimeError) as exc:
            if not info.cached:  # just compiled here, and still does not load
                raise CompilerError(f"the library {info.library} does not load: {exc}") from exc
            warnings.warn(f"the cached library {info.library} does not load ({exc}); it is "
                          f"deleted and compiled again", CacheWarning, stacklevel=2)
            try:
                with _locked(info.library.parent):
                    _discard(info.library)  # the next pass compiles it again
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
