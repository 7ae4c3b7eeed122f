"""Run state is per run: one built diagram simulated from several threads at once.

The compiled diagram is traced once and cached on the built diagram; every
``simulate`` call gets a copy with its own engine (discrete states, signals)
and evaluation buffers.  Before, the copies shared the buffers and the
discrete states, so concurrent runs mixed their numbers.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from admittance.blocks import Constant, Gain, Integrator, SampledFunction, Sum
from admittance.diagrams import Diagram, simulate


def sampled_loop() -> Diagram:
    """A first-order plant under a sampled proportional controller (a discrete state)."""
    d = Diagram("sampled_loop")
    ref, err = Constant(1.0, name="ref"), Sum("+-", name="err")
    k, plant = Gain(2.0, name="k"), Integrator(name="plant")
    ctrl = SampledFunction(lambda t, e: 3.0 * e, {"e": ()}, (), period=0.01, name="ctrl")
    d.add(ref, err, k, plant, ctrl)
    d.connect(ref.outputs.y, err.inputs.u0)
    d.connect(plant.outputs.y, err.inputs.u1)
    d.connect(err.outputs.y, ctrl.inputs.e)
    d.connect(ctrl.outputs.y, k.inputs.u)
    d.connect(k.outputs.y, plant.inputs.u)
    return d


@pytest.mark.parametrize("solver", ["rk4", "cvodes"])
def test_threads_simulating_one_compiled_diagram_get_their_own_results(solver):
    built = sampled_loop().build()
    gains = [0.5, 1.0, 2.0, 4.0, 8.0, 0.25]
    options = {"solver": solver, "backend": "compiled"}
    if solver == "cvodes":
        options.update(rtol=1e-10, atol=1e-12)
    alone = {g: simulate(built, 0.5, params={"k.k": g}, **options) for g in gains}
    together: dict[float, object] = {}
    errors: list[BaseException] = []
    start = threading.Barrier(len(gains))

    def run(g: float) -> None:
        try:
            start.wait()
            for _ in range(3):
                together[g] = simulate(built, 0.5, params={"k.k": g}, **options)
        except BaseException as exc:  # reported below, with the thread's gain
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(g,)) for g in gains]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors, errors
    for g in gains:
        np.testing.assert_array_equal(together[g]["plant.y"], alone[g]["plant.y"])
        np.testing.assert_array_equal(together[g].states["ctrl:discrete"],
                                      alone[g].states["ctrl:discrete"])
    # and the gains do differ: the comparison can fail
    assert not np.allclose(alone[0.5]["plant.y"], alone[8.0]["plant.y"])
    # one trace for all of them
    assert len(built.compiled_cache) == 1


def test_one_arm_model_evaluates_in_several_threads():
    from admittance.blocks import ArmModel, ArmParameters

    model = ArmModel(ArmParameters.table1())
    poses = [np.array([0.1 * k, -0.2 * k]) for k in range(6)]
    expected = [model.M(q) for q in poses]
    bad: list[int] = []
    start = threading.Barrier(len(poses))

    def run(k: int) -> None:
        start.wait()
        for _ in range(3000):
            if not np.array_equal(model.M(poses[k]), expected[k]):
                bad.append(k)
                return

    threads = [threading.Thread(target=run, args=(k,)) for k in range(len(poses))]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not bad
    assert not np.allclose(expected[1], expected[5])  # the poses differ: it can fail
