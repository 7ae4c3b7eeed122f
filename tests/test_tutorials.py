"""Every tutorial script under docs/tutorials runs, in a fresh folder, and checks itself."""

import runpy
from pathlib import Path

import matplotlib.pyplot as plt
import pytest

TUTORIALS = sorted((Path(__file__).resolve().parents[1] / "docs" / "tutorials").glob("*.py"))


def test_tutorials_exist():
    assert any(p.name == "first_diagram.py" for p in TUTORIALS)


@pytest.mark.parametrize("script", TUTORIALS, ids=[p.stem for p in TUTORIALS])
def test_tutorial_runs(script, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    before = set(tmp_path.iterdir())
    runpy.run_path(str(script), run_name="__main__")
    plt.close("all")
    written = set(tmp_path.iterdir()) - before
    assert any(p.suffix == ".png" and p.stat().st_size > 1000 for p in written), \
        f"{script.name} wrote no figure"
    rst = script.with_suffix(".rst")
    assert rst.exists(), f"{script.name} has no page {rst.name}"
    assert f"literalinclude:: {script.name}" in rst.read_text()
