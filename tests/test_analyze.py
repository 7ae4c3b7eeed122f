"""``admittance analyze``: ARE comparison and stability report of a scenario, as text and JSON."""

import json

import control as ct
import numpy as np

from admittance.analysis.analyze import analyze, scenario_stability
from admittance.analysis.cli import main
from admittance.analysis.scenario import parse_scenario


def test_analyze_matches_python_control_on_another_environment():
    s = parse_scenario({"environment": {"damping": 0.05, "stiffness": [2.0, 0.5]},
                        "cost": {"Q": 3.0, "R": 2.0},
                        "learning": {"intervals": 20, "interval": 0.05}})
    (entry,) = analyze(s).entries
    cmp = entry.comparison
    for j, g in enumerate((2.0, 0.5)):
        A = np.array([[-g / 0.05, 0.0], [0.0, -1.0]])
        B = np.array([[-1.0 / 0.05], [0.0]])
        K, P, _ = ct.lqr(A, B, 3.0 * np.array([[1.0, -1.0], [-1.0, 1.0]]), [[2.0]])
        idx = [j, 2 + j]
        np.testing.assert_allclose(cmp.lqr.K[j, idx], np.asarray(K)[0], rtol=1e-9)
        np.testing.assert_allclose(cmp.lqr.P[np.ix_(idx, idx)], P, rtol=1e-9)
        print(f"joint {j + 1}: learned {entry.K[j, idx]}, python-control {np.asarray(K)[0]}")
    print(f"||K - K*|| = {cmp.K_error:.2e}, ARE residual {cmp.residual:.2e}")
    assert cmp.K_error < 1e-6 and cmp.P_error < 1e-6 and cmp.residual < 1e-6
    assert abs(cmp.excess_cost) < 1e-9
    assert entry.stability.stable


def test_stability_report_uses_the_scenarios_gains():
    s = parse_scenario({"inner_loop": {"K": 0.6}, "observer": {"bandwidth": 50.0}})
    rep = scenario_stability(s)
    # K - I/2 = 0.1 I; the observer's Butterworth poles at 50 rad/s
    assert abs(rep.K_minus_half_min - 0.1) < 1e-12
    assert abs(np.max(rep.observer.real) + 50.0 / np.sqrt(2.0)) < 1e-9


def test_analyze_command_prints_and_writes_json(tmp_path, capsys):
    path = tmp_path / "one.toml"
    path.write_text("[cost]\nQ = 1.0\n[learning]\nintervals = 20\ninterval = 0.05\n")
    out = tmp_path / "analysis.json"
    assert main(["analyze", "--scenario", str(path), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "K* (python-control lqr)" in text and "verdict: stable" in text
    data = json.loads(out.read_text())
    (entry,) = data["entries"]
    np.testing.assert_allclose(np.array(entry["are_comparison"]["K_star"])[0, [0, 2]],
                               [-0.414214, 0.702142], atol=5e-7)
    assert entry["are_comparison"]["K_error"] < 1e-6 and entry["stability"]["stable"]
    bad = tmp_path / "bad.toml"
    bad.write_text("[cost]\nR = 0\n")
    assert main(["analyze", "--scenario", str(bad)]) == 2
    assert "'cost.R'" in capsys.readouterr().err
