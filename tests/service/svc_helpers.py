"""Helpers of the service tests: tiny experiments, test settings, polling, a real
server process."""
from __future__ import annotations

import copy
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
from fastapi.testclient import TestClient

from service.settings import Settings

#: An identification run of about a second: 60 disks, 1 + 2 realizations, short
#: tests; the fit options are loosened so that so few disks still identify
#: (seed 1 does; some seeds give a negative initial shear slope at N = 60).
#: No snapshots unless a test asks (a partial test object keeps the defaults'
#: 5 + 11).
TINY = {
    "kind": "identification",
    "n_particles": 60,
    "iso_realizations": 1,
    "shear_realizations": 2,
    "seed": 1,
    "isotropic": {"test": "isotropic", "strain": 0.005, "duration": 0.1, "n_records": 20, "snapshots": 0},
    "pure_shear": {"test": "pure_shear", "strain": 0.15, "duration": 0.5, "n_records": 40, "snapshots": 0},
    "fit": {"plateau_tolerance": 100.0, "anisotropy_min_saturation": 0.0, "n_bootstrap": 20,
            "min_window_points": 3, "shear_initial_window": 0.01},
}


def tiny(**changes) -> dict:
    """TINY with top-level ``changes`` (nested dicts replace whole sections)."""
    config = copy.deepcopy(TINY)
    config.update(changes)
    return config


def service_settings(data_dir, **changes) -> Settings:
    """Small caps and a fast dispatcher; runs execute serially in their child process."""
    fields = dict(data_dir=data_dir, workers_per_run=0, tick_seconds=0.05, max_particles=150,
                  max_realizations=4, max_stage_steps=5_000_000, max_queued_runs=5, max_body_bytes=16_384,
                  cancel_grace_seconds=2.0)
    fields.update(changes)
    return Settings(**fields)


def local_client(app, **kwargs) -> TestClient:
    """A TestClient that looks like this machine's browser or curl: a loopback
    client address and Host (the service refuses tokenless writes from other
    machines and, on a loopback bind, Hosts that are not loopback names)."""
    kwargs = {"base_url": "http://127.0.0.1:8000", "client": ("127.0.0.1", 50000), **kwargs}
    return TestClient(app, **kwargs)


def wait_for(client, run_id: str, statuses=("succeeded", "failed", "cancelled"), timeout: float = 60.0,
             predicate=None, collection: str = "runs") -> dict:
    """Poll a run (or, with ``collection="studies"``, a study) until its
    status is in ``statuses`` (and ``predicate(item)`` holds)."""
    deadline = time.monotonic() + timeout
    while True:
        run = client.get(f"/api/{collection}/{run_id}").json()
        if run["status"] in statuses and (predicate is None or predicate(run)):
            return run
        if time.monotonic() > deadline:
            raise AssertionError(f"{collection} {run_id} still {run['status']} (progress {run['progress']}) "
                                 f"after {timeout} s, wanted {statuses}")
        time.sleep(0.05)


def poll(condition, what: str, timeout: float = 60.0, interval: float = 0.05):
    """Wait until ``condition()`` is true and return its value; AssertionError
    naming ``what`` if it is still false after ``timeout`` seconds (a bound on
    a hang, never a claim about speed)."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"still waiting for {what} after {timeout} s")
        time.sleep(interval)


def _import_path() -> str:
    """PYTHONPATH under which a subprocess imports the same ``service`` and
    ``solver`` as this process (the repository's or the installed ones)."""
    import service
    import solver

    roots = [str(Path(module.__file__).resolve().parents[1]) for module in (service, solver)]
    extra = os.environ.get("PYTHONPATH", "")
    return os.pathsep.join(dict.fromkeys(roots + ([extra] if extra else [])))


class ServerProcess:
    """``python -m service`` in a subprocess on 127.0.0.1 and a port the
    system picks (``--port 0``: the server binds it and logs it, so no other
    process can take it between choosing and binding)."""

    def __init__(self, data_dir: Path, log_path: Path, **env):
        self.data_dir = data_dir
        self.log_path = log_path
        self.port = None
        self.url = None
        self.env = {**os.environ, "PYTHONPATH": _import_path(),
                    "BIAXDEM_WORKERS_PER_RUN": "0", "BIAXDEM_TICK_SECONDS": "0.05",
                    **{f"BIAXDEM_{k.upper()}": str(v) for k, v in env.items()}}
        self.env.pop("BIAXDEM_TOKEN", None)
        self.process = None

    def start(self, timeout: float = 30.0) -> "ServerProcess":
        self.data_dir.parent.mkdir(parents=True, exist_ok=True)
        log = open(self.log_path, "ab")
        start = log.tell()  # the log may hold earlier servers' lines
        self.process = subprocess.Popen(
            [sys.executable, "-m", "service", "--host", "127.0.0.1", "--port", "0",
             "--data-dir", str(self.data_dir), "--log-level", "info"],
            cwd=str(self.data_dir.parent), env=self.env, stdout=log, stderr=subprocess.STDOUT)
        log.close()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"server exited with {self.process.returncode}:\n{self.log()}")
            if self.url is None:
                self._read_port(start)
            try:
                if self.url is not None and httpx.get(self.url + "/readyz", timeout=1.0).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"server not ready after {timeout} s:\n{self.log()}")

    def _read_port(self, start: int) -> None:
        """The port uvicorn bound, from its start line in the log after byte ``start``."""
        text = self.log_path.read_bytes()[start:].decode(errors="replace")
        bound = re.search(r"Uvicorn running on http://127\.0\.0\.1:(\d+)", text)
        if bound:
            self.port = int(bound.group(1))
            self.url = f"http://127.0.0.1:{self.port}"

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def kill(self) -> None:
        """SIGKILL: no shutdown handler runs."""
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(10)

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(15)
            except subprocess.TimeoutExpired:
                self.kill()




def run_child_without_disk(*args, **kwargs):
    """``service.worker.run_child`` in a process that cannot write a byte to a
    file (RLIMIT_FSIZE 1: writes fail with EFBIG, as on a full disk; Python
    ignores SIGXFSZ)."""
    import resource

    resource.setrlimit(resource.RLIMIT_FSIZE, (1, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
    from service.worker import run_child

    run_child(*args, **kwargs)
