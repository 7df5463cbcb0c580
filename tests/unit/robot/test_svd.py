"""velkin.robot.svd: the period's SVD, LAPACK's gufunc called without numpy's wrapper, is
numpy's own to the bit, and refuses what numpy refuses."""

from __future__ import annotations

import numpy as np
import pytest

from velkin.robot.svd import full_svd


@pytest.mark.parametrize("shape", [(6, 7), (3, 3), (6, 6), (2, 7)])
def test_the_svd_is_numpys_to_the_bit(shape: tuple[int, int]) -> None:
    random = np.random.default_rng(5)
    for _ in range(50):
        matrix = random.normal(size=shape)
        matrix[:, 0] *= random.choice([1.0, 1e-9])  # near-singular too
        for ours, numpys in zip(full_svd(matrix), np.linalg.svd(matrix), strict=True):
            assert np.array_equal(ours, numpys)


def test_a_matrix_that_is_not_finite_is_numpys_error() -> None:
    matrix = np.ones((6, 7))
    matrix[2, 3] = np.nan
    with pytest.raises(np.linalg.LinAlgError):
        full_svd(matrix)
