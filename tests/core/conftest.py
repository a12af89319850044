"""Shared settings for the core tests (no bpy anywhere here)."""

import os
import sys

# The oracles call scipy.linalg.logm/expm on 3x3 and 4x4 matrices thousands of times;
# BLAS threading only adds overhead there (about 10x on a busy 2-core machine).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

# ``import oracles`` (tests/oracles.py, shared with the Blender tests) from any rootdir
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

settings.register_profile(
    "liesub-core",
    deadline=None,
    max_examples=25,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
settings.load_profile(os.environ.get("LIESUB_HYPOTHESIS_PROFILE", "liesub-core"))


@pytest.fixture
def rng():
    """A fresh, seeded generator per test: failures reproduce."""
    return np.random.default_rng(20260513)
