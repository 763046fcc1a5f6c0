"""Under CI, a test cannot pass by skipping.

With ``CI=true`` in the environment (CI sets it), every skip is reported as a
failure: a missing Chromium, Playwright, VTK, Dask or golden file means the
CI machine lacks what the suite needs, and a green run without those tests
would say nothing about them.  Run-time skips, ``skipif`` marks and
module-level ``importorskip`` (a skipped collection) are all covered;
deselected tiers (``-m validate``, ``-m benchmark``) are not skips.  Outside
CI, skips stay skips, with their reason shown by ``-ra``.

The hooks are imported by ``tests/conftest.py``, which makes them active for
the whole suite.
"""
from __future__ import annotations

import os

import pytest

__all__ = ["in_ci", "pytest_runtest_makereport", "pytest_make_collect_report"]


def in_ci() -> bool:
    """True when the environment says CI (``CI`` is true, 1 or yes)."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def _reason(longrepr) -> str:
    if isinstance(longrepr, tuple) and len(longrepr) == 3:  # (path, line, "Skipped: reason")
        return str(longrepr[2])
    return str(longrepr)


def _as_failure(report) -> None:
    report.outcome = "failed"
    report.longrepr = (f"skipped under CI=true, where every test must run (install what it needs): "
                       f"{_reason(report.longrepr)}")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and in_ci() and not hasattr(report, "wasxfail"):
        _as_failure(report)


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and in_ci():
        _as_failure(report)
