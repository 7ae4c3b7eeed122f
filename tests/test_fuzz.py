"""Fuzzing the inputs a user gives the toolbox (issue 12, item 7).

Scenario files, command-line options, wiring and result files are fed
random and damaged inputs (Hypothesis, derandomized: the same examples on
every run, so CI is reproducible).  Each must end in one of two ways:
success (a usable scenario, a finite result, a complete output, an exact
round trip) or a clear project error (an
:class:`~admittance.blocks.errors.AdmittanceError` subclass, a
:class:`ScenarioError` naming the key or the file, one line on stderr with
exit code 1 or 2) -- never another exception, never a traceback, never a
partial output file.

Nothing here runs a study: the command's studies and simulations are
replaced by stubs that record their call (option parsing and validation,
the output folder checks and the writing of outputs are the real ones), and
the diagrams simulate 0.05 s at dt = 0.01 s.
"""

from __future__ import annotations

import contextlib
import datetime
import io
import json
import math
import os
import re
import tempfile
import tomllib
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from admittance.analysis.cli import main
from admittance.analysis.scenario import (
    SCHEMA,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_scenario,
)
from admittance.blocks import (
    AdmittanceError,
    BlockError,
    Constant,
    Gain,
    Integrator,
    LinearSystem,
    Logger,
    Product,
    Saturation,
    Signal,
    SimulationError,
    Sine,
    Step,
    Sum,
    ZeroOrderHold,
)
from admittance.diagrams import Diagram, ResultFileError, SimulationResult, load_result, simulate

#: Every fuzz test: the same examples on every run (no database, no random seed), no
#: per-example deadline (a shared CI machine), health checks that flag slow or large
#: generation off (the examples are deliberately large and slow-ish).
#: ``ADMITTANCE_FUZZ_EXPLORE=N`` (not set in CI) runs N times as many fresh random
#: examples instead, to look for new bugs locally.
_EXPLORE = int(os.environ.get("ADMITTANCE_FUZZ_EXPLORE", "0") or 0)
FUZZ = settings(derandomize=not _EXPLORE, database=None, deadline=None, print_blob=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much])


def fuzz(max_examples: int) -> settings:
    """The settings of one fuzz test with ``max_examples`` examples."""
    return settings(FUZZ, max_examples=max_examples * max(1, _EXPLORE))


# =====================================================================================
# 1. Scenario files
# =====================================================================================
def _toml_string(text: str) -> str:
    out = []
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_value(value: Any) -> str:
    """``value`` as a TOML literal (the subset of Python values TOML has)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (datetime.date, datetime.time)):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_string(k)} = {toml_value(v)}"
                               for k, v in value.items()) + "}"
    raise TypeError(f"no TOML for {value!r}")


def toml_document(doc: dict[str, Any]) -> str:
    """A TOML file whose :func:`tomllib.loads` is ``doc`` (sections as tables)."""
    lines = [f"{_toml_string(k)} = {toml_value(v)}" for k, v in doc.items()
             if not isinstance(v, dict)]
    for section, table in doc.items():
        if isinstance(table, dict):
            lines.append(f"[{_toml_string(section)}]")
            lines += [f"{_toml_string(k)} = {toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


SPECIAL_FLOATS = [0.0, -0.0, -1.0, 1e-300, 5e-324, 1e300, 1.7976931348623157e308,
                  math.nan, math.inf, -math.inf]
# TOML integers are 64-bit; larger ones are test_huge_integers_are_a_scenario_error's
toml_scalars = st.one_of(
    st.booleans(),
    st.integers(-2**63, 2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(SPECIAL_FLOATS),
    st.text(max_size=8),
    st.dates(),
    st.times(),
)
toml_values = st.recursive(
    toml_scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner,
                                                                max_size=3),
    max_leaves=8)

numbers = st.one_of(st.floats(-10.0, 1000.0), st.integers(-3, 300), st.sampled_from(SPECIAL_FLOATS))


def plausible(default: Any) -> st.SearchStrategy:
    """Values of the key's own kind (near its default), so that many scenarios pass."""
    if isinstance(default, bool):
        return st.booleans()
    if isinstance(default, int):
        return st.just(default) | st.integers(-3, 120)
    if isinstance(default, float):
        return st.just(default) | numbers | st.lists(numbers, max_size=4)
    if isinstance(default, str):
        return st.sampled_from(["auto", "rk4", "adaptive", "numeric", "compiled", "rbf",
                                "computed_torque", "", default]) | st.floats(0.1, 20.0)
    if isinstance(default, list):
        return (st.just(default) | st.lists(numbers, max_size=4)
                | st.lists(st.floats(-3.0, 3.0), min_size=len(default), max_size=len(default)))
    raise TypeError(default)


def key_value(section: str, key: str) -> st.SearchStrategy:
    return st.one_of(plausible(SCHEMA[section][key].default), toml_values)


junk_names = st.text(min_size=0, max_size=10)


@st.composite
def scenario_documents(draw) -> dict[str, Any]:
    """A scenario as :func:`tomllib.loads` returns it: mostly real sections and keys with
    plausible or random values, sometimes unknown keys and sections, non-table sections."""
    doc: dict[str, Any] = {}
    for section in draw(st.lists(st.sampled_from(list(SCHEMA)), unique=True, max_size=4)):
        keys = draw(st.lists(st.sampled_from(list(SCHEMA[section])), unique=True, max_size=3))
        doc[section] = {k: draw(key_value(section, k)) for k in keys}
    mischief = draw(st.integers(0, 9))
    if mischief == 0:  # an unknown key in a known section
        section = draw(st.sampled_from(list(SCHEMA)))
        doc.setdefault(section, {})[draw(junk_names)] = draw(toml_values)
    elif mischief == 1:  # an unknown section, maybe with a table
        doc[draw(junk_names)] = draw(toml_values | st.dictionaries(junk_names, toml_values,
                                                                   max_size=2))
    elif mischief == 2:  # a known section that is not a table
        doc[draw(st.sampled_from(list(SCHEMA)))] = draw(toml_scalars | st.lists(toml_scalars))
    return doc


def _strip_index(name: str) -> str:
    return re.sub(r"(\[\d+\])+$", "", name)


def names_a_key(err: ScenarioError, doc: Any) -> bool:
    """Whether the error's key is a key of ``doc`` or of the schema (with an index)."""
    key = err.key
    if not str(err).startswith(f"scenario key '{key}': "):
        return False
    if not isinstance(doc, dict):
        return key == "<top>"
    if key in doc:  # an unknown section, or a section that is not a table
        return True
    section, dot, name = key.partition(".")
    if section not in SCHEMA or not dot:
        return False
    given_keys = doc.get(section, {})
    return (isinstance(given_keys, dict) and name in given_keys) or \
        _strip_index(name) in SCHEMA[section]


def check_valid_scenario(scenario: Scenario, doc: Any = None) -> None:
    """What a scenario that was accepted must be."""
    assert isinstance(scenario, Scenario)
    assert set(scenario.values) == set(SCHEMA)
    for section, spec in SCHEMA.items():
        assert set(scenario[section]) == set(spec)
        for value in scenario[section].values():
            for v in value if isinstance(value, list) else [value]:
                if isinstance(v, float):
                    assert math.isfinite(v), (section, value)
    if isinstance(doc, dict):  # nothing unknown was accepted
        for section, table in doc.items():
            assert section in SCHEMA and isinstance(table, dict)
            assert set(table) <= set(SCHEMA[section])
    n = scenario.n_joints
    assert n >= 1 and len(scenario.get("desired.amplitude")) == n
    for key in ("masses", "lengths", "inertias", "q0"):
        assert len(scenario.get(f"robot.{key}")) == n
    assert scenario.q_list() and all(q > 0 for q in scenario.q_list())
    assert scenario.get("learning.K0")[0] != 0
    again = parse_scenario(scenario.as_dict(), source=scenario.source)  # idempotent
    assert again.values == scenario.values


def scenario_outcome(doc: Any, read) -> Scenario | None:
    """``read()``'s scenario (checked), or ``None`` after a ScenarioError naming a key."""
    try:
        scenario = read()
    except ScenarioError as exc:
        assert names_a_key(exc, doc), (exc.key, str(exc), doc)
        return None
    check_valid_scenario(scenario, doc)
    return scenario


non_mappings = st.one_of(st.none(), st.integers(), st.text(max_size=4),
                         st.lists(st.integers(), max_size=3), st.tuples(st.integers()))
python_values = st.one_of(toml_values, st.none(), st.tuples(st.floats(), st.floats()),
                          st.frozensets(st.integers(), max_size=2))


@st.composite
def scenario_dicts(draw) -> Any:
    """What a Python caller may pass to parse_scenario: documents, with Python values
    TOML does not have (None, tuples, sets), and sometimes no mapping at all."""
    kind = draw(st.integers(0, 19))
    if kind == 0:
        return draw(non_mappings)
    doc = draw(scenario_documents())
    if kind == 1 and doc:
        section = draw(st.sampled_from(sorted(doc)))
        if isinstance(doc[section], dict) and doc[section]:
            key = draw(st.sampled_from(sorted(doc[section])))
            doc[section][key] = draw(python_values)
    return doc


@fuzz(250)
@given(scenario_dicts())
def test_parse_scenario_returns_a_scenario_or_a_scenario_error_naming_the_key(data):
    scenario_outcome(data, lambda: parse_scenario(data))


def _write(folder: Path, name: str, content: str | bytes) -> Path:
    """``content`` written to ``folder / name`` as bytes or UTF-8 text."""
    path = folder / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return path


@fuzz(150)
@given(scenario_documents())
def test_scenario_files_load_or_raise_a_scenario_error_naming_the_key(doc):
    text = toml_document(doc)
    if not _has_nan(doc):
        assert tomllib.loads(text) == doc  # the file holds this document
    with tempfile.TemporaryDirectory() as folder:
        path = _write(Path(folder), "scenario.toml", text)
        scenario = scenario_outcome(doc, lambda: load_scenario(path))
        if scenario is not None:
            assert scenario.source == str(path)
            assert scenario.values == parse_scenario(doc).values


def _has_nan(value: Any) -> bool:
    if isinstance(value, float):
        return math.isnan(value)
    if isinstance(value, dict):
        return any(_has_nan(v) for v in value.values())
    if isinstance(value, list):
        return any(_has_nan(v) for v in value)
    return False


VALID_TEXT = toml_document({"environment": {"damping": 0.05, "stiffness": [2.0, 3.0]},
                            "cost": {"Q": [1.0, 2.0], "R": 0.5},
                            "solver": {"method": "rk4", "dt": 0.001}})
TOML_ALPHABET = '[]{}=,."\'#\n\t \\0123456789.eE+-_:nafinrtueTZ'


@st.composite
def damaged_toml(draw) -> str:
    """A valid scenario file with a few random edits (deletions, insertions, copies)."""
    text = draw(st.sampled_from([VALID_TEXT, toml_document(draw(scenario_documents()))]))
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(text)))
        j = draw(st.integers(i, min(len(text), i + 8)))
        edit = draw(st.sampled_from(["delete", "insert", "copy", "replace"]))
        if edit == "delete":
            text = text[:i] + text[j:]
        elif edit == "insert":
            text = text[:i] + draw(st.text(TOML_ALPHABET, min_size=1, max_size=6)) + text[i:]
        elif edit == "copy":
            text = text[:j] + text[i:j] + text[j:]
        else:
            text = text[:i] + draw(st.text(max_size=4)) + text[j:]
    return text


file_contents = st.one_of(
    damaged_toml(),
    st.text(max_size=60),  # any unicode, control characters included
    st.binary(max_size=80),  # junk bytes (NUL, invalid UTF-8, ...)
    st.binary(max_size=40).map(lambda b: b"\xef\xbb\xbf" + VALID_TEXT.encode() + b),
    st.sampled_from(["", "\n", "# only a comment\n", "[cost]\n", "[[cost]]\nR = 1\n",
                     "cost = 1\n", "[cost]\nR = 1\n[cost]\nR = 2\n", "[cost.R]\n",
                     "[environment]\nrest = []\n", "a.b.c.d = 1\n", '[cost]\n"Q" = nan\n',
                     "[cost]\nQ = [inf, -inf]\n", "[robot]\nq0 = [[1.0], [2.0]]\n"]),
)


@fuzz(150)
@given(file_contents)
def test_any_file_content_loads_or_raises_a_scenario_error(content):
    with tempfile.TemporaryDirectory() as folder:
        path = _write(Path(folder), "fuzzed.toml", content)
        try:
            scenario = load_scenario(path)
        except ScenarioError as exc:
            msg = str(exc)
            assert msg.startswith(f"scenario key '{exc.key}': ")
            assert (exc.key == "<file>" and str(path) in msg) or \
                exc.key.partition(".")[0] in SCHEMA or exc.key in _top_keys(path), msg
            return
        check_valid_scenario(scenario)
        assert scenario.source == str(path)


def _top_keys(path: Path) -> set[str]:
    return set(tomllib.loads(path.read_text(encoding="utf-8-sig")))


def test_files_that_are_not_scenarios_raise_a_scenario_error_naming_the_file(tmp_path):
    (tmp_path / "folder.toml").mkdir()
    (tmp_path / "file").write_text("[cost]\nR = 1\n")
    (tmp_path / "empty.toml").touch()
    loop = tmp_path / "loop.toml"
    loop.symlink_to(loop)
    cases = {
        tmp_path / "missing.toml": "no scenario file",
        tmp_path / "folder.toml": "is a folder",
        tmp_path / "no" / "such" / "folder.toml": "no scenario file",
        tmp_path / "file" / "inside.toml": "cannot be read",
        loop: "cannot be read",
        tmp_path / ("x" * 300 + ".toml"): "cannot be read",
    }
    for path, words in cases.items():
        with pytest.raises(ScenarioError) as info:
            load_scenario(path)
        assert info.value.key == "<file>" and str(path) in str(info.value)
        assert words in str(info.value), str(info.value)
    check_valid_scenario(load_scenario(tmp_path / "empty.toml"))  # every key is optional


@pytest.mark.parametrize("depth", [100, 2000, 50_000])
@pytest.mark.parametrize("template", ["[cost]\nR = {open}1{close}\n",
                                      "[cost]\nR = {open}{close}\n"])
def test_deeply_nested_arrays_are_a_scenario_error(tmp_path, depth, template):
    path = tmp_path / "deep.toml"
    path.write_text(template.format(open="[" * depth, close="]" * depth))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key in ("<file>", "cost.R")
    assert info.value.key == "cost.R" or str(path) in str(info.value)


@pytest.mark.parametrize("depth", [100, 5000])
def test_deeply_nested_tables_are_a_scenario_error(tmp_path, depth):
    path = tmp_path / "deep.toml"
    path.write_text("[cost]\nR" + ".x" * depth + " = 1\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key in ("<file>", "cost.R")


@pytest.mark.parametrize("text", ["[cost]\nR = 1" + "0" * 400 + "\n",
                                  "[inner_loop]\nq_centres = -1" + "0" * 400 + "\n",
                                  "[environment]\nrest = [0.3, 1" + "0" * 400 + "]\n"],
                         ids=["cost.R", "inner_loop.q_centres", "environment.rest[1]"])
def test_huge_integers_are_a_scenario_error(tmp_path, text):
    path = tmp_path / "huge.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match="must be finite|must be"):
        load_scenario(path)


def test_the_scenario_bounds_the_observer_bandwidth_as_the_block_does():
    from admittance.analysis.scenario import OBSERVER_BANDWIDTH_RANGE
    from admittance.blocks.observer import BANDWIDTH_RANGE

    assert OBSERVER_BANDWIDTH_RANGE == BANDWIDTH_RANGE
    for value in (1e9, 1e-12):
        with pytest.raises(ScenarioError, match="observer.bandwidth"):
            parse_scenario({"observer": {"bandwidth": value}, "solver": {"method": "adaptive"}})


def test_a_path_with_a_nul_byte_is_a_scenario_error(tmp_path):
    try:
        load_scenario(str(tmp_path / "a\0b.toml"))
    except ScenarioError:
        return
    raise AssertionError("loaded a scenario from a path with a NUL byte")


# -- admittance analyze --scenario FILE, in-process ------------------------------------------
class _FakeAnalysis:
    def __init__(self, scenario: Scenario):
        self.scenario = scenario

    def text(self) -> str:
        return f"analysis of {self.scenario.source}"

    def as_dict(self) -> dict[str, Any]:
        return {"source": self.scenario.source, "Q": self.scenario.q_list(),
                "nan": math.nan, "array": np.arange(3.0)}


def run_main(argv: list[str]) -> tuple[int, str, str]:
    """``main(argv)`` in-process: (exit code, stdout, stderr); SystemExit is an exit code."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
    return code, out.getvalue(), err.getvalue()


def assert_clean_exit(code: int, out: str, err: str, command: str | None = None) -> None:
    """Exit code 0, 1 or 2; no traceback; an error is one line naming the command (or,
    for an option argparse's main parser refuses, the program: ``admittance: ...``)."""
    assert code in (0, 1, 2), (code, out, err)
    assert "Traceback" not in out + err, err
    assert "internal error" not in err, err  # an unexpected exception: a bug
    if code != 0:
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        prefixes = [f"admittance {command}: "] if command else []
        if code == 2 or not command:
            prefixes.append("admittance: ")
        assert lines[0].startswith(tuple(prefixes)), err


@fuzz(40)
@given(st.one_of(scenario_documents().map(toml_document), file_contents))
def test_analyze_scenario_exits_0_or_2_with_one_line(content):
    calls: list[Scenario] = []

    def fake_analyze(scenario, **kwargs):
        calls.append(scenario)
        return _FakeAnalysis(scenario)

    with tempfile.TemporaryDirectory() as folder, pytest.MonkeyPatch.context() as mp:
        from admittance.analysis import analyze

        mp.setattr(analyze, "analyze", fake_analyze)
        mp.delenv("ADMITTANCE_DEBUG", raising=False)
        path = _write(Path(folder), "s.toml", content)
        out_json = Path(folder) / "out.json"
        code, out, err = run_main(["analyze", "--scenario", str(path), "--json", str(out_json)])
        assert_clean_exit(code, out, err, "analyze")
        try:
            expected = load_scenario(path)
        except ScenarioError:
            expected = None
        if expected is None:
            assert code == 2 and str(path) in err and calls == []
            assert not out_json.exists()
        else:
            assert code == 0 and err == "" and len(calls) == 1
            assert calls[0].values == expected.values
            assert json.loads(out_json.read_text())["source"] == str(path)
        assert sorted(p.name for p in Path(folder).iterdir()) == \
            sorted(["s.toml"] + (["out.json"] if code == 0 else []))


# =====================================================================================
# 2. Command-line options
# =====================================================================================
SCENARIO_KEYS = [f"{section}.{key}" for section, spec in SCHEMA.items() for key in spec]
NUMBER_TEXTS = ["nan", "NaN", "inf", "-inf", "-1", "0", "-0", "1e-3", "0.01", "0.05", "0.1",
                "1", "3", "1e999", "1e-400", "0x10", "1_0", " 2", "2 ", "", "ten", "\u0968",
                "1.5", "--", "-", "9" * 5000, "1e308", "4.9e-324"]
#: Paths relative to the sandbox (the current folder while a command runs): files and
#: folders that exist, that do not, paths through a file, the sandbox and its parent.
PATHS = ["file.txt", "dir", "dir/", "dir/sub", "empty", "new", "new/deeper", "file.txt/sub",
         "", ".", "..", "good.toml", "bad.toml", "dir/user.txt", "\u00fcn\u00efc\u00f6de",
         "-dash", "~/home_out", "~no_such_user_xyz/x", "a b", "new.npz", "out.json",
         "dir/out.json", "link_to_dir", "dangling"]
SET_VALUES = ["0.5,1", "1", "[1.0,2.0]", "[1.0, 2.0],[3.0, 4.0]", "numeric,compiled", '"x"',
              "nan", "inf", "", "=", "1,,2", "[", "]", "a b", "true,false", "0", "-1",
              "rk4", "1979-05-27", "{a = 1}", "[" * 3000, "1," + "[" * 3000, "1 # c",
              "\u00e9", "'lit'", "1e999", "9" * 5000]

number_text = st.one_of(st.sampled_from(NUMBER_TEXTS), st.floats().map(repr),
                        st.integers(-5, 5).map(str), st.text(max_size=4))
path_text = st.one_of(st.sampled_from(PATHS), st.text(st.characters(blacklist_characters="\0/",
                                                                    blacklist_categories=["Cs"]),
                                                      min_size=1, max_size=8))
set_text = st.builds(lambda key, eq, values: key + eq + values,
                     st.sampled_from(SCENARIO_KEYS) | st.sampled_from(["", "cost", "x.y", "cost.",
                                                                       " cost.R "]),
                     st.sampled_from(["=", "=", "=", ""]),
                     st.sampled_from(SET_VALUES) | st.text(max_size=6))

def _good_or_bad(good: list[str], bad: st.SearchStrategy) -> st.SearchStrategy:
    """Mostly a value the option takes (so that commands get as far as running), else any."""
    return st.integers(0, 9).flatmap(lambda i: st.sampled_from(good) if i < 6 else bad)


GOOD_OUT = ["new", "new/deeper", "empty", "dir", "\u00fcn\u00efc\u00f6de", "~/home_out",
            "link_to_dir", "a b"]
#: Each command's options and what their values are drawn from (None: a flag).
OPTIONS: dict[str, dict[str, Any]] = {
    "example": {"--out": _good_or_bad(GOOD_OUT, path_text),
                "--t-final": _good_or_bad(["0.05", "0.1", "1"], number_text),
                "--dt": _good_or_bad(["0.01", "1e-3", "0.001"], number_text)},
    "sweep": {"--set": _good_or_bad(["cost.R=1,2", "environment.stiffness=0.5,1",
                                     "solver.backend=numeric,compiled", "cost.Q=[1.0,2.0],3"],
                                    set_text),
              "--out": _good_or_bad(GOOD_OUT, path_text),
              "--workers": _good_or_bad(["1", "2"], number_text),
              "--scheduler": st.text(max_size=8)},
    "reproduce": {"--scenario": _good_or_bad(["good.toml"], path_text),
                  "--out": _good_or_bad(GOOD_OUT, path_text), "--quick": None,
                  "--backend": st.sampled_from(["numeric", "compiled", "gpu", ""]),
                  "--jit": None},
    "analyze": {"--scenario": _good_or_bad(["good.toml"], path_text),
                "--json": _good_or_bad(["out.json", "new/out.json", "dir/out.json", "file.txt",
                                        "\u00e9.json"], path_text)},
}


@st.composite
def command_lines(draw) -> list[str]:
    """``admittance <command> [options]``: real options with random values, sometimes an
    option without its value, an unknown option or a stray argument (never --help or
    --debug, which print help or let the traceback through by design)."""
    commands = sorted(OPTIONS)
    command = draw(st.integers(0, 19).flatmap(
        lambda i: st.sampled_from(commands if i else ["", "nonsense", "-x", "Example"])))
    argv = [command]
    options = OPTIONS.get(command, {})
    for _ in range(draw(st.integers(0, 4))):
        junk = draw(st.integers(0, 19))
        if junk == 0 or not options:
            argv.append(draw(st.sampled_from(["--bogus", "-q", "--out=", "stray", "--t",
                                              "--scenario=good.toml", "--set=cost.R=1"])))
            continue
        name = draw(st.sampled_from(sorted(options)))
        argv.append(name)
        if options[name] is not None and draw(st.integers(0, 19)) > 0:  # sometimes missing
            argv.append(draw(options[name]))
    if command == "sweep" and "--set" not in argv and draw(st.integers(0, 3)):
        argv += ["--set", draw(OPTIONS["sweep"]["--set"])]
    if command == "example" and "--t-final" not in argv and draw(st.integers(0, 3)):
        argv += ["--t-final", "0.05"]  # a quick run to succeed with
    return argv


def _tree(folder: Path) -> dict[str, bytes | None]:
    """Every file (its bytes) and folder (None) under ``folder``, symlinks not followed."""
    tree: dict[str, bytes | None] = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs:
            tree[os.path.relpath(os.path.join(root, name), folder)] = None
        for name in files:
            path = os.path.join(root, name)
            tree[os.path.relpath(path, folder)] = (os.readlink(path).encode()
                                                   if os.path.islink(path)
                                                   else Path(path).read_bytes())
    return tree


def _sandbox(root: Path) -> Path:
    """A folder of the user's files for one command (its parent is ours too)."""
    box = root / "sandbox"
    (box / "dir").mkdir(parents=True)
    (box / "dir" / "user.txt").write_text("the user's notes")
    (box / "empty").mkdir()
    (box / "file.txt").write_text("a file, not a folder")
    (box / "good.toml").write_text("[cost]\nQ = 2.0\n")
    (box / "bad.toml").write_text("[cost]\nR = 0\n")
    (box / "link_to_dir").symlink_to("dir")
    (box / "dangling").symlink_to("nowhere")
    (root / "beside.txt").write_text("a file beside the sandbox")
    return box


def _tiny_result(n: int = 6) -> SimulationResult:
    t = np.linspace(0.0, 0.05, n)
    return SimulationResult(t, {name: np.column_stack([np.sin(t), np.cos(t)]) for name in
                                ("scope.q", "scope.q_d", "scope.tau", "scope.tau_ext")},
                            meta={"solver": "rk4"})


class _Stubs:
    """The studies and simulations the commands start, replaced by stubs that record their
    call and then do what ``outcome`` says: succeed (quickly), or fail with a project error
    or a file error (after writing part of a report, for ``reproduce``)."""

    def __init__(self, outcome: str):
        self.outcome = outcome
        self.calls: list[str] = []

    def _fail(self, what: str) -> None:
        if self.outcome == "simulation_error":
            raise SimulationError(f"{what}: non-finite value", time=0.01, block="robot")
        if self.outcome == "block_error":
            raise BlockError("gain must be finite", block="k")
        if self.outcome == "os_error":
            raise OSError(28, "No space left on device")

    def simulate(self, *args, **kwargs):
        self.calls.append("simulate")
        self._fail("simulate")
        return _tiny_result()

    def analyze(self, scenario, **kwargs):
        self.calls.append("analyze")
        self._fail("analyze")
        return _FakeAnalysis(scenario)

    def run_sweep(self, task, points, out, **kwargs):
        from admittance.analysis.sweep import SweepResult

        self.calls.append("run_sweep")
        self._fail("sweep")
        return SweepResult(computed=[str(i) for i in range(len(points))])

    def reproduce(self, scenario, **kwargs):
        from admittance.analysis.reproduce import ReproductionError

        self.calls.append("reproduce")
        if self.outcome == "simulation_error":
            raise ReproductionError("learning (Q = 1)",
                                    SimulationError("non-finite value", time=0.5))

        class Rep:
            def __init__(self):
                self.results = {
                    "learning": [{"Q": q, "adp": {"K_error": 1e-9, "P_error": 1e-9}}
                                 for q in scenario.q_list()],
                    "tracking": {"window": 1.0, "max_error_last_5s": [1e-3, 2e-3]}}
        return Rep()

    def write_report(self, rep, out, **kwargs):
        from admittance.analysis.report import ReportFolder

        self.calls.append("write_report")
        with ReportFolder(out, "reproduce") as folder:
            folder.write_json("results.json", rep.results)
            self._fail("write_report")  # a failure halfway through the report
            folder.write_text("report.html", "<html></html>")
        return out

    def install(self, mp: pytest.MonkeyPatch) -> None:
        from admittance.analysis import analyze, reproduce, sweep

        mp.setattr("admittance.diagrams.simulate", self.simulate)
        mp.setattr(analyze, "analyze", self.analyze)
        mp.setattr(sweep, "run_sweep", self.run_sweep)
        mp.setattr(reproduce, "reproduce", self.reproduce)
        mp.setattr(reproduce, "write_report", self.write_report)


def _output_of(argv: list[str]) -> str | None:
    """The value of the command's last --out or --json (what argparse keeps)."""
    value = None
    for i, arg in enumerate(argv[:-1]):
        if arg in ("--out", "--json"):
            value = argv[i + 1]
    return value


def check_command(argv: list[str], outcome: str) -> tuple[int, str]:
    """Run ``admittance argv`` in a sandbox with stubbed studies; check how it ended and
    what it left behind; its exit code and stderr."""
    stubs = _Stubs(outcome)
    with tempfile.TemporaryDirectory() as folder, pytest.MonkeyPatch.context() as mp:
        root = Path(folder).resolve()
        box = _sandbox(root)
        stubs.install(mp)
        mp.delenv("ADMITTANCE_DEBUG", raising=False)
        mp.setenv("HOME", str(box))
        mp.chdir(box)
        before = _tree(root)
        code, out, err = run_main(argv)
        after = _tree(root)
        command = argv[0] if argv[0] in OPTIONS else None
        assert_clean_exit(code, out, err, command)
        leftovers = [name for name in after if name not in before
                     and re.search(r"(^|/)\.[^/]*(\.tmp|\.old\.[0-9a-f]+|write-test\.[^/]*)$"
                                   r"|(^|/)\.[^/]*\.[a-z0-9_]{8}$", name)]
        assert not leftovers, leftovers  # temporaries are always removed
        changed = {name for name in set(before) | set(after)
                   if before.get(name, b"") != after.get(name, b"")}
        # a failed command leaves every file as it was (a folder it created may remain: a
        # report that fails while written leaves the parent folder --out named, empty)
        if code != 0:
            files_changed = {n for n in changed if before.get(n) is not None
                             or after.get(n) is not None}
            assert not files_changed, (argv, outcome, sorted(files_changed), err)
            if code == 2 and outcome != "block_error":  # wrong inputs: nothing computed
                assert stubs.calls == [], (argv, stubs.calls)
            return code, err
        assert outcome == "ok", (argv, outcome, stubs.calls)  # a failure is never hidden
        target = _output_of(argv)
        if command == "example":
            dest = (box / os.path.expanduser("admittance-example" if target is None
                                              else target)).resolve()
            assert stubs.calls == ["simulate"]
            assert {"example.png", "example.npz", ".admittance-output"} <= \
                {p.name for p in dest.iterdir()}
            back = load_result(dest / "example.npz")
            np.testing.assert_array_equal(back["scope.q"], _tiny_result()["scope.q"])
            inside = {str(p.relative_to(root)) for p in (dest / "example.png",
                                                         dest / "example.npz",
                                                         dest / ".admittance-output")}
            assert {n for n in changed if after.get(n) is not None} <= inside, changed
        elif command == "analyze":
            assert stubs.calls == ["analyze"]
            if target is not None:
                dest = (box / os.path.expanduser(target)).resolve()
                assert json.loads(dest.read_text())["Q"]
                assert {n for n in changed if after.get(n) is not None} == \
                    {str(dest.relative_to(root))}
            else:
                assert not changed
        elif command == "reproduce":
            assert stubs.calls == ["reproduce", "write_report"]
            dest = (box / os.path.expanduser("paper-reproduction" if target is None
                                              else target)).resolve()
            assert sorted(p.name for p in dest.iterdir()) == \
                [".admittance-output", "report.html", "results.json"]
        elif command == "sweep":
            assert stubs.calls == ["run_sweep"]
            assert not {n for n in changed if after.get(n) is not None}  # the stub wrote none
    return code, err


@fuzz(100)
@given(command_lines(), st.sampled_from(["ok", "ok", "simulation_error", "block_error",
                                         "os_error"]))
def test_random_command_lines_end_cleanly_and_never_leave_partial_files(argv, outcome):
    code, _ = check_command(argv, outcome)
    event(f"{argv[0] if argv[0] in OPTIONS else 'no command'}: exit code {code}")


@pytest.mark.parametrize("argv,words", [
    (["sweep", "--set", "cost.R=" + "[" * 5000], "nest lists or tables too deeply"),
    (["sweep", "--set", "cost.R=1," + "[" * 5000], "nest lists or tables too deeply"),
    (["sweep", "--set", "cost.R=" + "{a = " * 3000 + "1" + "}" * 3000],
     "nest lists or tables too deeply"),
    (["analyze", "--json", ""], "'' is not a file name"),
], ids=["deep-list", "deep-list-after-a-value", "deep-table", "empty-json"])
def test_option_values_found_by_fuzzing_are_refused_in_one_line(argv, words):
    """RecursionError escaped from --set (a traceback); --json '' was called a folder."""
    code, err = check_command(argv, "ok")
    assert code == 2 and words in err and err.startswith(f"admittance {argv[0]}: ")


# =====================================================================================
# 3. Wiring
# =====================================================================================
#: Shapes as a user may write them: scalars, vectors, matrices, and wrong ones.
SHAPES = [(), (), 1, 2, (2,), (1,), (3,), (2, 2), 0, -1, (0,), (2, -1)]
shapes = st.sampled_from(SHAPES)
names = st.one_of(st.none(), st.none(), st.sampled_from(["a", "b", "k", "x", "sub", "u"]),
                  st.sampled_from(["a.b", "1x", "", "ü", "x y"]))
small = st.floats(-3.0, 3.0, allow_nan=False)
values = st.integers(0, 11).flatmap(
    lambda i: small if i else st.sampled_from([0.0, 1e300, math.nan, math.inf, -math.inf]))


def _array(draw, shape, wrong: bool = True) -> Any:
    """A value of ``shape`` (or, if ``wrong``, sometimes a vector of another length) as
    nested lists or a scalar.  Never ragged (see test_wrong_block_arguments_are_a_project_error)."""
    try:
        size = int(np.prod(shape)) if shape != () else 1
        if size < 0 or size > 16:
            raise ValueError
        arr = np.array([draw(values) for _ in range(size)]).reshape(shape)
    except (ValueError, TypeError):
        return draw(values)
    if wrong and draw(st.integers(0, 9)) == 0:  # a vector of another length
        return draw(st.lists(values, max_size=3))
    return arr.tolist() if arr.ndim else float(arr)


def _signal_function(kind: str):
    def function(t):
        if kind == "ramp":
            return t
        if kind == "nan_later":
            return math.nan if t > 0.02 else 1.0
        if kind == "raises":
            raise ZeroDivisionError("division by zero in a user's function")
        if kind == "wrong_shape":
            return [t, t, t]
        if kind == "text":
            return "not a number"
        return None
    return function


@st.composite
def blocks(draw, depth: int = 0) -> Any:
    """A library block (or a subdiagram) with random, sometimes wrong, arguments; the
    constructor may refuse them (a BlockError is what it must raise then)."""
    kind = draw(st.sampled_from(["Constant", "Step", "Sine", "Gain", "Sum", "Product",
                                 "Integrator", "Saturation", "Logger", "LinearSystem",
                                 "ZeroOrderHold", "Signal"] + (["Diagram"] if depth < 2 else [])))
    name = draw(names)
    shape = draw(shapes)
    if kind == "Diagram":
        return ("Diagram", name, draw(st.lists(blocks(depth + 1), max_size=3)),
                draw(st.lists(st.tuples(st.integers(0, 20), st.integers(0, 20)), max_size=3)),
                draw(st.integers(0, 2)), draw(st.integers(0, 2)))
    if kind == "Constant":
        args = ([_array(draw, shape)], {})
    # Step, Sine, Saturation: values that broadcast (the others are in
    # test_wrong_block_arguments_are_a_project_error)
    elif kind == "Step":
        args = ([draw(values), _array(draw, shape, False),
                 _array(draw, draw(st.sampled_from([(), shape])), False)], {})
    elif kind == "Sine":
        args = ([_array(draw, shape, False), _array(draw, draw(st.sampled_from([(), shape])),
                                                    False)], {})
    elif kind == "Gain":
        k_shape = draw(st.sampled_from([(), (2,), (2, 2), (3, 2), (1, 3)]))
        args = ([_array(draw, k_shape)], {"shape": draw(st.none() | shapes)})
    elif kind == "Sum":
        args = ([draw(st.text("+-", min_size=1, max_size=3) | st.sampled_from(["", "+x", "*"]))],
                {"shape": shape})
    elif kind == "Product":
        args = ([draw(st.text("*/", min_size=1, max_size=3) | st.sampled_from(["", "+"]))],
                {"shape": shape})
    elif kind == "Integrator":
        args = ([shape], {"initial": _array(draw, shape)})
    elif kind == "Saturation":
        limits = st.sampled_from([(), shape])
        args = ([_array(draw, draw(limits), False), _array(draw, draw(limits), False), shape],
                {})
    elif kind == "Logger":
        args = ([draw(st.dictionaries(st.sampled_from(["q", "u", "tau", "x1", "1x", "a.b"]),
                                      shapes, max_size=3) | shapes)], {})
    elif kind == "LinearSystem":
        n, m, p = (draw(st.integers(0, 3)) for _ in range(3))
        mats = [_array(draw, (n, n)), _array(draw, (n, m)), _array(draw, (p, n)),
                _array(draw, (p, m))]
        if draw(st.integers(0, 4)) == 0:  # a wrong one
            mats[draw(st.integers(0, 3))] = _array(draw, draw(shapes))
        args = (mats, {"initial": draw(st.none() | st.just(_array(draw, (n,))))})
    elif kind == "ZeroOrderHold":
        args = ([draw(st.sampled_from([0.01, 0.02, 0.005, 0.0, -0.01, math.nan, math.inf])),
                 shape], {"offset": draw(st.sampled_from([0.0, 0.003, -1.0, math.nan]))})
    else:  # Signal
        function = draw(st.sampled_from(["ramp", "nan_later", "raises", "wrong_shape", "text",
                                         "none"]))
        # without a shape the constructor calls the function once to find it, and lets the
        # function's own exception through (the user's code, the user's traceback)
        shape = draw(shapes if function == "raises" else st.none() | shapes)
        args = ([_signal_function(function)], {"shape": shape})
    return (kind, name, *args)


BLOCK_CLASSES = {"Constant": Constant, "Step": Step, "Sine": Sine, "Gain": Gain, "Sum": Sum,
                 "Product": Product, "Integrator": Integrator, "Saturation": Saturation,
                 "Logger": Logger, "LinearSystem": LinearSystem, "ZeroOrderHold": ZeroOrderHold,
                 "Signal": Signal}


def _all_ports(diagram: Diagram, direction: str) -> list[Any]:
    ports = []
    for block in diagram.blocks.values():
        table = block.outputs if direction == "output" else block.inputs
        ports += [table[name] for name in table]
    return ports


def _attempt(errors: list[str], action, *args, **kwargs) -> Any:
    """Run one user action: it succeeds or raises an AdmittanceError (recorded)."""
    try:
        return action(*args, **kwargs)
    except AdmittanceError as exc:
        errors.append(type(exc).__name__)
        assert str(exc), type(exc)  # every project error says something
        return None


def _succeeds(errors: list[str], action, *args, **kwargs) -> bool:
    """Run one user action; whether it succeeded (an AdmittanceError is recorded)."""
    before = len(errors)
    _attempt(errors, action, *args, **kwargs)
    return len(errors) == before


def make(spec: tuple, errors: list[str]) -> Any:
    """Build a block or subdiagram from its spec; None if its constructor refused it."""
    kind, name = spec[0], spec[1]
    if kind != "Diagram":
        args, kwargs = spec[2], spec[3]
        if name is not None:
            kwargs = {**kwargs, "name": name}
        return _attempt(errors, BLOCK_CLASSES[kind], *args, **kwargs)
    sub = _attempt(errors, Diagram, *([] if name is None else [name]))
    if sub is None:
        return None
    children, wires, n_in, n_out = spec[2], spec[3], spec[4], spec[5]
    for child in children:
        block = make(child, errors)
        if block is not None:
            _attempt(errors, sub.add, block)
    outs, ins = _all_ports(sub, "output"), _all_ports(sub, "input")
    for i, j in wires:
        if outs and ins:
            _attempt(errors, sub.connect, outs[i % len(outs)], ins[j % len(ins)])
    for k in range(n_in):
        if ins:
            _attempt(errors, sub.export_input, f"in{k}", ins[k % len(ins)])
    for k in range(n_out):
        if outs:
            _attempt(errors, sub.export_output, f"out{k}", outs[-1 - k % len(outs)])
    return sub


@st.composite
def wiring_plans(draw) -> dict[str, Any]:
    return {
        "blocks": draw(st.lists(blocks(), min_size=1, max_size=6)),
        # (output index, input index, how): a Port, a "block.port" string, or a typo
        "wires": draw(st.lists(st.tuples(st.integers(0, 40), st.integers(0, 40),
                                         st.sampled_from(["port", "port", "string", "typo",
                                                          "reversed", "foreign"])),
                               max_size=8)),
        "fixed": draw(st.lists(st.tuples(st.integers(0, 40), st.sampled_from(SHAPES[:8])),
                               max_size=2)),
        "self_add": draw(st.integers(0, 9)) == 0,
        "fill": draw(st.integers(0, 3)) > 0,  # give every input left open a fixed value
        "solver": draw(st.sampled_from(["rk4"] * 5 + ["adaptive"])),
    }


def build_and_simulate(plan: dict[str, Any]) -> tuple[Any, list[str]]:
    """Carry out a wiring plan; (the result or None, the names of the errors met)."""
    errors: list[str] = []
    d = Diagram("fuzzed")
    for spec in plan["blocks"]:
        block = make(spec, errors)
        if block is not None:
            _attempt(errors, d.add, block)
            if plan["self_add"] and isinstance(block, Diagram) and \
                    d.blocks.get(block.name) is block:
                assert not _succeeds(errors, block.add, d)  # a diagram inside itself
    if plan["self_add"]:
        assert not _succeeds(errors, d.add, d)
    outs, ins = _all_ports(d, "output"), _all_ports(d, "input")
    driven: list[Any] = []  # the inputs given a wire or a value
    for i, j, how in plan["wires"]:
        if not outs or not ins:
            break
        src, dst = outs[i % len(outs)], ins[j % len(ins)]
        if how == "string":
            ok = _succeeds(errors, d.connect, src.full_name, dst.full_name)
        elif how == "typo":
            ok = _succeeds(errors, d.connect, src.full_name + "x", "nope." + dst.name)
        elif how == "reversed":
            ok = _succeeds(errors, d.connect, dst, src)
        elif how == "foreign":
            ok = _succeeds(errors, d.connect, Integrator(name="stranger").outputs.y, dst)
        else:
            ok = _succeeds(errors, d.connect, src, dst)
        assert not ok or how in ("port", "string"), how  # a wrong wire is never accepted
        if ok:
            driven.append(dst)
    for j, shape in plan["fixed"]:
        if ins:
            value = np.ones(shape)
            if _succeeds(errors, d.fix_input, ins[j % len(ins)], value):
                driven.append(ins[j % len(ins)])
    if plan["fill"]:
        for port in ins:
            if not any(port is p for p in driven) and port.default is None:
                _attempt(errors, d.fix_input, port, np.full(port.shape, 0.5))
    built = _attempt(errors, d.build)
    if built is None:
        return None, errors
    kwargs = {"dt": 0.01} if plan["solver"] == "rk4" else {"max_step": 0.01}
    try:
        res = simulate(built, 0.05, solver=plan["solver"], **kwargs)
    except SimulationError as exc:  # it keeps what was computed, finite, and says when
        errors.append(type(exc).__name__)
        assert 0.0 <= exc.time <= 0.05 + 1e-12 and str(exc)
        if exc.result is not None:
            assert exc.result.meta.get("status") == "failed"
            if len(exc.result.t):
                check_result(exc.result, t_final=None, last_event=exc.time)
        return None, errors
    except AdmittanceError as exc:
        errors.append(type(exc).__name__)
        return None, errors
    for block in d.blocks.values():  # every output port is in the result, with its shape
        for port in block.outputs:
            signal = res[f"{block.name}.{port}"]
            assert signal.shape[1:] == block.outputs[port].shape, (block.name, port)
    return res, errors


def check_result(res: SimulationResult, t_final: float | None = 0.05,
                 last_event: float | None = None) -> None:
    """What a simulation gives (``t_final=None``: a partial result, whose updates may go on
    to ``last_event``, the time of the fault): finite values, one row per sample time."""
    assert isinstance(res, SimulationResult)
    n = len(res.t)
    assert res.t[0] == 0.0 and np.all(np.diff(res.t) > 0)
    if t_final is not None:
        assert n >= 2 and res.t[-1] == pytest.approx(t_final)
    for table in (res, res.states):
        for name in table:
            value = np.asarray(table[name])
            assert value.shape[0] == n, (name, value.shape, n)
            assert np.all(np.isfinite(value)), (name, value)
    for times in res.events.values():
        end = t_final if t_final is not None else max(res.t[-1], last_event or 0.0)
        assert np.all((times >= 0.0) & (times <= end + 1e-12)), (times, end)


@fuzz(300)
@given(wiring_plans())
def test_random_wiring_simulates_finitely_or_raises_a_project_error(plan):
    with np.errstate(all="ignore"):
        res, errors = build_and_simulate(plan)
    event(f"outcome: {'simulated' if res is not None else errors[-1]}")
    if res is not None:
        check_result(res)


RAGGED = [1.0, [2.0, 3.0]]
def _wired(**kwargs) -> Any:
    d = Diagram("d")
    d.add(Constant(1.0, name="c"), Gain(2.0, name="k"), Integrator(name="i"))
    d.connect("c.y", "k.u")
    d.connect("k.y", "i.u")
    return simulate(d, 0.05, dt=0.01, **kwargs)


def _fix(value: Any) -> None:
    d = Diagram("d")
    d.add(Integrator(name="i"))
    d.fix_input("i.u", value)


@pytest.mark.parametrize("make", [
    pytest.param(lambda: Constant(RAGGED), id="Constant-ragged"),
    pytest.param(lambda: Gain(RAGGED), id="Gain-ragged"),
    pytest.param(lambda: Step(0.0, after=RAGGED), id="Step-ragged"),
    pytest.param(lambda: Sine(amplitude=RAGGED), id="Sine-ragged"),
    pytest.param(lambda: Saturation(lower=RAGGED, shape=2), id="Saturation-ragged"),
    pytest.param(lambda: Integrator(2, initial=RAGGED), id="Integrator-initial-ragged"),
    pytest.param(lambda: LinearSystem([[0.0], [1.0, 2.0]], [[1.0], [1.0]], [[1.0, 0.0]],
                                      [[0.0]]), id="LinearSystem-ragged-A"),
    pytest.param(lambda: Step(0.0, after=[1.0, 2.0], before=[0.0, 0.0, 0.0]),
                 id="Step-after-before-do-not-broadcast"),
    pytest.param(lambda: Sine(amplitude=[1.0, 1.0], frequency=[1.0, 2.0, 3.0]),
                 id="Sine-amplitude-frequency-do-not-broadcast"),
    pytest.param(lambda: Saturation(lower=[-1.0, -1.0, -1.0], shape=2),
                 id="Saturation-lower-does-not-broadcast"),
    pytest.param(lambda: Saturation(upper=[1.0, 1.0, 1.0], shape=2),
                 id="Saturation-upper-does-not-broadcast"),
    pytest.param(lambda: Integrator(("a",)), id="shape-of-text"),
    pytest.param(lambda: Logger({"q": "x"}), id="Logger-shape-of-text"),
    pytest.param(lambda: Integrator((math.nan,)), id="shape-nan"),
    pytest.param(lambda: Integrator((math.inf,)), id="shape-inf"),
    pytest.param(lambda: Integrator((2.5,)), id="shape-not-whole"),
    pytest.param(lambda: Gain(1.0, shape="ab"), id="Gain-shape-of-text"),
    pytest.param(lambda: _fix(RAGGED), id="fix_input-ragged"),
    pytest.param(lambda: _fix("abc"), id="fix_input-text"),
    pytest.param(lambda: _wired(params={"k.k": "abc"}), id="params-text"),
    pytest.param(lambda: _wired(initial_state={"i": RAGGED}), id="initial_state-ragged"),
    pytest.param(lambda: _wired(params={3: 1.0}), id="params-key-not-text"),
])
def test_wrong_block_arguments_are_a_project_error(make):
    """Found by the wiring fuzz: each of these should be an AdmittanceError naming the block
    (or the port); the fuzz above keeps to the arguments that are already handled."""
    with pytest.raises(AdmittanceError):
        make()


def test_a_huge_declared_gain_shape_allocates_nothing():
    # found by the wiring fuzz: the broadcast shape was computed on np.empty(shape), 8 TB
    gain = Gain(1.0, shape=(10**6, 10**6))
    assert gain.inputs["u"].shape == gain.outputs["y"].shape == (10**6, 10**6)


# =====================================================================================
# 4. Result files
# =====================================================================================
from hypothesis.extra import numpy as hnp  # noqa: E402

signal_names = st.one_of(st.text(max_size=12),
                         st.sampled_from(["robot.q", "a.b.c", "sub.k.y", "\u00fc.\u00f1", "",
                                          " ", "signals_0", "index", "t", "\U0001f4a5.y",
                                          "x" * 200, "a\nb", '"quoted"', "back\\slash"]))
dtypes = st.sampled_from([np.float64, np.float32, np.int64, np.int8, np.uint8, np.bool_,
                          np.complex128])
extra_shapes = st.sampled_from([(), (), (1,), (2,), (2, 3), (0,)])
json_meta = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats() | st.text(max_size=6),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner,
                                                                max_size=3),
    max_leaves=10)


@st.composite
def results(draw) -> SimulationResult:
    """A valid SimulationResult of random length, signal names, shapes and dtypes."""
    n = draw(st.integers(0, 8))

    def table(min_size: int = 0) -> dict[str, np.ndarray]:
        names = draw(st.lists(signal_names, unique=True, min_size=min_size, max_size=4))
        return {name: draw(hnp.arrays(draw(dtypes), (n, *draw(extra_shapes)))) for name in names}

    t = draw(hnp.arrays(np.float64, (n,)))
    events = {name: draw(hnp.arrays(np.float64, draw(st.integers(0, 5))))
              for name in draw(st.lists(signal_names, unique=True, max_size=2))}
    meta = draw(st.dictionaries(st.text(max_size=6), json_meta, max_size=4))
    return SimulationResult(t, table(), table(), events, meta)


def assert_same_result(back: SimulationResult, res: SimulationResult) -> None:
    """Exactly equal: names in order, dtypes, shapes, values (NaN == NaN), metadata."""
    np.testing.assert_array_equal(back.t, res.t)
    assert back.t.dtype == res.t.dtype
    for got, want in ((back, res), (back.states, res.states), (back.events, res.events)):
        assert list(got) == list(want)
        for name in want:
            a, b = np.asarray(got[name]), np.asarray(want[name])
            assert a.dtype == b.dtype and a.shape == b.shape, (name, a.dtype, b.dtype)
            np.testing.assert_array_equal(a, b)
    # JSON text compares NaN, -0.0, 1 and 1.0 exactly as they were given
    assert json.dumps(back.meta) == json.dumps(res.meta)


file_names = st.one_of(
    st.text(st.characters(blacklist_characters="/\0", blacklist_categories=["Cs"]),
            min_size=1, max_size=30).filter(lambda s: s not in (".", "..")),
    st.sampled_from(["run", "run.v1", "run.", "\u00fcn\u00ef.c\u00f6d\u00e9", ".hidden",
                     "a.npz", "b.NPZ", "a.npz.npz", " ", "-", "x" * 200, "\U0001f4a5"]))


def _expected_file(name: str) -> str:
    path = Path(name)
    return name if path.suffix == ".npz" else \
        (path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")).name


@fuzz(100)
@given(results(), file_names)
def test_random_results_round_trip_exactly_under_any_file_name(res, name):
    with tempfile.TemporaryDirectory() as folder:
        path = res.save(Path(folder) / name)
        assert path.parent == Path(folder) and path.name == _expected_file(name)
        assert [p.name for p in Path(folder).iterdir()] == [path.name]  # no temporary left
        assert_same_result(load_result(path), res)


@pytest.mark.parametrize("name", ["x" * 240, "\u00fc" * 120], ids=["ascii", "utf8"])
def test_a_long_but_valid_file_name_can_be_saved(tmp_path, name):
    res = SimulationResult(np.arange(3.0), {"a.y": np.zeros(3)})
    path = res.save(tmp_path / name)
    assert path.name == name + ".npz" and len(path.name.encode()) == 244


def _damage(data: bytes, draw) -> bytes:
    """Truncate, flip, delete, insert, duplicate or splice in bytes of another archive."""
    data = bytearray(data)
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["truncate", "flip", "delete", "insert", "copy", "zero"]))
        i = draw(st.integers(0, max(0, len(data) - 1)))
        j = draw(st.integers(i, min(len(data), i + 64)))
        if kind == "truncate":
            data = data[:i]
        elif kind == "flip":
            data[i:j] = bytes(b ^ draw(st.integers(1, 255)) for b in data[i:j])
        elif kind == "delete":
            del data[i:j]
        elif kind == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=16))
        elif kind == "copy":
            data[j:j] = data[i:j]
        else:
            data[i:j] = bytes(j - i)
    return bytes(data)


def _genuine(res: SimulationResult) -> bytes:
    with tempfile.TemporaryDirectory() as folder:
        return res.save(Path(folder) / "run.npz").read_bytes()


def check_loaded_or_refused(path: Path) -> SimulationResult | None:
    """load_result(path): a consistent result, or a ResultFileError naming the file."""
    try:
        back = load_result(path)
    except ResultFileError as exc:
        assert exc.path == path and str(path) in str(exc) and exc.reason, exc
        return None
    n = len(back.t)
    assert back.t.ndim == 1
    for table in (back, back.states):
        for name in table:
            assert np.ndim(table[name]) >= 1 and np.shape(table[name])[0] == n
    for times in back.events.values():
        assert np.ndim(times) == 1
    assert isinstance(back.meta, dict)
    return back


@fuzz(100)
@given(results(), st.data())
def test_damaged_result_files_load_consistently_or_raise_result_file_error(res, data):
    damaged = _damage(_genuine(res), data.draw)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "damaged.npz"
        path.write_bytes(damaged)
        back = check_loaded_or_refused(path)
    event("loaded" if back is not None else "refused")


@fuzz(40)
@given(results(), results(), st.integers(0, 4000), st.integers(0, 4000))
def test_two_spliced_result_files_load_consistently_or_raise_result_file_error(a, b, i, j):
    first, second = _genuine(a), _genuine(b)
    spliced = first[:i % (len(first) + 1)] + second[j % (len(second) + 1):]
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "spliced.npz"
        path.write_bytes(spliced)
        check_loaded_or_refused(path)


def _rewrite_index(data: bytes, change) -> bytes:
    """The archive with its JSON index replaced by ``change(index)`` (bytes or an object)."""
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(data)) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            if info.filename == "index.npy":
                index = json.loads(np.load(io.BytesIO(src.read(info))).tobytes())
                new = change(index)
                raw = new if isinstance(new, bytes) else json.dumps(new).encode()
                buf = io.BytesIO()
                np.save(buf, np.frombuffer(raw, dtype=np.uint8))
                dst.writestr(info, buf.getvalue())
            else:
                dst.writestr(info, src.read(info))
    return out.getvalue()


@fuzz(80)
@given(results(), st.sampled_from(["format", "signals", "states", "events", "meta", "extra"]),
       json_meta)
def test_result_files_with_a_random_index_entry_load_or_raise_result_file_error(res, key,
                                                                                value):
    def change(index):
        index[key] = value
        return index

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "edited.npz"
        path.write_bytes(_rewrite_index(_genuine(res), change))
        back = check_loaded_or_refused(path)
        if key == "extra":  # an unknown entry is ignored
            assert back is not None
            assert_same_result(back, res)


@fuzz(40)
@given(results(), st.lists(st.tuples(st.sampled_from(["signals", "states", "events"]),
                                     signal_names, st.sampled_from(["t", "index", "signals_0",
                                                                    "states_0", "events_0",
                                                                    "missing", "../t", ""])),
                           min_size=1, max_size=3))
def test_an_index_pointing_at_the_wrong_entries_loads_or_raises_result_file_error(res, pairs):
    def change(index):
        for kind, name, entry in pairs:
            index[kind].append([name, entry])
        return index

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "pointing.npz"
        path.write_bytes(_rewrite_index(_genuine(res), change))
        check_loaded_or_refused(path)


@fuzz(100)
@given(wiring_plans())
def test_results_of_random_diagrams_round_trip_exactly(plan):
    with np.errstate(all="ignore"):
        res, _ = build_and_simulate(plan)
    if res is None:
        return
    with tempfile.TemporaryDirectory() as folder:
        path = res.save(Path(folder) / "sim.v1")
        assert path.name == "sim.v1.npz"
        back = load_result(path)
    assert_same_result(back, _meta_as_json(res))
    check_result(back)


def _meta_as_json(res: SimulationResult) -> SimulationResult:
    """``res`` with its metadata as a JSON round trip gives it back (tuples as lists)."""
    meta = json.loads(json.dumps(res.meta, default=lambda v: v.tolist()
                                 if hasattr(v, "tolist") else repr(v)))
    return SimulationResult(res.t, dict(res), res.states, res.events, meta)
