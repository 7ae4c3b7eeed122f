"""Parameter sweeps over scenario keys, run in parallel locally or on a Dask cluster.

A sweep is a list of *points*, each a mapping of dotted scenario keys to
values (``{"environment.stiffness": 2.0}``).  :func:`run_sweep` calls a task
on every point and writes each point's result to ``OUT/points/<id>.json``
the moment it finishes (atomically), so an interrupted sweep loses nothing:
run it again and only the missing points are computed.

Points run in worker processes on this machine by default
(:class:`concurrent.futures.ProcessPoolExecutor`), or on a Dask cluster
when a scheduler address is given (``dask.distributed``, an optional
dependency: ``pip install "admittance[sweep]"``).

Examples
--------
>>> from admittance.analysis.sweep import grid_points
>>> grid_points({"environment.stiffness": [1.0, 2.0], "cost.R": [1.0]})
[{'environment.stiffness': 1.0, 'cost.R': 1.0}, {'environment.stiffness': 2.0, 'cost.R': 1.0}]
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any

from admittance.diagrams.result import atomic_path

from .report import check_output_folder, read_marker, write_marker
from .scenario import SCHEMA, Scenario, ScenarioError, default_scenario, parse_scenario

__all__ = ["SweepResult", "apply_overrides", "example_tracking_task", "grid_points",
           "point_id", "run_sweep"]


def grid_points(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """The Cartesian product of ``{dotted key: values}`` as a list of points."""
    keys = list(grid)
    for key in keys:
        section, _, name = key.partition(".")
        if section not in SCHEMA or name not in SCHEMA[section]:
            raise ScenarioError(key, "unknown key; sweep keys are scenario keys "
                                "(see admittance.analysis.scenario.describe_schema)")
        if isinstance(grid[key], (str, bytes)) or not isinstance(grid[key], Iterable):
            raise ScenarioError(key, f"sweep values must be a list, got {grid[key]!r}")
    return [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))]


def point_id(point: Mapping[str, Any]) -> str:
    """A stable name for a point (a hash of its sorted JSON)."""
    text = json.dumps(dict(sorted(point.items())), sort_keys=True, default=repr)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def apply_overrides(point: Mapping[str, Any], base: Scenario | None = None) -> Scenario:
    """The base scenario (default: the embedded one) with a point's keys replaced."""
    data = (base or default_scenario()).as_dict()
    for key, value in point.items():
        section, _, name = key.partition(".")
        data.setdefault(section, {})[name] = value
    return parse_scenario(data, source=f"sweep point {dict(point)}")


def example_tracking_task(point: Mapping[str, Any]) -> dict[str, Any]:
    """Run the example diagram on a point's scenario; returns tracking numbers.

    Uses ``environment.*``, ``robot.q0``, ``solver.dt``, ``solver.backend``,
    ``solver.jit`` and ``durations.tracking``.  A module-level function, so worker processes
    and Dask workers can import it.
    """
    import numpy as np

    from admittance.diagrams import simulate

    from .examples import arm_in_contact

    s = apply_overrides(point)
    env = s["environment"]
    d = arm_in_contact(q0=tuple(s.get("robot.q0")), rest=tuple(env["rest"]))
    t_end = s.get("durations.tracking")
    # the environment as parameter overrides, not constructor arguments: the
    # compiled backend traces them as symbols, so every point of a sweep over
    # them shares one trace and one C library
    res = simulate(d, t_end, dt=s.get("solver.dt"), log_every=10,
                   params={"environment.damping": env["damping"],
                           "environment.stiffness": env["stiffness"]},
                   backend=s.get("solver.backend"), jit=s.get("solver.jit"))
    last = res.t >= t_end - min(5.0, t_end / 2)
    err = np.max(np.abs(res["scope.q"][last] - res["scope.q_d"][last]), axis=0)
    return {"max_error_last": err.tolist(), "peak_torque": float(np.max(np.abs(res["scope.tau"]))),
            "final_tau_ext": res["scope.tau_ext"][-1].tolist()}


@dataclass
class SweepResult:
    """What :func:`run_sweep` did: every point's result, and what was skipped or failed."""

    results: dict[str, dict[str, Any]] = field(default_factory=dict)  # id -> record
    computed: list[str] = field(default_factory=list)
    reused: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)  # id -> error text


def _run_one(task: Callable, point: dict) -> dict[str, Any]:
    start = time.perf_counter()
    try:
        out = {"status": "ok", "result": task(point)}
    except Exception as exc:  # one bad point must not sink the sweep
        out = {"status": "failed", "error": f"{type(exc).__name__}: {exc}",
               "traceback": traceback.format_exc()}
    out.update(point=point, wall_time=time.perf_counter() - start, pid=os.getpid())
    return out


def run_sweep(task: Callable[[dict], dict], points: Sequence[Mapping[str, Any]],
              out: str | os.PathLike, *, workers: int | None = None,
              scheduler: str | None = None,
              progress: Callable[[str], None] | None = print) -> SweepResult:
    """Run ``task(point)`` for every point not already done, writing results as they finish.

    Parameters
    ----------
    task
        A module-level function ``point -> dict`` (JSON-serialisable); it
        runs in other processes, so it must be importable there.
    points
        The points (see :func:`grid_points`).
    out
        Folder; each point's record goes to ``out/points/<point_id>.json``.
        It must be new, empty, or a sweep's folder (it carries the sweep's
        ``.admittance-output`` marker, or an earlier version's ``points/``):
        see :func:`admittance.analysis.report.check_output_folder`.
    workers
        Local worker processes (default: the number of cores); ``1`` runs in
        this process, in order.
    scheduler
        Address of a Dask scheduler (``"tcp://host:8786"``) or a
        ``dask.distributed.Client``; then the points run on that cluster.
    progress
        Called with one line per finished point; ``None`` for silence.

    Raises
    ------
    admittance.analysis.report.OutputFolderError
        ``out`` is a file, or a folder holding something else than a sweep,
        or not writable (before any point runs).
    """
    root = check_output_folder(out, "sweep")
    folder = root / "points"
    folder.mkdir(parents=True, exist_ok=True)
    if read_marker(root) is None:  # a new sweep, or an earlier version's
        write_marker(root, "sweep", ["points"])
    result = SweepResult()
    todo = []
    for point in points:
        pid = point_id(point)
        path = folder / f"{pid}.json"
        if path.exists():
            record = json.loads(path.read_text())
            if record.get("status") == "ok":
                result.results[pid] = record
                result.reused.append(pid)
                continue
        todo.append((pid, dict(point)))
    say = progress or (lambda _: None)
    say(f"sweep: {len(points)} points, {len(result.reused)} already done, {len(todo)} to run")

    def finished(pid: str, record: dict[str, Any]) -> None:
        with atomic_path(folder / f"{pid}.json") as tmp:
            tmp.write_text(json.dumps(record, indent=1, default=repr))
        result.results[pid] = record
        if record["status"] == "ok":
            result.computed.append(pid)
        else:
            result.failed[pid] = record["error"]
        n = len(result.computed) + len(result.failed)
        say(f"  [{n}/{len(todo)}] {record['point']} -> {record['status']} "
            f"({record['wall_time']:.2f} s)")

    if not todo:
        return result
    if scheduler is not None:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed

        client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
        try:
            futures = {client.submit(_run_one, task, p, pure=False): pid for pid, p in todo}
            for fut in dask_completed(futures):
                finished(futures[fut], fut.result())
        finally:
            if client is not scheduler:
                client.close()
    elif workers == 1:
        for pid, p in todo:
            finished(pid, _run_one(task, p))
    else:
        with ProcessPoolExecutor(max_workers=workers or os.cpu_count()) as pool:
            futures = {pool.submit(_run_one, task, p): pid for pid, p in todo}
            for fut in as_completed(futures):
                finished(futures[fut], fut.result())
    return result
