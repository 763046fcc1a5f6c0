"""Friction through the interfaces: packing files with spins and
spring history (format 2, version 1 still read), the CLI's --mu on prepare,
run, bench and reproduce, VTK fields, the report's statement of friction and
the experiment's separate preparation friction."""
import json
import subprocess
import sys

import numpy as np
import pytest

from solver.config import Material, PrepareConfig, TestConfig
from solver.config import ExperimentConfig
from solver.ensemble import make_tasks
from solver.measure import CURVE_NAMES
from solver.protocols import prepare, run_test
from solver.simulation import Simulation
from solver.state import FORMAT_VERSION, load_packing


@pytest.fixture(scope="module")
def sheared_frictional(tiny_packing):
    """A frictional shear stopped midway: springs and spins are non-zero."""
    p = tiny_packing.copy()
    p.material = Material(mu=0.5)
    test = TestConfig(test="pure_shear", strain=0.02, duration=0.04, n_records=8)
    sim = Simulation(p, test)
    sim.run(stop_after_step=sim.record_steps[4])
    return sim, test


def test_checkpoint_with_history_resumes_bit_identically(sheared_frictional, tiny_packing, tmp_path):
    sim, test = sheared_frictional
    assert np.any(sim.state.pair_xi[: sim.state.npairs] != 0) and np.any(sim.state.omega != 0)
    sim.save(tmp_path / "ck.npz")
    resumed = Simulation.load(tmp_path / "ck.npz").run()
    p = tiny_packing.copy()
    p.material = Material(mu=0.5)
    full = run_test(p, test)
    for name in CURVE_NAMES:
        assert np.array_equal(full[name], resumed[name]), name


def test_version1_packing_loads_frictionless_without_history(tiny_packing, tmp_path):
    path = tiny_packing.save(tmp_path / "v2.npz")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays.pop("meta")))
    assert meta["format_version"] == FORMAT_VERSION == 2
    meta["format_version"] = 1
    for key in ("mu", "k_t", "gamma_t", "gamma_r"):
        meta["material"].pop(key)
    for key in ("omega", "alpha", "pair_xi", "pair_slip"):
        arrays.pop(key)
    arrays["count"] = arrays["count"][:7]
    np.savez(tmp_path / "v1.npz", meta=np.array(json.dumps(meta)), **arrays)
    old = load_packing(tmp_path / "v1.npz")
    assert old.material.mu == 0.0 and np.all(old.state.omega == 0) and np.all(old.state.pair_xi == 0)
    test = TestConfig(test="pure_shear", strain=0.005, duration=0.01, n_records=3)
    a, b = run_test(tiny_packing, test), run_test(old, test)
    for name in CURVE_NAMES:
        assert np.array_equal(a[name], b[name]), name


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "solver", *args], capture_output=True, text=True)


def test_cli_prepare_with_friction_and_shear_frictionless_packing_with_mu(tmp_path):
    r = _cli("prepare", "--particles", "80", "--seed", "2", "--mu", "0.3", "--out", str(tmp_path / "f.npz"))
    assert r.returncode == 0, r.stderr
    frictional = load_packing(tmp_path / "f.npz")
    assert frictional.material.mu == 0.3
    r = _cli("prepare", "--particles", "80", "--seed", "2", "--out", str(tmp_path / "p.npz"))
    assert r.returncode == 0, r.stderr
    frictionless = load_packing(tmp_path / "p.npz")
    # friction during the compression leaves a looser packing
    assert frictional.packing_fraction < frictionless.packing_fraction - 0.01
    r = _cli("run", "--packing", str(tmp_path / "p.npz"), "--test", "pure_shear", "--strain", "0.02",
             "--duration", "0.05", "--records", "4", "--snapshots", "1", "--mu", "0.5",
             "--out", str(tmp_path / "run.json"))
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "run.json").read_text())
    assert doc["parameters"]["material"]["mu"] == 0.5
    assert doc["curves"]["sliding_fraction"][-1] > 0 and "force_t" in doc["snapshots"][0]
    r = _cli("run", "--packing", str(tmp_path / "p.npz"), "--test", "pure_shear", "--mu", "-1",
             "--out", str(tmp_path / "bad.json"))
    assert r.returncode == 2 and "mu" in r.stderr


def test_cli_bench_with_mu(tmp_path):
    r = _cli("bench", "--particles", "100", "--steps", "200", "--mu", "0.5", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["mu"] == 0.5 and out["particle_steps_per_s"] > 0


def test_cli_reproduce_has_mu_options():
    r = _cli("reproduce", "--help")
    assert "--mu" in r.stdout and "--prepare-mu" in r.stdout


def test_experiment_prepares_frictionless_and_tests_with_friction():
    cfg = ExperimentConfig(n_particles=50, iso_realizations=1, shear_realizations=1,
                           material=Material(mu=0.5), prepare_mu=0.0)
    task = make_tasks(cfg)[0]
    assert task.prepare.material.mu == 0.0 and task.material.mu == 0.5
    same = make_tasks(ExperimentConfig(n_particles=50, iso_realizations=1, shear_realizations=1,
                                       material=Material(mu=0.5)))[0]
    assert same.prepare.material.mu == 0.5 and same.material is None


def test_report_states_the_friction():
    from solver.report import _friction_sentence

    assert "frictionless" in _friction_sentence({"material": {}})
    text = _friction_sentence({"material": {"mu": 0.5}, "prepare_mu": 0.0})
    assert "mu = 0.5" in text and "k_t = 2857" in text and "prepared with mu = 0" in text


def test_vtk_carries_tangential_force_sliding_and_spin(small_packing, tmp_path):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    from solver.export import write_vtk

    p = small_packing.copy()
    p.material = Material(mu=0.3)
    _, snaps = run_test(p, TestConfig(test="pure_shear", strain=0.02, duration=0.05, n_records=4, snapshots=2),
                        return_snapshots=True)
    files = write_vtk(snaps, tmp_path)

    def read(path):
        reader = vtk.vtkXMLUnstructuredGridReader()
        reader.SetFileName(str(path))
        reader.Update()
        return reader.GetOutput()

    snap = snaps[-1]
    cells = read(files["contacts"][-1]).GetCellData()
    np.testing.assert_allclose(vtk_to_numpy(cells.GetArray("force_t")), snap["force_t"])
    np.testing.assert_allclose(vtk_to_numpy(cells.GetArray("force_total")), np.hypot(snap["force"], snap["force_t"]))
    np.testing.assert_array_equal(vtk_to_numpy(cells.GetArray("sliding")), snap["sliding"].astype(float))
    assert snap["sliding"].any()
    points = read(files["particles"][-1]).GetPointData()
    np.testing.assert_allclose(vtk_to_numpy(points.GetArray("omega")), snap["omega"])
