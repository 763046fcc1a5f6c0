"""The ``biaxdem`` subcommands end to end, as users run them: the installed
console script in a subprocess, at small N, and the physics of what they
write (the prepared packing at the asked pressure, the element test's
strain path and stress, the experiment's identified parameters against its
own curves)."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solver.cli import _experiment_config, _parser
from solver.config import QUICK, ExperimentConfig, PrepareConfig, experiment_config
from solver.measure import stress_tensor
from solver.state import load_packing

#: the console script of this environment (next to its python, as pip installs it)
BIAXDEM = Path(sys.executable).parent / "biaxdem"
P0 = 50.0  # not the default 100 N/m: the option must reach the preparation


def biaxdem(*args, cwd) -> subprocess.CompletedProcess:
    result = subprocess.run([str(BIAXDEM), *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=600)
    assert result.returncode == 0, result.stderr
    return result


@pytest.fixture(scope="module")
def packing_file(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "pack.npz"
    result = biaxdem("prepare", "--particles", 100, "--seed", 3, "--p0", P0, "--out", out, cwd=out.parent)
    assert f"wrote {out}" in result.stdout
    return out


def test_prepare_writes_a_packing_at_the_asked_pressure(packing_file):
    packing = load_packing(packing_file)
    assert packing.n == 100
    assert packing.provenance["prepare"]["seed"] == 3
    # measured again from the saved state: each axis at p0 within the preparation's tolerance
    # (the shear stress is not controlled: a finite packing keeps a small one)
    sigma = stress_tensor(packing.state, packing.material)
    rtol = PrepareConfig().pressure_rtol
    assert abs(sigma[0, 0] - P0) <= rtol * P0 and abs(sigma[1, 1] - P0) <= rtol * P0
    # a jammed frictionless packing: dense, well above the random gas it started from
    assert 0.8 < packing.provenance["diagnostics"]["packing_fraction"] < 0.9


@pytest.mark.parametrize("test, strain", [("pure_shear", 0.02), ("isotropic", 0.002)])
def test_run_follows_the_strain_path_from_the_packing(packing_file, tmp_path, test, strain):
    out = tmp_path / "run.json"
    biaxdem("run", "--packing", packing_file, "--test", test, "--strain", strain, "--duration", 0.2,
            "--records", 15, "--snapshots", 2, "--out", out, cwd=tmp_path)
    data = json.loads(out.read_text())
    c = {name: np.asarray(values) for name, values in data["curves"].items()}
    assert data["parameters"]["test"]["n_records"] == 15 and len(c["time"]) == 16  # the start and 15 records
    assert len(data["snapshots"]) == 2
    # starts from the prepared state: isotropic at p0, no deviator to speak of
    assert abs(c["sigma_v"][0] - P0) <= PrepareConfig().pressure_rtol * P0
    assert abs(c["sigma_dev"][0]) < 0.01 * P0
    if test == "pure_shear":
        # eps_xx = -eps_yy = gamma: constant area, the deviator grows with gamma
        assert c["gamma"][-1] == pytest.approx(strain, rel=1e-12)
        assert np.max(np.abs(c["eps_v"])) < 1e-12
        assert c["sigma_dev"][-1] > 0.05 * P0
    else:
        # eps_xx = eps_yy = eps_v: the pressure rises, no shear
        assert c["eps_v"][-1] == pytest.approx(strain, rel=1e-12)
        assert np.max(np.abs(c["gamma"])) < 1e-12
        assert c["sigma_v"][-1] > 1.1 * P0


#: a 60-disk identification of a few seconds: short tests, and fit options
#: loosened so that so few disks still identify (seed 1 does)
TINY_EXPERIMENT = {
    "n_particles": 60, "iso_realizations": 2, "shear_realizations": 2, "seed": 1,
    "isotropic": {"test": "isotropic", "strain": 0.005, "duration": 0.1, "n_records": 20},
    "pure_shear": {"test": "pure_shear", "strain": 0.15, "duration": 0.5, "n_records": 40},
    "fit": {"plateau_tolerance": 100.0, "anisotropy_min_saturation": 0.0, "n_bootstrap": 20,
            "min_window_points": 3, "shear_initial_window": 0.01},
}


def test_reproduce_identifies_the_model_from_its_own_curves(tmp_path):
    config_file = tmp_path / "experiment.json"
    config_file.write_text(json.dumps(TINY_EXPERIMENT))
    out = tmp_path / "out"
    result = biaxdem("reproduce", "--config", config_file, "--out", out, "--workers", 0, cwd=tmp_path)
    assert f"wrote {out / 'results.json'}" in result.stdout
    results = json.loads((out / "results.json").read_text())
    assert results["config"] == ExperimentConfig(**TINY_EXPERIMENT).model_dump(mode="json")
    params = results["parameters"]
    assert set(params) == {"B", "G", "s_max", "A_max", "beta_a", "A0"}
    assert all(np.isfinite(p["value"]) and np.isfinite(p["stderr"]) and p["stderr"] >= 0 for p in params.values())
    assert params["B"]["value"] > 0 and params["G"]["value"] > 0 and 0 < params["s_max"]["value"] < 1
    # B is half the slope of the mean isotropic curve the CSV holds (the whole loading curve, eq. 14)
    with open(out / "curves_isotropic.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    eps_v = np.array([float(r["eps_v"]) for r in rows])
    sigma_v = np.array([float(r["sigma_v_mean"]) for r in rows])
    assert params["B"]["value"] == pytest.approx(np.polyfit(eps_v, sigma_v, 1)[0] / 2, rel=1e-9)
    assert (out / "report.html").stat().st_size > 0 and (out / "curves_pure_shear.csv").is_file()


def test_reproduce_refuses_config_with_the_options_it_replaces(tmp_path):
    config_file = tmp_path / "experiment.json"
    config_file.write_text(json.dumps(TINY_EXPERIMENT))
    result = subprocess.run([str(BIAXDEM), "reproduce", "--config", str(config_file), "--out", str(tmp_path),
                             "--quick", "--particles", "80"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert "give it without --particles, --quick" in result.stderr


def test_experiment_options_make_the_experiment_config():
    """reproduce's options map onto ExperimentConfig's fields, with --quick's
    preset under them (what the subprocess runs, without running it)."""
    args = _parser().parse_args(["reproduce", "--out", "x", "--quick", "--particles", "80", "--validate",
                                 "biaxial,shear_reversal", "--mu", "0.3", "--prepare-mu", "0"])
    config = _experiment_config(args)
    assert config == experiment_config(quick=True, validate=("biaxial", "shear_reversal"), n_particles=80,
                                       material={"mu": 0.3}, prepare_mu=0.0)
    assert config.n_particles == 80 and config.shear_realizations == QUICK["shear_realizations"]
    assert [path.name for path in config.validation] == ["biaxial", "shear_reversal"]
    assert config.material.mu == 0.3 and config.prepare_material.mu == 0.0


def test_bench_is_a_one_thread_figure_unless_asked(tmp_path):
    """``biaxdem bench`` times one thread by default (a per-core figure that
    does not depend on what the other cores do: with the OpenMP default of
    all cores and another core busy, each parallel region of a step waits
    for the thread the scheduler parked), ``--threads N`` asks for N, and
    the caller's thread count is restored afterwards."""
    from solver import _core
    from solver.bench import run_bench

    out = biaxdem("bench", "--particles", "100", "--steps", "50", "--json", cwd=tmp_path)
    assert json.loads(out.stdout.strip().splitlines()[-1])["threads"] == 1
    before = _core.max_threads()
    try:
        _core.set_num_threads(2)
        assert run_bench(100, 50)["threads"] == 1
        assert _core.max_threads() == 2
        if _core.build_info()["openmp"]:
            assert run_bench(100, 50, threads=2)["threads"] == 2
    finally:
        _core.set_num_threads(before)


def test_prepare_dt_divisor_is_the_preparations_only(tmp_path):
    out = tmp_path / "fast.npz"
    biaxdem("prepare", "--particles", 100, "--seed", 3, "--dt-divisor", 10, "--out", out, cwd=tmp_path)
    packing = load_packing(out)
    assert packing.provenance["prepare"]["dt_divisor"] == 10.0
    assert packing.numerics.dt_divisor == 50.0 and packing.numerics.dt is None
