"""Sweeps: results written as points finish, resumable, locally parallel or on Dask."""

import contextlib
import json
import os
import time

import numpy as np
import pytest

from admittance.analysis.scenario import ScenarioError
from admittance.analysis.sweep import (
    SweepWarning,
    apply_overrides,
    example_tracking_task,
    grid_points,
    point_id,
    record_json,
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


# -- issue 12, item 6: sweeps survive their own files -------------------------------------------

def _echo_task(point):
    """Fast: the point's numbers back, and a few non-finite ones on request."""
    out = {"seen": dict(point)}
    if point.get("cost.R") == 3.0:
        out.update(inf=float("inf"), values=[1.0, float("nan"), -float("inf")])
    return out


def _strict_json(text):
    def refuse(constant):
        raise ValueError(f"not JSON: {constant}")
    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize("content", [b"", b'{"status": "ok", "res', b"not json at all",
                                     b"\xff\xfe\x00binary", b"[1, 2]", b'{"result": 1}',
                                     b"[" * 5000])
def test_an_unreadable_point_file_is_recomputed_with_a_warning(tmp_path, content):
    point = {"cost.R": 1.0}
    first = run_sweep(_echo_task, [point], tmp_path, workers=1, progress=None)
    (pid,) = first.computed
    path = tmp_path / "points" / f"{pid}.json"
    path.write_bytes(content)  # truncated, empty, binary, not a record
    lines = []
    with pytest.warns(SweepWarning, match=f"point file {path} cannot be read"):
        again = run_sweep(_echo_task, [point], tmp_path, workers=1, progress=lines.append)
    assert again.computed == [pid] and pid in again.unreadable
    assert "1 unreadable records redone" in lines[0]
    assert _strict_json(path.read_text())["status"] == "ok"  # rewritten whole


def test_equal_values_get_equal_ids_and_run_once(tmp_path):
    same = [({"environment.stiffness": 1}, {"environment.stiffness": 1.0}),
            ({"environment.rest": [1, 2]}, {"environment.rest": [1.0, 2.0]}),
            ({"environment.damping": [1, 0.5]}, {"environment.damping": [1.0, 0.5]}),
            ({"cost.R": np.float64(2.0)}, {"cost.R": 2}),
            ({"inner_loop.q_centres": np.int64(7)}, {"inner_loop.q_centres": 7})]
    for a, b in same:
        assert point_id(a) == point_id(b), (a, b)
    different = [({"solver.backend": "1"}, {"solver.backend": 1}),
                 ({"solver.jit": True}, {"solver.jit": 1}),
                 ({"cost.R": True}, {"cost.R": 1.0}),
                 ({"cost.R": "1.0"}, {"cost.R": 1.0}),
                 ({"environment.stiffness": 1.0}, {"environment.stiffness": 2.0})]
    for a, b in different:
        assert point_id(a) != point_id(b), (a, b)
    points = grid_points({"cost.R": [1, 1.0, 2]})
    res = run_sweep(_echo_task, points, tmp_path, workers=1, progress=None)
    assert len(res.computed) == 2 and len(list((tmp_path / "points").glob("*.json"))) == 2
    # the task and the record see the point as the scenario reads it
    assert sorted(r["result"]["seen"]["cost.R"] for r in res.results.values()) == [1.0, 2.0]
    assert all(type(r["point"]["cost.R"]) is float for r in res.results.values())
    again = run_sweep(_echo_task, [{"cost.R": 1.0}, {"cost.R": 2}], tmp_path, workers=1,
                      progress=None)
    assert len(again.reused) == 2 and not again.computed


def test_records_are_strict_json_with_null_and_the_nonfinite_keys(tmp_path):
    res = run_sweep(_echo_task, [{"cost.R": 3.0}], tmp_path, workers=1, progress=None)
    (pid,) = res.computed
    record = _strict_json((tmp_path / "points" / f"{pid}.json").read_text())
    assert record["status"] == "ok"
    assert record["result"]["inf"] is None and record["result"]["values"] == [1.0, None, None]
    assert record["nonfinite"] == {"/result/inf": "inf", "/result/values/1": "nan",
                                   "/result/values/2": "-inf"}
    assert res.results[pid] == record  # what a later run will read
    # a point whose value is NaN fails (the scenario refuses it) and its record is JSON too
    failed = run_sweep(example_tracking_task, [{"cost.R": float("nan")}], tmp_path / "nan",
                       workers=1, progress=None)
    (pid,) = failed.failed
    record = _strict_json((tmp_path / "nan" / "points" / f"{pid}.json").read_text())
    assert record["status"] == "failed" and "cost.R" in record["error"]
    assert record["point"] == {"cost.R": None} and record["nonfinite"] == {"/point/cost.R": "nan"}
    assert record_json({"a": float("nan")}) == '{"a": null, "nonfinite": {"/a": "nan"}}'


@pytest.mark.parametrize("workers", [0, -1, True, 2.0, "2"])
def test_workers_must_be_a_positive_whole_number(tmp_path, workers):
    with pytest.raises(ValueError, match="workers must be a whole number >= 1"):
        run_sweep(_echo_task, [{"cost.R": 1.0}], tmp_path / "out", workers=workers,
                  progress=None)
    assert not (tmp_path / "out").exists()


def _slow_task(point):
    """Writes its pid where the test looks, then works for a minute (or returns at once)."""
    from pathlib import Path

    Path(point["pids"], f"{os.getpid()}").touch()
    if point["sleep"]:
        time.sleep(60)
    return {}


def _gone(pids, timeout):
    from admittance.analysis.report import _pid_alive

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not any(_pid_alive(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


def test_ctrl_c_stops_the_workers_and_keeps_the_finished_points(tmp_path):
    pids = tmp_path / "pids"
    pids.mkdir()
    points = [{"pids": str(pids), "sleep": s} for s in (False, True, True)]

    def progress(line):
        if line.startswith("  ["):  # the first point finished: the user presses Ctrl-C
            raise KeyboardInterrupt

    start = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        run_sweep(_slow_task, points, tmp_path / "out", workers=2, progress=progress)
    assert time.perf_counter() - start < 20  # not the minute of the slow points
    workers = [int(p.name) for p in pids.iterdir()]
    assert workers and _gone(workers, 5.0)
    assert len(list((tmp_path / "out" / "points").glob("*.json"))) == 1


_KILLED_SWEEP = """
import sys
sys.path.insert(0, sys.argv[3])
from admittance.analysis import sweep
import test_sweep
if sys.argv[2] == "watchdog":  # as on a system without prctl
    sweep._set_pdeathsig = lambda: False
pids = sys.argv[1]
sweep.run_sweep(test_sweep._slow_task, [{"pids": pids, "sleep": True, "k": k} for k in range(4)],
                pids + "/out", workers=2, progress=None)
"""


@pytest.mark.parametrize("mechanism", ["prctl", "watchdog"])
def test_a_killed_sweep_leaves_no_workers_running(tmp_path, mechanism):
    import signal
    import subprocess
    import sys
    from pathlib import Path

    pids = tmp_path / "pids"
    pids.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_SWEEP, str(pids), mechanism,
                             str(Path(__file__).parent)])
    try:
        deadline = time.monotonic() + 60
        while len([p for p in pids.iterdir() if p.name.isdigit()]) < 2:
            assert time.monotonic() < deadline and proc.poll() is None, "no workers started"
            time.sleep(0.05)
        workers = [int(p.name) for p in pids.iterdir() if p.name.isdigit()]
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        start = time.perf_counter()
        assert _gone(workers, 5.0), f"workers {workers} outlived their sweep"
        print(f"{mechanism}: workers gone {time.perf_counter() - start:.2f} s after the kill")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for p in pids.iterdir():
            if p.name.isdigit():
                with contextlib.suppress(OSError):
                    os.kill(int(p.name), signal.SIGKILL)
