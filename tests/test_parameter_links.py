"""The learner-observer coupling is declared and checked (architecture issue, item 6).

The ADP learner filters its data through the observer's error dynamics, so its
L1, L2, A_tau and F must be the observer's gains in every run.  They are
linked parameters: an override of the observer carries over; a disagreeing
override of the learner is refused naming both.
"""

from __future__ import annotations

import numpy as np
import pytest

from admittance.blocks import (
    ADPLearner,
    ArmModel,
    ArmParameters,
    BlockError,
    Constant,
    Function,
    MomentumObserver,
)
from admittance.diagrams import Diagram, Engine

K0 = np.array([[-1.0, 0.0, 0.1, 0.0], [0.0, -1.0, 0.0, 0.1]])


def pair(link: bool = True) -> tuple[Diagram, MomentumObserver, ADPLearner]:
    obs = MomentumObserver.from_bandwidth(50.0, ArmModel(ArmParameters.table1()),
                                          name="observer")
    gains = obs if link else (obs.params["L1"], obs.params["L2"], obs.params["A_tau"])
    learner = ADPLearner(K0, 1.0, 1.0, 0.05, 20, start=0.5, observer=gains, name="learner")
    d = Diagram("pair")
    d.add(obs, learner)
    for block in (obs, learner):
        for name, port in block.inputs.items():
            d.fix_input(f"{block.name}.{name}", np.zeros(port.shape))
    return d, obs, learner


def test_an_observer_override_carries_over_to_the_learners_filter():
    d, obs, _ = pair()
    built = d.build()
    L1 = 3.0 * np.eye(2)
    L2 = -7.0 * np.eye(2)
    eng = Engine(built, {"observer.L1": L1, "observer.L2": L2})
    p = eng.params[built.leaf("learner").index]
    np.testing.assert_array_equal(p["L1"], np.kron(np.eye(2), L1))
    np.testing.assert_array_equal(p["L2"], np.kron(np.eye(2), L2))
    A = obs.params["A_tau"]
    np.testing.assert_array_equal(p["F"], np.block([[-L1, np.eye(2)], [L2, A]]))
    # without overrides the learner keeps the gains it was built with
    p0 = Engine(built).params[built.leaf("learner").index]
    np.testing.assert_array_equal(p0["L1"], np.kron(np.eye(2), obs.params["L1"]))


def test_a_disagreeing_learner_override_is_refused_naming_both():
    d, _, _ = pair()
    with pytest.raises(BlockError, match="'L1' follows L1 of block 'observer'"):
        Engine(d.build(), {"observer.L1": 3.0 * np.eye(2), "learner.L1": np.eye(4)})
    # an agreeing one is fine
    Engine(d.build(), {"observer.L1": 3.0 * np.eye(2),
                       "learner.L1": np.kron(np.eye(2), 3.0 * np.eye(2))})


def test_gains_given_as_numbers_are_not_linked():
    d, _, learner = pair(link=False)
    assert learner.parameter_links == ()
    p = Engine(d.build(), {"observer.L1": 3.0 * np.eye(2)}).params
    assert not np.allclose(p[d.build().leaf("learner").index]["L1"][:2, :2], 3.0 * np.eye(2))


def test_link_parameter_checks_its_arguments():
    class Twice(Function):
        def __init__(self, source):
            super().__init__("twice")
            self.add_input("u", ())
            self.add_output("y", ())
            self.add_parameter("k", np.array(2.0))
            self.link_parameter("k", source, ("value",), lambda v: 2.0 * v)

        def output(self, t, u, p, xp):
            return p.k * u[0]

    src = Constant(1.5, name="src")
    d = Diagram("d")
    tw = d.add(src, Twice(src))[1]
    d.connect("src.y", "twice.u")
    assert float(Engine(d.build(), {"src.value": 4.0}).params[1]["k"]) == 8.0
    with pytest.raises(BlockError, match="cannot link unknown parameter 'nope'"):
        tw.link_parameter("nope", src, ("value",), float)
    with pytest.raises(BlockError, match="does not have"):
        tw.link_parameter("k", src, ("gain",), float)
