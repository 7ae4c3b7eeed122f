"""Test configuration shared by the whole suite."""

import shutil

import matplotlib
import pytest

matplotlib.use("Agg")

# The suite must never "pass" by running nothing.  Pytest's exit code 5 (no
# tests collected) becomes a failure here instead of being hidden by the CI
# script, and a full run (no paths or -k given) that collects fewer tests than
# the suite has fails too: a lost test folder or a broken import shows up red.
MIN_TESTS_FULL_RUN = 100

#: Whether a C compiler is on this machine, and the mark of the tests that need one.
HAVE_CC = any(shutil.which(c) for c in ("cc", "gcc", "clang"))
needs_cc = pytest.mark.skipif(not HAVE_CC, reason="no C compiler on this machine")


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    config = session.config
    full_run = (config.args_source == pytest.Config.ArgsSource.TESTPATHS
                and not config.option.keyword and not config.option.markexpr)
    too_few = full_run and session.testscollected < MIN_TESTS_FULL_RUN
    if exitstatus == pytest.ExitCode.NO_TESTS_COLLECTED or too_few:
        config.get_terminal_writer().line(
            f"ERROR: {session.testscollected} tests collected; the full suite has at least "
            f"{MIN_TESTS_FULL_RUN}. Is the tests folder complete and importable?", red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.fixture
def jit_cache_dir(tmp_path, monkeypatch):
    """A private, empty JIT cache folder for one test (ADMITTANCE_CACHE_DIR)."""
    folder = tmp_path / "jit-cache"
    monkeypatch.setenv("ADMITTANCE_CACHE_DIR", str(folder))
    return folder


def square_plus(c: float):
    """A tiny CasADi function ``x -> x^2 + c`` that compiles in well under a second."""
    import casadi as ca

    x = ca.SX.sym("x")
    return ca.Function("square_plus", [x], [x * x + c])
