"""Ensembles: seeds, statistics, failures, executors (local processes, Dask),
progress and cancel.  Tiny systems (100 disks, short tests) keep this fast."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest
from pydantic import ValidationError

from solver.config import PrepareConfig, TestConfig
from solver.errors import Cancelled, SimulationError
from solver.measure import CURVE_NAMES
from solver.protocols import prepare, run_test
from solver import ensemble, experiment
from solver.config import ExperimentConfig
from solver.ensemble import ensemble_curves, make_tasks, realization_seeds, run_ensemble
from solver.executors import ProcessExecutor, SerialExecutor
from solver.realization import RealizationTask
from solver.experiment import run_experiment


def tiny_config(**overrides) -> ExperimentConfig:
    fields = dict(
        kind="identification", n_particles=100, iso_realizations=2, shear_realizations=3, seed=7,
        isotropic=TestConfig(test="isotropic", strain=0.005, duration=0.1, n_records=10),
        pure_shear=TestConfig(test="pure_shear", strain=0.01, duration=0.2, n_records=12),
    )
    fields.update(overrides)
    return ExperimentConfig(**fields)


@pytest.fixture(scope="module")
def serial_result():
    """The tiny experiment run in this process (workers=0)."""
    return run_experiment(tiny_config(), workers=0)


@pytest.fixture(scope="module")
def process_result():
    """The same experiment on two local worker processes."""
    return run_experiment(tiny_config(), workers=2)


# ----------------------------------------------------------------------------- config

def test_config_rejects_a_test_of_the_wrong_kind():
    with pytest.raises(ValidationError, match="isotropic.test must be 'isotropic'"):
        ExperimentConfig(isotropic=TestConfig(test="pure_shear"))
    with pytest.raises(ValidationError, match="pure_shear.test must be 'pure_shear'"):
        ExperimentConfig(pure_shear=TestConfig(test="isotropic"))


@pytest.mark.parametrize("field,value", [("n_particles", 1), ("n_particles", 20_001),
                                         ("iso_realizations", 0), ("shear_realizations", 1001),
                                         ("p0", 0.0), ("seed", -1), ("kind", "triaxial"), ("unknown", 1)])
def test_config_bounds_and_extra_fields(field, value):
    with pytest.raises(ValidationError):
        ExperimentConfig(**{field: value})


def test_config_schema_documents_every_field_and_round_trips():
    schema = ExperimentConfig.model_json_schema()
    for name, prop in schema["properties"].items():
        assert prop.get("description"), f"ExperimentConfig.{name} has no description"
    config = tiny_config()
    again = ExperimentConfig.model_validate(json.loads(json.dumps(config.model_dump(mode="json"))))
    assert again == config


# ----------------------------------------------------------------------------- seeds

def test_seeds_come_from_seed_sequence_spawning_and_do_not_depend_on_the_ensemble_size():
    seeds = realization_seeds(7, 5)
    children = np.random.SeedSequence(7).spawn(5)
    assert seeds == [int(c.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1)) for c in children]
    assert realization_seeds(7, 3) == seeds[:3]
    assert len(set(seeds)) == 5 and all(0 <= s < 2**63 for s in seeds)
    assert realization_seeds(8, 5) != seeds


def test_tasks_share_packing_r_between_the_tests():
    tasks = make_tasks(tiny_config())
    assert [t.index for t in tasks] == [0, 1, 2]  # max(iso, shear) preparations
    assert [[name for name, _ in t.tests] for t in tasks] == [
        ["isotropic", "pure_shear"], ["isotropic", "pure_shear"], ["pure_shear"]]
    assert [t.prepare.seed for t in tasks] == realization_seeds(7, 3)
    only_iso = make_tasks(tiny_config(kind="isotropic"))
    assert len(only_iso) == 2 and all([n for n, _ in t.tests] == ["isotropic"] for t in only_iso)


# ----------------------------------------------------------------------------- statistics

def test_statistics_equal_numpy_over_independent_runs(serial_result):
    """mean/std/single are numpy's over curves computed by calling prepare and
    run_test directly with the derived seeds."""
    config = serial_result.config
    seeds = realization_seeds(config.seed, 3)
    packings = [prepare(PrepareConfig(n_particles=config.n_particles, seed=s, p0=config.p0,
                                      material=config.material, numerics=config.numerics)) for s in seeds]
    for test, R in (("isotropic", 2), ("pure_shear", 3)):
        runs = [run_test(packings[r], getattr(config, test)) for r in range(R)]
        ens = serial_result.curves[test]
        assert ens.n_ok == R and ens.indices == list(range(R)) and ens.seeds == seeds[:R]
        assert ens.strain_name == {"isotropic": "eps_v", "pure_shear": "gamma"}[test]
        for name in CURVE_NAMES:
            stack = np.vstack([run[name] for run in runs])
            assert ens.realizations[name].shape == (R, getattr(config, test).n_records + 1)
            np.testing.assert_array_equal(ens.realizations[name], stack)
            np.testing.assert_allclose(ens.mean[name], stack.mean(axis=0), rtol=1e-13, atol=0)
            np.testing.assert_allclose(ens.std[name], stack.std(axis=0, ddof=1), rtol=1e-12, atol=1e-300)
            np.testing.assert_array_equal(ens.single[name], runs[0][name])
    # strain is prescribed in time: the grid is common to all realizations
    shear = serial_result.curves["pure_shear"].realizations
    assert np.ptp(shear["gamma"], axis=0).max() < 1e-12
    assert np.ptp(shear["time"], axis=0).max() == 0.0


def test_one_realization_has_zero_std(serial_result):
    config = tiny_config(kind="pure_shear", shear_realizations=1)
    results = run_ensemble(make_tasks(config))
    ens = ensemble_curves("pure_shear", results)
    assert ens.n_ok == 1
    assert all(np.all(v == 0.0) for v in ens.std.values())
    np.testing.assert_array_equal(ens.mean["sigma_dev"], serial_result.curves["pure_shear"].single["sigma_dev"])


def test_realizations_differ_and_physics_is_sane(serial_result):
    shear = serial_result.curves["pure_shear"]
    rows = shear.realizations["sigma_dev"]
    assert not np.array_equal(rows[0], rows[1]) and not np.array_equal(rows[1], rows[2])
    # every realization starts from its own isotropic packing at p0 ...
    p0 = serial_result.config.p0
    np.testing.assert_allclose(shear.realizations["sigma_v"][:, 0], p0, rtol=2e-3)
    # ... and pure shear (gamma > 0, compression of x) builds sigma_dev > 0
    assert np.all(shear.realizations["sigma_dev"][:, -1] > 0.0)
    iso = serial_result.curves["isotropic"]
    assert np.all(np.diff(iso.mean["sigma_v"]) > 0.0)  # isotropic compression loads
    assert np.all(np.abs(iso.mean["eps_v"][-1] - 0.005) < 1e-12)


def test_same_seed_gives_identical_ensemble_on_worker_processes(serial_result, process_result):
    for test in ("isotropic", "pure_shear"):
        a, b = serial_result.curves[test], process_result.curves[test]
        assert a.seeds == b.seeds
        for name in CURVE_NAMES:
            np.testing.assert_array_equal(a.realizations[name], b.realizations[name])
    assert process_result.provenance["executor"] == {"kind": "processes", "workers": 2}
    assert process_result.provenance["seeds"]["realizations"] == realization_seeds(7, 3)


def test_to_json_is_plain_and_complete(serial_result):
    data = json.loads(json.dumps(serial_result.to_json(), allow_nan=False))
    assert set(data) >= {"config", "curves", "failures", "fit", "model", "prediction_error", "provenance"}
    shear = data["curves"]["pure_shear"]
    assert shear["strain_name"] == "gamma" and shear["n_ok"] == 3
    assert set(shear["mean"]) == set(CURVE_NAMES) and set(shear["std"]) == set(CURVE_NAMES)
    assert shear["mean"]["sigma_dev"] == pytest.approx(list(serial_result.curves["pure_shear"].mean["sigma_dev"]))
    assert data["curves"]["isotropic"]["strain_name"] == "eps_v"
    assert data["provenance"]["biaxdem_version"]
    assert data["provenance"]["wall_seconds"] > 0
    only = json.loads(json.dumps(run_experiment(tiny_config(kind="isotropic", iso_realizations=1),
                                                workers=0).to_json()))
    assert only["curves"]["pure_shear"] is None and only["fit"] is None and only["model"] is None


# ----------------------------------------------------------------------------- failures

def _break_realization(tasks, index):
    """Make realization ``index`` fail in preparation (it cannot converge in 1e-4 s)."""
    bad = tasks[index]
    tasks[index] = RealizationTask(index=bad.index, tests=bad.tests,
                                   prepare=bad.prepare.model_copy(update={"max_time": 1e-4}))
    return tasks


def test_failed_realization_is_reported_and_statistics_use_the_rest(serial_result):
    tasks = _break_realization(make_tasks(tiny_config()), 1)
    with ProcessExecutor(2) as executor:
        results = run_ensemble(tasks, executor)
    failures = [f for r in results for f in r.failures]
    assert {(f.index, f.test, f.stage, f.error_type) for f in failures} == {
        (1, "isotropic", "prepare", "SimulationError"), (1, "pure_shear", "prepare", "SimulationError")}
    assert all(f.seed == tasks[1].seed and "did not converge" in f.message for f in failures)
    good = serial_result.curves["pure_shear"].realizations
    ens = ensemble_curves("pure_shear", results)
    assert ens.indices == [0, 2] and ens.n_ok == 2
    for name in ("sigma_v", "sigma_dev", "A_over_2B"):
        np.testing.assert_array_equal(ens.realizations[name], good[name][[0, 2]])
        np.testing.assert_allclose(ens.mean[name], good[name][[0, 2]].mean(axis=0), rtol=1e-13)
        np.testing.assert_allclose(ens.std[name], good[name][[0, 2]].std(axis=0, ddof=1), rtol=1e-12)
    iso = ensemble_curves("isotropic", results)
    assert iso.indices == [0]


def test_run_experiment_reports_failures_and_raises_when_all_fail(monkeypatch):
    real = ensemble.make_tasks
    monkeypatch.setattr(experiment, "make_tasks", lambda config: _break_realization(real(config), 0))
    result = run_experiment(tiny_config(kind="pure_shear", shear_realizations=2), workers=0)
    assert [(f.index, f.test) for f in result.failures] == [(0, "pure_shear")]
    assert result.curves["pure_shear"].indices == [1]
    assert result.to_json()["failures"][0]["error_type"] == "SimulationError"

    def all_broken(config):
        tasks = real(config)
        for k in range(len(tasks)):
            _break_realization(tasks, k)
        return tasks

    monkeypatch.setattr(experiment, "make_tasks", all_broken)
    with pytest.raises(SimulationError, match="all 2 pure_shear realizations failed.*did not converge"):
        run_experiment(tiny_config(kind="pure_shear", shear_realizations=2), workers=0)


# ----------------------------------------------------------------------------- progress and cancel

def test_progress_is_monotonic_and_reaches_one():
    fractions = []
    run_experiment(tiny_config(kind="pure_shear", shear_realizations=2), workers=0, progress=fractions.append)
    assert fractions[-1] == 1.0 and len(fractions) >= 3
    assert all(b >= a for a, b in zip(fractions, fractions[1:]))
    assert 0.0 <= fractions[0] < 1.0


#: four realizations of a 20 s pure shear: about a minute of work, so that
#: nothing can finish in the moments between the cancel and the stop
_LONG_SHEAR = dict(kind="pure_shear", shear_realizations=4,
                   pure_shear=TestConfig(test="pure_shear", strain=0.05, duration=20.0, n_records=50))


def test_cancel_stops_the_serial_ensemble_within_a_chunk():
    """Cancel pressed as soon as the first realization reports progress: the
    run raises Cancelled at the next chunk, long before that realization's
    test is done (progress counts simulated time, so this holds on any
    machine)."""
    config = tiny_config(**_LONG_SHEAR)
    fractions = []
    with pytest.raises(Cancelled):
        run_experiment(config, workers=0, progress=fractions.append, cancel=lambda: any(f > 0 for f in fractions))
    # one realization is a quarter of the work; its preparation alone is 0.5 of 20.5 s of cost
    assert fractions and max(fractions) < 0.25 * 0.5


class _RecordingExecutor(ProcessExecutor):
    """Local processes that keep the futures they hand out."""

    def __init__(self, workers):
        super().__init__(workers)
        self.futures = []

    def submit(self, fn, task):
        future = super().submit(fn, task)
        self.futures.append(future)
        return future


def test_cancel_stops_the_worker_processes():
    """Cancel pressed once a worker reports progress: every realization
    ends by Cancelled inside its worker (or never starts); none runs on to
    its result, which would take the whole minute of simulation."""
    tasks = make_tasks(tiny_config(**_LONG_SHEAR))
    fractions = []
    with _RecordingExecutor(2) as executor:
        with pytest.raises(Cancelled):
            run_ensemble(tasks, executor, progress=fractions.append, cancel=lambda: any(f > 0 for f in fractions),
                         poll_interval=0.01)
    # the pool is shut down (waited for) here: every future is settled
    assert len(executor.futures) == len(tasks)
    for future in executor.futures:
        assert future.cancelled() or isinstance(future.exception(), Cancelled), future


def test_cancel_during_the_fit_stops_the_bootstrap():
    """The cancel reaches the bootstrap of the identification: pressed at
    the tenth poll after the ensemble is done, it stops the resampling at
    once, out of 100 000 resamples (minutes of work)."""
    from solver.fit import FitOptions

    config = ExperimentConfig(
        kind="identification", n_particles=60, iso_realizations=2, shear_realizations=2, seed=1,
        isotropic=TestConfig(test="isotropic", strain=0.005, duration=0.1, n_records=20),
        pure_shear=TestConfig(test="pure_shear", strain=0.15, duration=0.5, n_records=40),
        fit=FitOptions(plateau_tolerance=100.0, anisotropy_min_saturation=0.0, min_window_points=3,
                       shear_initial_window=0.01, n_bootstrap=100_000))
    fitting, polls = [], []

    def progress(fraction: float) -> None:
        if fraction >= 0.95:  # the ensemble is done
            fitting.append(fraction)

    def cancel() -> bool:
        if fitting:
            polls.append(1)
        return len(polls) >= 10

    with pytest.raises(Cancelled, match="bootstrap resamples") as caught:
        run_experiment(config, workers=0, progress=progress, cancel=cancel)
    done = int(re.search(r"after (\d+) of 100000", str(caught.value)).group(1))
    # the bootstrap polls before each resample: it stopped at the poll that said cancel
    assert 0 < done < 10


# ----------------------------------------------------------------------------- Dask

def test_dask_cluster_gives_the_same_numbers_as_local_processes(process_result):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        result = run_experiment(tiny_config(), dask_address=cluster.scheduler_address)
    assert result.provenance["executor"]["kind"] == "dask"
    assert result.provenance["executor"]["workers"] == 2
    assert not result.failures
    for test in ("isotropic", "pure_shear"):
        a, b = process_result.curves[test], result.curves[test]
        assert a.seeds == b.seeds and a.indices == b.indices
        for name in CURVE_NAMES:
            np.testing.assert_array_equal(a.realizations[name], b.realizations[name])
            np.testing.assert_array_equal(a.mean[name], b.mean[name])
            np.testing.assert_array_equal(a.std[name], b.std[name])


def test_serial_executor_is_the_default():
    tasks = make_tasks(tiny_config(kind="isotropic", iso_realizations=1))
    (result,) = run_ensemble(tasks)
    assert set(result.curves) == {"isotropic"} and not result.failures
    assert SerialExecutor().describe()["kind"] == "serial"


# ----------------------------------------------------------------------------- snapshots

def test_default_experiment_records_snapshots_of_realization_0_only():
    default = ExperimentConfig()
    assert (default.isotropic.snapshots, default.pure_shear.snapshots) == (5, 11)
    tasks = make_tasks(ExperimentConfig(iso_realizations=2, shear_realizations=3))
    assert [[test.snapshots for _, test in t.tests] for t in tasks] == [[5, 11], [0, 0], [0]]
    # nothing else of the tests changes between realizations
    for t in tasks[1:]:
        for name, test in t.tests:
            assert test.model_copy(update={"snapshots": getattr(default, name).snapshots}) == getattr(default, name)


def test_snapshots_of_realization_0_sum_to_its_recorded_stress_and_reach_to_json():
    config = tiny_config(kind="pure_shear", shear_realizations=2,
                         pure_shear=TestConfig(test="pure_shear", strain=0.01, duration=0.2, n_records=12,
                                               snapshots=3))
    results = run_ensemble(make_tasks(config))
    assert set(results[0].snapshots) == {"pure_shear"} and results[1].snapshots == {}
    result = run_experiment(config, workers=0)
    snaps = result.snapshots["pure_shear"]
    assert set(result.snapshots) == {"pure_shear"}
    assert [s["record"] for s in snaps] == [0, 6, 12] and {s["realization"] for s in snaps} == {0}
    ens = result.curves["pure_shear"]
    assert ens.indices[0] == 0
    for snap in snaps:
        r = snap["record"]
        normal = snap["branch"] / np.linalg.norm(snap["branch"], axis=1)[:, None]
        sigma = np.einsum("c,ca,cb->ab", snap["force"], normal, snap["branch"]) / (snap["Lx"] * snap["Ly"])
        recorded = np.array([[ens.single["sigma_xx"][r], ens.single["sigma_xy"][r]],
                             [ens.single["sigma_xy"][r], ens.single["sigma_yy"][r]]])
        np.testing.assert_allclose(sigma, recorded, rtol=0, atol=1e-12 * np.trace(recorded))
        assert snap["gamma"] == ens.single["gamma"][r] and len(snap["radius"]) == config.n_particles
    data = json.loads(json.dumps(result.to_json(), allow_nan=False))
    assert data["snapshots"]["isotropic"] is None
    stored = data["snapshots"]["pure_shear"]
    assert len(stored) == 3 and stored[1]["record"] == 6 and stored[1]["realization"] == 0
    assert stored[2]["pos"] == snaps[2]["pos"].tolist() and stored[2]["force"] == snaps[2]["force"].tolist()
    assert all(isinstance(v, bool) for v in stored[0]["rattler"])
    assert len(stored[0]["branch"][0]) == 2


def test_experiment_without_snapshots_stores_none(serial_result):
    assert serial_result.snapshots == {}
    assert serial_result.to_json()["snapshots"] == {"isotropic": None, "pure_shear": None}
