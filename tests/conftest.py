"""Shared fixtures: numpy floating-point problems are errors in every test."""

from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(autouse=True)
def _numpy_errors_raise():
    with np.errstate(all="raise", under="ignore"):
        yield


#: The real camera footage shipped beside the repository (../shared/data/real).
REAL_VIDEO = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "ball.mp4"
