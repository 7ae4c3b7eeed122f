"""The CasADi namespace computes what numpy computes (random inputs)."""

from __future__ import annotations

import casadi as ca
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from admittance.blocks.namespaces import casadi_xp

finite = st.floats(-1e3, 1e3, allow_nan=False)
vec = st.integers(1, 5).flatmap(lambda n: arrays(float, n, elements=finite))


def dm(value) -> np.ndarray:
    return np.array(ca.DM(value))


@settings(derandomize=True, max_examples=40, deadline=None)
@given(vec, vec)
def test_products_match_numpy(a, b):
    np.testing.assert_allclose(dm(casadi_xp.kron(a, b)).ravel(), np.kron(a, b), rtol=1e-15)
    np.testing.assert_allclose(dm(casadi_xp.outer(a, b)), np.outer(a, b), rtol=1e-15)
    np.testing.assert_allclose(dm(casadi_xp.diag(a)), np.diag(a), rtol=0)
    np.testing.assert_allclose(dm(casadi_xp.concatenate([a, b])).ravel(),
                               np.concatenate([a, b]), rtol=0)


@settings(derandomize=True, max_examples=40, deadline=None)
@given(st.integers(1, 4).flatmap(lambda n: st.tuples(
    arrays(float, (n, n), elements=st.floats(-1, 1)), arrays(float, n, elements=finite))))
def test_linear_solve_matches_numpy(pair):
    A, b = pair
    A = A + 3 * np.eye(len(b))  # diagonally dominant: well conditioned
    np.testing.assert_allclose(dm(casadi_xp.linalg.solve(A, b)).ravel(),
                               np.linalg.solve(A, b), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(dm(casadi_xp.eye(len(b))), np.eye(len(b)), rtol=0)
