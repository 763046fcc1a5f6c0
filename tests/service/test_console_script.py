"""The installed ``biaxdem`` command: the solver's subcommands and ``serve``,
which the service adds (``service/cli.py``) so that the solver never imports
the service.  Run as users run it: the console script in a subprocess."""
from __future__ import annotations

import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

#: the console script of this environment (next to its python, as pip installs it)
BIAXDEM = Path(sys.executable).parent / "biaxdem"


def biaxdem(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIAXDEM), *args], capture_output=True, text=True, timeout=120)


def test_console_script_is_the_service_cli():
    (script,) = [e for e in entry_points(group="console_scripts") if e.name == "biaxdem"]
    assert script.value == "service.cli:main"
    assert BIAXDEM.is_file()


def test_help_lists_the_solver_subcommands_and_serve():
    r = biaxdem("--help")
    assert r.returncode == 0, r.stderr
    for command in ("prepare", "run", "bench", "reproduce", "study", "serve"):
        assert command in r.stdout


def test_serve_options_reach_the_service():
    r = biaxdem("serve", "--help")
    assert r.returncode == 0, r.stderr
    assert "--data-dir" in r.stdout and "--max-parallel-runs" in r.stdout
    # a bad setting is the service's own clear error, exit status 2, before anything binds
    r = biaxdem("serve", "--max-parallel-runs", "0")
    assert r.returncode == 2
    assert "biaxdem serve: max_parallel_runs" in r.stderr


def test_solver_module_command_has_no_serve():
    r = subprocess.run([sys.executable, "-m", "solver", "serve"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "invalid choice: 'serve'" in r.stderr
