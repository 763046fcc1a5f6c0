"""Resume at realization granularity: an experiment
interrupted after some realizations finished keeps them, computes only the
rest when run again with the same realization store, and gives the same
results as an uninterrupted run, bit for bit."""
from __future__ import annotations

import numpy as np
import pytest

from solver.config import ExperimentConfig, TestConfig
from solver.ensemble import make_tasks, run_ensemble, run_realization
from solver.errors import Cancelled
from solver.experiment import run_experiment
from solver.fit import FitOptions
from solver.resume import RealizationStore


def tiny_identification(**changes) -> ExperimentConfig:
    """60 disks, 2 + 3 realizations of short tests (the service tests' tiny run),
    snapshots on realization 0."""
    fields = dict(kind="identification", n_particles=60, iso_realizations=2, shear_realizations=3, seed=1,
                  isotropic=TestConfig(test="isotropic", strain=0.005, duration=0.1, n_records=20, snapshots=2),
                  pure_shear=TestConfig(test="pure_shear", strain=0.15, duration=0.5, n_records=40, snapshots=3),
                  fit=FitOptions(plateau_tolerance=100.0, anisotropy_min_saturation=0.0, n_bootstrap=20,
                                 min_window_points=3, shear_initial_window=0.01))
    fields.update(changes)
    return ExperimentConfig(**fields)


def _without_wall(doc: dict) -> dict:
    """A result document without what legitimately differs between runs
    (wall times, resume counts): the provenance, and the time the model
    variants took."""
    doc = dict(doc)
    doc.pop("provenance")
    if doc.get("models"):
        doc["models"] = {key: value for key, value in doc["models"].items() if key not in ("seconds", "cpu_seconds")}
    return doc


@pytest.fixture(scope="module")
def uninterrupted():
    return run_experiment(tiny_identification(), workers=0).to_json()


def test_interrupted_experiment_resumes_with_the_same_results(tmp_path, uninterrupted):
    store = RealizationStore(tmp_path / "realizations")

    def crash_after_two() -> bool:  # the "crash": once two realizations are on disk
        return len(list(store.directory.glob("*.npz"))) >= 2 if store.directory.exists() else False

    with pytest.raises(Cancelled):
        run_experiment(tiny_identification(), workers=0, cancel=crash_after_two, realization_store=store)
    assert len(list(store.directory.glob("*.npz"))) == 2

    resumed = run_experiment(tiny_identification(), workers=0, realization_store=store)
    assert resumed.provenance["resumed_realizations"] == 2
    assert [r["resumed"] for r in resumed.provenance["realizations"]] == [True, True, False]
    doc = resumed.to_json()
    assert _without_wall(doc) == _without_wall(uninterrupted)  # curves, fit, model, snapshots
    assert doc["snapshots"]["pure_shear"] and doc["fit"] is not None

    # and a third run reuses every realization, still with the same results
    again = run_experiment(tiny_identification(), workers=0, realization_store=store)
    assert again.provenance["resumed_realizations"] == 3
    assert _without_wall(again.to_json()) == _without_wall(uninterrupted)


def test_uninterrupted_run_reports_no_resumed_realizations(uninterrupted):
    assert uninterrupted["provenance"]["resumed_realizations"] == 0
    assert not any(r["resumed"] for r in uninterrupted["provenance"]["realizations"])


def test_stored_realization_is_the_computed_one_exactly(tmp_path):
    task = make_tasks(tiny_identification())[0]
    computed = run_realization(task)
    store = RealizationStore(tmp_path)
    store.save(task, computed)
    loaded = store.load(task)
    assert loaded.resumed and (loaded.index, loaded.seed) == (computed.index, computed.seed)
    assert loaded.packing == computed.packing and loaded.failures == computed.failures
    assert set(loaded.curves) == set(computed.curves) == {"isotropic", "pure_shear"}
    for test, curves in computed.curves.items():
        assert list(loaded.curves[test]) == list(curves)
        for name, values in curves.items():
            np.testing.assert_array_equal(loaded.curves[test][name], values)
            assert loaded.curves[test][name].dtype == np.asarray(values).dtype
    for test, snaps in computed.snapshots.items():
        assert len(loaded.snapshots[test]) == len(snaps)
        for mine, theirs in zip(loaded.snapshots[test], snaps):
            assert list(mine) == list(theirs)
            for field, value in theirs.items():
                if isinstance(value, np.ndarray):
                    assert mine[field].dtype == value.dtype, field
                    np.testing.assert_array_equal(mine[field], value)
                else:
                    assert mine[field] == value and type(mine[field]) in (type(value), float), field


def test_store_never_gives_another_experiments_realization(tmp_path):
    store = RealizationStore(tmp_path)
    task = make_tasks(tiny_identification())[0]
    store.save(task, run_realization(task))
    other_seed = make_tasks(tiny_identification(seed=2))[0]
    other_test = make_tasks(tiny_identification(isotropic=TestConfig(test="isotropic", strain=0.006,
                                                                     duration=0.1, n_records=20)))[0]
    assert store.load(task) is not None
    assert store.load(other_seed) is None and store.load(other_test) is None


def test_damaged_store_file_is_computed_again(tmp_path):
    tasks = make_tasks(tiny_identification(kind="isotropic", iso_realizations=1))
    store = RealizationStore(tmp_path)
    (first,) = run_ensemble(tasks, store=store)
    (path,) = tmp_path.glob("*.npz")
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])  # torn by hand
    assert store.load(tasks[0]) is None
    (again,) = run_ensemble(tasks, store=store)
    assert not again.resumed
    np.testing.assert_array_equal(again.curves["isotropic"]["sigma_v"], first.curves["isotropic"]["sigma_v"])
    assert store.load(tasks[0]) is not None  # rewritten whole


def test_stored_realizations_are_not_submitted_again(tmp_path):
    tasks = make_tasks(tiny_identification(kind="isotropic", iso_realizations=2))
    store = RealizationStore(tmp_path)
    run_ensemble(tasks, store=store)

    class Refusing:
        def bind(self, cancel, listener):
            pass

        def submit(self, fn, task):
            raise AssertionError(f"realization {task.index} was submitted again")

        def poll_progress(self):
            return {}

        def stop(self):
            pass

    results = run_ensemble(tasks, Refusing(), store=store)
    assert [r.resumed for r in results] == [True, True]
