"""Scenario files: read with tomllib, validated with errors that name the key."""

import pytest

from admittance.analysis.scenario import (
    ScenarioError,
    default_scenario,
    describe_schema,
    load_scenario,
    parse_scenario,
)


def test_default_is_the_papers_section_iv():
    s = default_scenario()
    assert s["environment"] == {"damping": 0.01, "stiffness": 1.0, "rest": [0.3, 0.0]}
    assert s["desired"] == {"amplitude": [0.2, 0.3], "decay": 1.0}
    assert s.q_list() == [1.0, 5.0] and s.get("cost.R") == 1.0
    assert s.get("robot.q0") == [2.6, -2.6] and s.n_joints == 2


def test_file_round_trip(tmp_path):
    path = tmp_path / "soft.toml"
    path.write_text('[environment]\ndamping = 0.05\nstiffness = [2.0, 3.0]\n'
                    '[cost]\nQ = 2\nR = 0.5\n')
    s = load_scenario(path)
    assert s.get("environment.damping") == 0.05
    assert s.get("environment.stiffness") == [2.0, 3.0]
    assert s.q_list() == [2.0] and s.source == str(path)


@pytest.mark.parametrize("data,key,words", [
    ({"environment": {"dampin": 0.1}}, "environment.dampin", "unknown key"),
    ({"enviroment": {}}, "enviroment", "unknown section"),
    ({"environment": {"damping": -0.01}}, "environment.damping", "must be > 0"),
    ({"environment": {"damping": 0.0}}, "environment.damping", "must be > 0"),
    ({"cost": {"R": 0}}, "cost.R", "must be > 0"),
    ({"cost": {"Q": [1.0, -5.0]}}, "cost.Q[1]", "must be > 0"),
    ({"desired": {"decay": 0.0}}, "desired.decay", "decays to rest"),
    ({"desired": {"decay": -1.0}}, "desired.decay", "decays to rest"),
    ({"desired": {"amplitude": [0.2]}}, "desired.amplitude", "must decay to the rest"),
    ({"environment": {"stiffness": [1.0, 2.0, 3.0]}}, "environment.stiffness", "2 joints"),
    ({"cost": {"R": "1"}}, "cost.R", "must be a number"),
    ({"cost": {"R": True}}, "cost.R", "must be a number"),
    ({"solver": {"method": "euler"}}, "solver.method", "one of"),
    ({"solver": {"backend": "gpu"}}, "solver.backend", "one of"),
    ({"solver": {"backend": "compiled", "method": "adaptive"}}, "solver.backend",
     "integrates with RK4"),
    ({"solver": {"jit": 1}}, "solver.jit", "true or false"),
    ({"solver": {"jit": True}}, "solver.jit", "solver.backend = 'compiled'"),
    ({"robot": {"masses": [2.0, 0.0]}}, "robot.masses[1]", "> 0"),
])
def test_invalid_scenarios_name_the_key(data, key, words):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    assert info.value.key == key
    assert f"'{key}'" in str(info.value) and words in str(info.value)


def test_bad_files(tmp_path):
    with pytest.raises(ScenarioError, match="no scenario file"):
        load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[cost\nR = 1")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)


def test_schema_is_documented():
    text = describe_schema()
    for key in ("[environment]", "damping", "[cost]", "Q = [1.0, 5.0]"):
        assert key in text


@pytest.mark.parametrize("section, key, value, match", [
    ("environment", "stiffness", 1e308, "environment.stiffness': must be <= 1e\\+09"),
    ("environment", "damping", 1e300, "environment.damping': must be <= 1e\\+09"),
    ("environment", "damping", 1e-300, "environment.damping': must be >= 1e-09"),
    ("cost", "R", 1e-300, "cost.R': must be >= 1e-09 .*singular"),
    ("cost", "Q", [1.0, 1e12], "cost.Q\\[1\\]': must be <= 1e\\+09"),
])
def test_coefficients_beyond_what_the_riccati_solvers_hold_are_refused(section, key, value,
                                                                        match):
    # found by the hostile-input audit: these reached the LQR as a raw ValueError, a rank
    # message or "R must be positive definite; its smallest eigenvalue is 1e-300"
    with pytest.raises(ScenarioError, match=match):
        parse_scenario({section: {key: value}})
