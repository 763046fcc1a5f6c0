"""A disk that fills during a run (a real tmpfs, mounted for the test): reads
keep working, the dispatcher backs off instead of spinning, and once space is
freed the run is recorded with the error that happened (ResultWriteError),
not as a crashed worker.  Admission sizes the free-space check by the run's
own estimated output."""
from __future__ import annotations

import logging
import multiprocessing
import os
import subprocess
import time

import pytest

from service.limits import estimated_output_bytes
from solver.config import ExperimentConfig
from service.app import create_app
from svc_helpers import local_client, service_settings, tiny, wait_for


@pytest.fixture
def disk_client(small_disk):
    """``disk_client(**settings)``: a client of a service whose data directory is on the small disk."""
    clients = []

    def make(**changes):
        client = local_client(create_app(service_settings(small_disk / "data", **changes)))
        client.__enter__()
        clients.append(client)
        return client

    yield make
    for client in clients:
        client.__exit__(None, None, None)


@pytest.fixture
def small_disk(tmp_path):
    """A 48 MB tmpfs at ``tmp_path / "disk"`` (needs root, as CI is)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=48m", "tmpfs", str(disk)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({mounted.stderr.strip()}): run as root")
    yield disk
    subprocess.run(["umount", "-l", str(disk)], check=False)


def _fill(path) -> None:
    """Write ``path`` until the disk is full."""
    with open(path, "wb", buffering=0) as fh:
        block = b"\0" * (1 << 20)
        try:
            while True:
                fh.write(block)
        except OSError:
            pass
        small = b"\0" * 512
        try:
            while True:
                fh.write(small)
        except OSError:
            pass


def test_a_disk_that_fills_during_a_run(disk_client, small_disk, caplog):
    slow = tiny(pure_shear={**tiny()["pure_shear"], "duration": 2.0})
    client = disk_client(min_free_bytes=1_000_000)
    run_id = client.post("/api/runs", json={"config": slow}).json()["id"]
    wait_for(client, run_id, ("running",), timeout=60)
    with caplog.at_level(logging.ERROR, logger="biaxdem.service"):
        _fill(small_disk / "filler")
        # reads keep working on the full disk; a new run is refused by the free-space check
        assert client.get("/api/runs").status_code == 200
        assert client.get(f"/api/runs/{run_id}").json()["status"] == "running"
        assert client.post("/api/runs", json={"config": tiny()}).status_code == 507
        # the run's process ends (it cannot write its result); the store cannot record that yet
        deadline = time.monotonic() + 120
        while multiprocessing.active_children() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not multiprocessing.active_children()
        ready = client.get("/readyz")
        while "disk is full" not in (ready.json().get("problem") or "") and time.monotonic() < deadline:
            time.sleep(0.1)
            ready = client.get("/readyz")
        assert ready.status_code == 503 and "disk is full" in ready.json()["problem"], ready.json()
        time.sleep(2.0)  # at a 0.05 s tick a spinning dispatcher would log ~40 tracebacks meanwhile
        tracebacks = [r for r in caplog.records if r.getMessage() == "dispatcher step failed"]
        assert 1 <= len(tracebacks) <= 2, len(tracebacks)
        assert client.get("/api/runs").status_code == 200
    os.remove(small_disk / "filler")
    run = wait_for(client, run_id, timeout=60)
    assert run["status"] == "failed" and run["error"]["type"] == "ResultWriteError", run["error"]
    assert "No space left" in run["error"]["message"]
    assert client.get("/readyz").status_code == 200


def test_dispatcher_waits_longer_after_each_failed_step(tmp_path):
    from service.dispatcher import Dispatcher

    settings = service_settings(tmp_path, tick_seconds=0.05, lease_seconds=30.0)
    policy = Dispatcher(settings, store=None).retry_delay
    delays = [policy(n) for n in range(12)]
    assert delays[0] == 0.05 and all(b >= a for a, b in zip(delays, delays[1:]))
    assert delays[1] == 0.1 and delays[-1] == 5.0  # capped below a quarter of the lease


def test_admission_counts_the_runs_own_output(disk_client):
    client = disk_client(dispatch=False, min_free_bytes=1_000_000, max_snapshot_particles=10**9,
                         max_records=10**4)
    heavy = tiny(n_particles=150, shear_realizations=4, pure_shear={**tiny()["pure_shear"], "snapshots": 50,
                                                                    "n_records": 10_000})
    need = estimated_output_bytes(ExperimentConfig.model_validate(heavy))
    assert need > 40e6  # more than this disk has, with the margin
    answer = client.post("/api/runs", json={"config": heavy})
    assert answer.status_code == 507 and "may write about" in answer.json()["detail"]
    assert client.post("/api/runs", json={"config": tiny()}).status_code == 202
