"""rths.structures.validation.check_square: which message for which mistake, in the documented
order (shape, then size, then finiteness), with the caller's wording."""

from __future__ import annotations

import numpy as np
import pytest

from rths.structures.validation import check_square


def test_a_finite_square_matrix_is_returned_as_is():
    m = np.eye(3)
    assert check_square(m, "K", 3) is m
    assert check_square(m, "K") is m


@pytest.mark.parametrize("arr, n, words", [
    (np.ones(3), None, "K must be a square matrix, got shape (3,)"),
    (np.ones((2, 3)), 2, "K must be a square matrix, got shape (2, 3)"),
    (np.ones((2, 2)), 3, "K must be 3x3 like M, got shape (2, 2)"),
    (np.array([[1.0, np.inf], [0.0, 1.0]]), 2, "K contains NaN or infinite entries"),
    # the order: a wrong size is reported before a NaN in it
    (np.full((2, 2), np.nan), 3, "K must be 3x3 like M"),
])
def test_default_messages(arr, n, words):
    with pytest.raises(ValueError) as exc:
        check_square(arr, "K", n)
    assert words in str(exc.value)


def test_caller_templates_get_name_n_shape_and_value():
    with pytest.raises(ValueError, match=r"^specimen C: want 2 by 2, not \(1, 1\)$"):
        check_square(np.ones((1, 1)), "specimen C", 2, wrong_size="{name}: want {n} by {n}, not {shape}")
    with pytest.raises(ValueError, match=r"M bad: \[\[nan\]\]"):
        check_square(np.array([[np.nan]]), "M", not_finite="{name} bad: {arr}")
