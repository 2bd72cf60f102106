"""What several test modules share: the repository root, bitwise comparison of arrays and
a fixture that turns warnings into errors."""

import warnings
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
"""The root of the source checkout."""


def bits(*arrays):
    """The dtype, shape and bytes of each array: equal only where the arrays are bit for bit
    equal (so -0.0 != 0.0, and a NaN equals the same NaN)."""
    return tuple(
        (a.dtype, a.shape, a.view(np.uint8).tobytes()) for a in map(np.ascontiguousarray, arrays)
    )


@pytest.fixture
def strict_warnings():
    """Every warning raised inside the test is an error."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield
