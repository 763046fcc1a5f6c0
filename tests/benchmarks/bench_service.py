"""Service benchmarks (opt-in): ``pytest tests/benchmarks/bench_service.py -m benchmark -s``.

* overhead: wall time from POST /api/runs to a succeeded run, against the same
  experiment through ``solver.experiment.run_experiment`` in this process; both
  serial (workers 0), so the difference is the service: queueing, the spawned
  child's interpreter and imports, result files, polling.
* curves latency: GET /api/runs/{id}/curves of a stored 100-realization
  identification result (synthetic curves of the real size: 2 tests x 28
  curves x 201 points for single, mean and std), through a real uvicorn server.
"""
from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "service"))

from service.app import create_app  # noqa: E402
from service.store import RunStore  # noqa: E402
from service.rundir import RunDir  # noqa: E402
from solver.config import ExperimentConfig  # noqa: E402
from solver.ensemble import EnsembleCurves  # noqa: E402
from solver.experiment import run_experiment  # noqa: E402
from solver.measure import CURVE_NAMES  # noqa: E402
from svc_helpers import ServerProcess, local_client, service_settings, tiny, wait_for  # noqa: E402

pytestmark = pytest.mark.benchmark

SMALL = tiny(n_particles=150, iso_realizations=2, shear_realizations=2,
             pure_shear={"test": "pure_shear", "strain": 0.15, "duration": 1.0, "n_records": 100})


def test_service_overhead_on_a_small_run(tmp_path):
    config = ExperimentConfig.model_validate(SMALL)
    run_experiment(config, workers=0)  # warm the imports of this process
    t0 = time.perf_counter()
    direct = run_experiment(config, workers=0)
    api_seconds = time.perf_counter() - t0

    settings = service_settings(tmp_path / "data", max_particles=1000, tick_seconds=0.02)
    with local_client(create_app(settings)) as client:
        walls = []
        for _ in range(3):
            t0 = time.perf_counter()
            run = client.post("/api/runs", json={"config": SMALL}).json()
            done = wait_for(client, run["id"], timeout=300)
            curves = client.get(f"/api/runs/{run['id']}/curves").json()["curves"]
            walls.append(time.perf_counter() - t0)
            assert done["status"] == "succeeded"
    assert curves["pure_shear"]["mean"]["sigma_dev"] == direct.to_json()["curves"]["pure_shear"]["mean"]["sigma_dev"]
    service_seconds = statistics.median(walls)
    print(f"\nsmall run (N=150, 2+2 realizations): Python API {api_seconds:.2f} s, service submit->curves "
          f"{service_seconds:.2f} s (median of 3), overhead {service_seconds - api_seconds:.2f} s "
          f"({100 * (service_seconds / api_seconds - 1):.0f}%)")


def _synthetic_result(realizations: int = 100, points: int = 201) -> dict:
    rng = np.random.default_rng(0)
    config = ExperimentConfig(iso_realizations=10, shear_realizations=realizations)
    curves = {}
    for test, strain_name in (("isotropic", "eps_v"), ("pure_shear", "gamma")):
        r = 10 if test == "isotropic" else realizations
        data = {name: rng.normal(100.0, 5.0, size=(r, points)) for name in CURVE_NAMES}
        data["time"] = np.tile(np.linspace(0, 5, points), (r, 1))
        data[strain_name] = np.tile(np.linspace(0, 0.1, points), (r, 1))
        ens = EnsembleCurves(test=test, strain_name=strain_name, realizations=data,
                             indices=list(range(r)), seeds=list(range(r)))
        curves[test] = ens.to_json()
    return {"config": config.model_dump(mode="json"), "curves": curves, "failures": [], "fit": None,
            "fit_error": None, "model": None, "prediction_error": None, "provenance": {}}


def test_curves_latency_of_a_100_realization_run(tmp_path):
    data_dir = tmp_path / "data"
    store = RunStore(data_dir / "runs.sqlite3")
    doc = _synthetic_result()
    row = store.submit("identification", doc["config"], name="synthetic-100")
    store.lease("bench", 60.0)
    run_dir = data_dir / "runs" / row["id"]
    RunDir(data_dir / "runs", row["id"]).prepare().write_result(doc)
    assert store.finish(row["id"], "bench", "succeeded")
    size = (run_dir / "curves.json").stat().st_size

    server = ServerProcess(data_dir, tmp_path / "server.log").start()
    try:
        with httpx.Client(base_url=server.url) as api:
            url = f"/api/runs/{row['id']}/curves"
            for _ in range(5):
                api.get(url).raise_for_status()
            timings = {}
            for label, headers in (("identity", {"Accept-Encoding": "identity"}), ("gzip", {})):
                samples = []
                for _ in range(50):
                    t0 = time.perf_counter()
                    r = api.get(url, headers=headers)
                    r.raise_for_status()
                    body = r.json()
                    samples.append(time.perf_counter() - t0)
                timings[label] = (statistics.median(samples), sorted(samples)[int(0.95 * len(samples))],
                                  int(r.headers.get("content-length", len(r.content))))
            assert body["curves"]["pure_shear"]["n_ok"] == 100
    finally:
        server.stop()
    print(f"\n/curves of a 100-realization run ({size / 1e6:.2f} MB stored JSON), real server, "
          "request + transfer + client JSON parse:")
    for label, (median, p95, nbytes) in timings.items():
        print(f"  {label:8s}: median {1000 * median:.1f} ms, p95 {1000 * p95:.1f} ms, {nbytes / 1e6:.2f} MB on the wire")
    json.dumps(timings)
