"""The CI policy of ``tests/ci_policy.py``: with CI=true a
skip (at run time, by a ``skipif`` mark, or by a module-level
``importorskip``) is a failure; without CI it stays a skip.  Checked on a
tiny suite in a subprocess that loads the real hooks."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ci_policy import in_ci

TESTS = Path(__file__).resolve().parent

TINY_SUITE = '''
import pytest

def test_runs():
    pass

def test_skips_at_run_time():
    pytest.skip("/usr/bin/chromium is missing")

@pytest.mark.skipif(True, reason="vtk is missing")
def test_skipped_by_a_mark():
    pass

@pytest.mark.xfail(reason="an expected failure is not a skip", strict=True)
def test_expected_failure():
    assert False
'''


def run_suite(tmp_path: Path, files: dict[str, str], ci: bool) -> subprocess.CompletedProcess:
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    (tmp_path / "conftest.py").write_text(
        f"import sys\nsys.path.insert(0, {str(TESTS)!r})\n"
        "from ci_policy import pytest_make_collect_report, pytest_runtest_makereport\n")
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["PYTEST_DISABLE_PLUGIN_AUTOLOAD"] = "1"  # only the policy under test (and a fast start)
    if ci:
        env["CI"] = "true"
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-rA", "-p", "no:cacheprovider", str(tmp_path)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)


def test_skips_are_failures_under_ci(tmp_path):
    run = run_suite(tmp_path, {"test_tiny.py": TINY_SUITE}, ci=True)
    assert run.returncode == 1, run.stdout + run.stderr
    assert "1 failed, 1 passed, 1 xfailed, 1 error" in run.stdout, run.stdout
    assert "FAILED test_tiny.py::test_skips_at_run_time - skipped under CI=true" in run.stdout
    assert "ERROR test_tiny.py::test_skipped_by_a_mark - skipped under CI=true" in run.stdout
    assert "vtk is missing" in run.stdout and "chromium is missing" in run.stdout


def test_module_level_importorskip_is_a_collection_error_under_ci(tmp_path):
    files = {"test_dask_like.py": "import pytest\ndistributed = pytest.importorskip('no_such_distributed')\n"
                                  "def test_x():\n    pass\n"}
    run = run_suite(tmp_path, files, ci=True)
    assert run.returncode != 0, run.stdout
    assert "ERROR test_dask_like.py - skipped under CI=true" in run.stdout
    assert "no_such_distributed" in run.stdout


def test_skips_stay_skips_outside_ci(tmp_path):
    run = run_suite(tmp_path, {"test_tiny.py": TINY_SUITE}, ci=False)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "1 passed, 2 skipped, 1 xfailed" in run.stdout, run.stdout


@pytest.mark.parametrize("value, expected", [("true", True), ("1", True), ("TRUE", True), ("", False),
                                             ("false", False), ("0", False)])
def test_ci_is_read_from_the_environment(monkeypatch, value, expected):
    monkeypatch.setenv("CI", value)
    assert in_ci() is expected


def test_ci_run_fails_when_chromium_cannot_be_installed(tmp_path):
    """``.ci/run`` stops at once (exit 1, with the reason) when apt-get cannot
    install Chromium, instead of going on to a suite whose browser test would
    not run; a PATH with no chromium and an apt-get that fails."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "apt-get").write_text("#!/bin/sh\necho 'E: Unable to locate package chromium' >&2\nexit 100\n")
    (bin_dir / "apt-get").chmod(0o755)
    (bin_dir / "dirname").symlink_to("/usr/bin/dirname")
    script = TESTS.parent / ".ci" / "run"
    run = subprocess.run(["/bin/bash", str(script)], env={"PATH": str(bin_dir), "HOME": str(tmp_path)},
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 1, run.stdout + run.stderr
    assert "could not install Debian's chromium package" in run.stderr


def test_ci_run_runs_readme_test_command_then_the_validate_tier():
    """``.ci/run`` runs README's test command, then the
    validate tier, and README's Tests section says so."""
    readme = (TESTS.parent / "README.md").read_text()
    test_command = "pip install -e '.[test]' && python -m pytest -q -p no:cacheprovider"
    validate_command = "python -m pytest -q -p no:cacheprovider -m validate"
    assert test_command in readme
    lines = [line.strip() for line in (TESTS.parent / ".ci" / "run").read_text().splitlines()]
    assert lines.index(test_command) < lines.index(validate_command)
    tests_section = readme.split("\n## Tests\n", 1)[1]
    assert "`.ci/run` runs both tiers" in tests_section
    assert validate_command in " ".join(tests_section.split())
