"""Sweeps: results written as points finish, resumable, locally parallel or on Dask."""

import json

import numpy as np
import pytest

from admittance.analysis.scenario import ScenarioError
from admittance.analysis.sweep import (
    apply_overrides,
    example_tracking_task,
    grid_points,
    point_id,
    run_sweep,
)

GRID = {"environment.stiffness": [0.5, 2.0], "durations.tracking": [0.3], "solver.dt": [2e-3]}


def test_grid_and_overrides_are_validated():
    points = grid_points(GRID)
    assert len(points) == 2 and points[1]["environment.stiffness"] == 2.0
    assert point_id(points[0]) != point_id(points[1])
    assert point_id(dict(reversed(list(points[0].items())))) == point_id(points[0])
    with pytest.raises(ScenarioError, match="environment.stifness"):
        grid_points({"environment.stifness": [1.0]})
    with pytest.raises(ScenarioError, match="environment.damping"):
        apply_overrides({"environment.damping": -1.0})


def test_local_sweep_writes_each_point_and_resumes(tmp_path):
    points = grid_points(GRID)
    first = run_sweep(example_tracking_task, points, tmp_path, workers=2, progress=None)
    assert sorted(first.computed) == sorted(point_id(p) for p in points) and not first.failed
    files = sorted((tmp_path / "points").glob("*.json"))
    assert len(files) == 2
    record = json.loads(files[0].read_text())
    assert record["status"] == "ok" and len(record["result"]["max_error_last"]) == 2
    # the stiffer environment pulls the arm further from the desired path
    by_k = {r["point"]["environment.stiffness"]: r["result"] for r in first.results.values()}
    assert abs(by_k[2.0]["final_tau_ext"][0]) != abs(by_k[0.5]["final_tau_ext"][0])
    # an interrupted sweep: one result lost; only that point runs again
    files[0].unlink()
    again = run_sweep(example_tracking_task, points, tmp_path, workers=1, progress=None)
    assert len(again.computed) == 1 and len(again.reused) == 1


def _failing_task(point):
    raise RuntimeError("no convergence")


def test_a_failing_point_is_recorded_and_retried(tmp_path):
    res = run_sweep(_failing_task, [{"cost.R": 1.0}], tmp_path, workers=1, progress=None)
    (pid, err), = res.failed.items()
    assert "no convergence" in err
    record = json.loads((tmp_path / "points" / f"{pid}.json").read_text())
    assert record["status"] == "failed" and "Traceback" in record["traceback"]
    again = run_sweep(_failing_task, [{"cost.R": 1.0}], tmp_path, workers=1, progress=None)
    assert not again.reused  # failures are not treated as done


def test_sweep_on_a_local_dask_cluster(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        res = run_sweep(example_tracking_task, grid_points(GRID), tmp_path, scheduler=client,
                        progress=None)
    assert len(res.computed) == 2 and not res.failed
    local = run_sweep(example_tracking_task, grid_points(GRID), tmp_path / "local", workers=1,
                      progress=None)
    for pid, rec in res.results.items():
        assert rec["result"] == local.results[pid]["result"]


def test_a_point_can_choose_the_compiled_backend():
    point = {"environment.stiffness": 2.0, "durations.tracking": 0.3, "solver.dt": 0.002}
    numeric = example_tracking_task(point)
    compiled = example_tracking_task({**point, "solver.backend": "compiled"})
    for key in ("max_error_last", "final_tau_ext"):
        np.testing.assert_allclose(compiled[key], numeric[key], rtol=1e-9, atol=1e-12)
    assert compiled["peak_torque"] == pytest.approx(numeric["peak_torque"], rel=1e-9)
