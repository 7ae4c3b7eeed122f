"""The paper page and its citations, the report's page, the command line's habits (issue 16).

* Every citation of the paper page (``docs/paper.rst, section N``,
  ``:doc:`/paper`, section N``, ``sections N-M``, ``§N``) in the code, the
  tests and the docs names a numbered section that exists, and nothing
  cites the internal design notes any more.
* The report: the paper's numbers as printed, shared explanations said
  once, the explanation column left-aligned, nothing wider than the page.
* ``admittance --version``, defaults in the help, ``-q``/``-v``.
"""

from __future__ import annotations

import re
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from admittance.analysis import reproduce_report as rr
from admittance.analysis.cli import main
from admittance.analysis.report import html_report, html_table

ROOT = Path(__file__).resolve().parents[1]
PAPER_PAGE = ROOT / "docs" / "paper.rst"

#: Files whose citations are not ours to edit yet (the tutorials' scripts); they must
#: still point at sections that exist once they are updated.
_CITATION = re.compile(
    r"(?:paper\.rst|:doc:`/paper`)\s*[,(]?\s*(?:sections?|sec\.|§)\s*"
    r"(\d+(?:\s*(?:-|\u2013|,|and)\s*\d+)*)", re.IGNORECASE)


def _sources() -> list[Path]:
    files = []
    for folder in ("blocks", "diagrams", "analysis", "tests", "docs"):
        for path in (ROOT / folder).rglob("*"):
            if path.suffix in (".py", ".rst") and "_build" not in path.parts:
                files.append(path)
    return files


def _sections() -> set[int]:
    text = PAPER_PAGE.read_text()
    numbers = set(int(n) for n in re.findall(r"^(\d+)\. \S.*\n-{3,}$", text, re.MULTILINE))
    labels = set(int(n) for n in re.findall(r"^\.\. _paper-section-(\d+):$", text, re.MULTILINE))
    assert numbers == labels, "every numbered section has its label paper-section-N"
    return numbers


def _numbers(group: str) -> list[int]:
    out: list[int] = []
    for part in re.split(r"\s*(?:,|and)\s*", group):
        ends = [int(x) for x in re.split(r"\s*[-\u2013]\s*", part) if x]
        out.extend(range(ends[0], ends[-1] + 1))
    return out


def test_the_paper_page_has_its_numbered_sections_and_is_in_the_guides():
    assert _sections() == set(range(1, 10))
    index = (ROOT / "docs" / "index.rst").read_text()
    guides = index[index.index(":caption: Guides"):]
    assert "\n   paper\n" in guides.split(".. toctree::")[0]
    text = PAPER_PAGE.read_text()
    for printed in ("-0.4142", "-1.4495", "0.0702", "0.2033", "-1.5374", "0.00904"):
        assert printed in text  # the reference numbers as the paper prints them
    assert ".. math::" in text


def test_every_citation_of_the_paper_page_has_a_target():
    sections = _sections()
    found = 0
    for path in _sources():
        if path == PAPER_PAGE:
            continue
        text = path.read_text(errors="replace")
        for match in _CITATION.finditer(text):
            found += 1
            for n in _numbers(match.group(1)):
                assert n in sections, f"{path.relative_to(ROOT)} cites section {n} of " \
                                      f"docs/paper.rst, which has no such section"
    assert found >= 30  # the code, tests and docs cite it


def test_nothing_cites_the_internal_design_notes():
    stale = []
    for path in _sources():
        rel = str(path.relative_to(ROOT))
        if path == Path(__file__).resolve():
            continue
        for i, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if re.search(r"design notes|\bnotes,? sections? \d", line):
                stale.append(f"{rel}:{i}: {line.strip()}")
    assert not stale, "cite docs/paper.rst instead:\n" + "\n".join(stale)


# -- the report -----------------------------------------------------------------------------

def _study(Q: float, t_end: float, t_switch: float | None) -> SimpleNamespace:
    """A learning study with just what comparison_rows reads (one joint, K = K*)."""
    from admittance.analysis.lqr import environment_lqr

    sol = environment_lqr(0.01, 1.0, -1.0, Q, 1.0)
    t = np.linspace(0.0, t_end, 241)  # 0.05 s apart
    learned = (t >= t_switch).astype(float) if t_switch is not None else 0 * t
    signals = {"environment.tau_ext": -0.02 * np.ones((t.size, 1)),
               "learner.learned": learned}
    result = type("R", (), {"t": t, "__getitem__": lambda self, k: signals[k]})()
    return SimpleNamespace(Q=Q, R=1.0, K=sol.K, P=sol.P, lqr=sol, result=result,
                           cost=lambda K: 0.05)


def test_the_comparison_shows_the_papers_numbers_as_printed_and_explains_once():
    rows = rr.comparison_rows(_study(5.0, 12.0, 10.5), 0.04)
    paper = {row[0]: row[1] for row in rows}
    assert paper["K*1 (LQR)"] == "-1.4495" and paper["K learned (ADP), K1"] == "-1.5374"
    assert paper["K*2 (LQR)"] == "0.2033" and paper["K learned (ADP), K2"] == "0.2063"
    assert "-0.0020" in paper["P* (LQR)"]  # four decimals, as eq. (72) prints them
    why = " ".join(row[4] for row in rows)
    for mark, text in rr.COMPARISON_NOTES:
        assert mark in why and text not in why  # referred to, said once under the tables
    torque = rows[-1][4]
    assert "has not switched yet" in torque and "10.5 s" in torque
    assert "exploration" in torque and "a = 0.04" in torque
    assert "transient of the switch" not in torque
    after = rr.comparison_rows(_study(5.0, 12.0, 5.0), 0.04)[-1][4]
    assert "switched at 5 s" in after and "exploration is off" in after


def test_tables_left_align_text_columns_and_the_page_never_scrolls_sideways():
    table = html_table(["quantity", "value", "why"], [["K1", 0.5, "long text"]], left=(2,))
    assert "<td class='text'>long text</td>" in table and "<td>0.5</td>" in table
    assert "<th class='text'>why</th>" in table and table.startswith("<div class='table'>")
    page = html_report("T", [("S", table + "<pre>wide</pre>")])
    assert "name='viewport'" in page
    assert "div.table { max-width: 100%; overflow-x: auto;" in page
    assert "pre { max-width: 100%; overflow-x: auto;" in page
    assert "figure img { max-width: 100%;" in page and "box-sizing: border-box" in page


# -- the command line -----------------------------------------------------------------------

def test_version_prints_the_installed_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"admittance {version('admittance')}"
    proc = subprocess.run([sys.executable, "-m", "admittance.analysis.cli", "--version"],
                          capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.strip() == f"admittance {version('admittance')}"


@pytest.mark.parametrize("command,default", [
    ("reproduce", "(default: paper-reproduction)"), ("example", "(default: 20.0)"),
    ("sweep", "(default: admittance-sweep)"), ("analyze", "(default: the paper's)")])
def test_help_shows_defaults_and_a_clean_description(capsys, command, default):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert default in text and "``" not in text and ":func:" not in text
    assert "-q, --quiet" in text and "-v, --verbose" in text


def test_top_level_help_is_clean(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    assert "--version" in text and "``" not in text and "Exit codes" in text
    assert "(default: 0)" not in text and "(default: False)" not in text


def test_quiet_and_verbose(tmp_path, capsys):
    args = ["example", "--t-final", "0.2"]
    assert main(["-q", *args, "--out", str(tmp_path / "q")]) == 0
    quiet = capsys.readouterr().out
    assert "max |q - q_d|" in quiet and "wrote" in quiet
    assert "simulated" not in quiet and "example diagram" not in quiet
    assert main([*args, "--out", str(tmp_path / "n")]) == 0
    assert "simulated" in capsys.readouterr().out
    assert main([*args, "-q", "--out", str(tmp_path / "q2")]) == 0  # after the command too
    assert "simulated" not in capsys.readouterr().out
