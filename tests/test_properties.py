"""Property-based checks: random acyclic gain/sum chains equal the direct computation."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from admittance.blocks import Constant, Gain, Sum
from admittance.diagrams import Diagram, simulate

finite = st.floats(min_value=-10.0, max_value=10.0, allow_nan=False)
step = st.one_of(
    st.tuples(st.just("gain"), finite),
    st.tuples(st.just("sum"), st.sampled_from(["++", "+-", "-+", "--"]), finite),
)


@settings(max_examples=60, deadline=None)
@given(start=finite, steps=st.lists(step, min_size=1, max_size=12),
       shuffle_seed=st.integers(0, 2**16))
def test_random_chains_equal_the_direct_computation(start, steps, shuffle_seed):
    d = Diagram("chain")
    blocks = [Constant(start, name="start")]
    wires = []
    expected = start
    for i, s in enumerate(steps):
        if s[0] == "gain":
            blocks.append(Gain(s[1], name=f"b{i}"))
            wires.append((blocks[-2].outputs.y, blocks[-1].inputs.u))
            expected = s[1] * expected
        else:
            _, signs, value = s
            side = Constant(value, name=f"c{i}")
            blocks.extend([side, Sum(signs, name=f"b{i}")])
            prev = next(b for b in reversed(blocks[:-2]) if b.name.startswith(("b", "start")))
            wires.append((prev.outputs.y, blocks[-1].inputs.u0))
            wires.append((side.outputs.y, blocks[-1].inputs.u1))
            sg = [1.0 if c == "+" else -1.0 for c in signs]
            expected = sg[0] * expected + sg[1] * value
    # add blocks in a random order: the scheduler must find the order itself
    order = np.random.default_rng(shuffle_seed).permutation(len(blocks))
    d.add(*[blocks[k] for k in order])
    for src, dst in wires:
        d.connect(src, dst)
    last = next(b for b in reversed(blocks) if b.name.startswith(("b", "start")))
    res = simulate(d, 1e-3, dt=1e-3)
    got = res[f"{last.name}.y"][-1]
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12 * (1 + abs(expected)))
