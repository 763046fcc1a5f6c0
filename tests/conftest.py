"""Shared fixtures: small prepared packings, built once per session; the CI
policy that turns skips into failures (``ci_policy``)."""
import pytest

from ci_policy import pytest_make_collect_report, pytest_runtest_makereport  # noqa: F401 - hooks

from solver.config import PrepareConfig
from solver.protocols import prepare


@pytest.fixture(scope="session")
def small_packing():
    """An isotropic packing of 200 disks at p0 = 100 N/m (seed 7)."""
    return prepare(PrepareConfig(n_particles=200, seed=7))


@pytest.fixture(scope="session")
def tiny_packing():
    """An isotropic packing of 120 disks at p0 = 100 N/m (seed 3)."""
    return prepare(PrepareConfig(n_particles=120, seed=3))
