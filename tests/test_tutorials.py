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


README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_example_runs(tmp_path, monkeypatch):
    import re

    code = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert code, "README has no python example"
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code[0], "README.md", "exec"), namespace)
    plt.close("all")
    assert abs(namespace["result"]["plant.y"][-1] - 0.8) < 1e-6
    assert (tmp_path / "loop.npz").exists()


def test_ci_runs_exactly_the_readme_test_command():
    import re

    blocks = re.findall(r"```bash\n(.*?)```", README.read_text(), re.S)
    test_cmd = next(b.strip() for b in blocks if "pytest" in b)
    ci = (README.parent / ".ci" / "run").read_text()
    assert test_cmd in ci.splitlines(), f"{test_cmd!r} not a line of .ci/run"
