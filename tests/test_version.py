"""The version is declared once, in ``solver.__version__``: ``pyproject.toml``
reads it (a dynamic version), and the installed metadata, ``biaxdem --version``
and every provenance record say the same."""
from __future__ import annotations

import importlib.metadata
import re
import subprocess
import sys
from pathlib import Path

import pytest

import solver
from solver.cli import main
from solver.config import PrepareConfig
from solver.protocols import prepare

ROOT = Path(__file__).resolve().parent.parent


def test_pyproject_declares_no_version_of_its_own():
    text = (ROOT / "pyproject.toml").read_text()
    project = text.split("[project]", 1)[1].split("\n[", 1)[0]
    assert not re.search(r"^version\s*=", project, re.M), "pyproject.toml [project] declares a version"
    assert re.search(r'^dynamic\s*=\s*\[[^]]*"version"', project, re.M)
    assert re.search(r'^version\s*=\s*\{\s*attr\s*=\s*"solver.__version__"\s*\}', text, re.M)
    declarations = [line for path in (ROOT / "solver").rglob("*.py")
                    for line in path.read_text().splitlines() if re.match(r"\s*__version__\s*=", line)]
    assert len(declarations) == 1, declarations


def test_installed_metadata_is_the_declared_version():
    assert importlib.metadata.version("biaxdem") == solver.__version__


def test_cli_version_prints_the_declared_version(capsys):
    """The installed ``biaxdem`` command (its console-script entry point) and
    ``python -m solver`` both print the declared version."""
    (script,) = importlib.metadata.entry_points(group="console_scripts", name="biaxdem")
    for command in (script.load(), main):
        with pytest.raises(SystemExit) as stop:
            command(["--version"])
        assert stop.value.code == 0
        assert capsys.readouterr().out.strip() == f"biaxdem {solver.__version__}"
    run = subprocess.run([sys.executable, "-m", "solver", "--version"], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == f"biaxdem {solver.__version__}"


def test_provenance_records_the_declared_version():
    packing = prepare(PrepareConfig(n_particles=40, seed=2))
    assert packing.provenance["biaxdem_version"] == solver.__version__
