"""Bad inputs give clear errors naming the field and the range; blow-ups
stop with the step and what to change; nothing crashes."""
import json
import subprocess
import sys

import numpy as np
import pytest

from solver.config import Material, Numerics, PrepareConfig, TestConfig, validate
from solver.errors import ConfigError, PackingFileError, SimulationError
from solver.protocols import run_test
from solver.state import load_packing


@pytest.mark.parametrize("model, fields, names", [
    (Material, {"k": -1.0}, ["k", "greater than 0"]),
    (Material, {"r_min": 8e-3, "r_max": 7e-3}, ["r_min", "r_max"]),
    (Material, {"gamma_p": 50.0}, ["gamma_p", "overdamped"]),
    (PrepareConfig, {"n_particles": 0}, ["n_particles", "greater than or equal to 2"]),
    (PrepareConfig, {"numerics": {"dt": 1e-3}}, ["numerics.dt", "stability", "allowed range"]),
    (TestConfig, {"strain": 5.0}, ["strain", "less than or equal to 1"]),
    (TestConfig, {"test": "triaxial"}, ["test", "isotropic"]),
])
def test_bad_parameters_name_the_field(model, fields, names):
    with pytest.raises(ConfigError) as info:
        validate(model, **fields)
    for name in names:
        assert name in str(info.value)


def test_dt_above_stability_named_with_range():
    with pytest.raises(ConfigError, match=r"numerics.dt = 0.001 s .* allowed range \(0, "):
        Numerics(dt=1e-3).check(Material())


def test_malformed_packing_files(tmp_path, tiny_packing):
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"this is not a zip file")
    with pytest.raises(PackingFileError, match="not a biaxdem packing"):
        load_packing(garbage)
    with pytest.raises(PackingFileError, match="does not exist"):
        load_packing(tmp_path / "missing.npz")
    arrays = dict(np.load(tiny_packing.save(tmp_path / "good.npz")))
    bad = dict(arrays)
    del bad["radius"]
    np.savez(tmp_path / "noradius.npz", **bad)
    with pytest.raises(PackingFileError, match="radius"):
        load_packing(tmp_path / "noradius.npz")
    bad = dict(arrays, pos=arrays["pos"][:, :1].copy())
    np.savez(tmp_path / "shape.npz", **bad)
    with pytest.raises(PackingFileError, match="'pos' has shape"):
        load_packing(tmp_path / "shape.npz")
    pos = arrays["pos"].copy()
    pos[0, 0] = np.nan
    np.savez(tmp_path / "nan.npz", **dict(arrays, pos=pos))
    with pytest.raises(PackingFileError, match="non-finite"):
        load_packing(tmp_path / "nan.npz")
    meta = json.loads(str(arrays["meta"]))
    meta["material"]["k"] = -5
    np.savez(tmp_path / "param.npz", **dict(arrays, meta=np.array(json.dumps(meta))))
    with pytest.raises(PackingFileError, match="invalid parameters"):
        load_packing(tmp_path / "param.npz")


def test_violent_compression_stops_with_actionable_error(tiny_packing):
    with pytest.raises(SimulationError) as info:
        run_test(tiny_packing, TestConfig(test="isotropic", strain=0.4, duration=0.005))
    msg = str(info.value)
    assert "overlap" in msg and "at step" in msg and "raise material.k" in msg
    assert info.value.step > 0


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "solver", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


def test_cli_prepare_run_and_errors(tmp_path):
    pack = tmp_path / "p.npz"
    r = run_cli("prepare", "--particles", "60", "--seed", "2", "--out", str(pack))
    assert r.returncode == 0, r.stderr
    p = float(r.stdout.split(" p=")[1].split()[0])
    assert abs(p - 100.0) <= 0.1
    out = tmp_path / "run.json"
    r = run_cli("run", "--packing", str(pack), "--test", "pure_shear", "--strain", "0.01",
                "--duration", "0.01", "--records", "5", "--out", str(out))
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert len(doc["curves"]["gamma"]) == 6
    assert doc["curves"]["gamma"][-1] == pytest.approx(0.01)
    assert doc["parameters"]["test"]["test"] == "pure_shear"
    assert doc["provenance"]["packing"]["seed"] == 2
    r = run_cli("prepare", "--particles", "0", "--out", str(tmp_path / "x.npz"))
    assert r.returncode == 2 and "n_particles" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("prepare", "--k", "-3", "--out", str(tmp_path / "x.npz"))
    assert r.returncode == 2 and "k" in r.stderr and "greater than 0" in r.stderr
    (tmp_path / "bad.npz").write_text("nope")
    r = run_cli("run", "--packing", str(tmp_path / "bad.npz"), "--test", "isotropic", "--out", str(out))
    assert r.returncode == 2 and "not a biaxdem packing" in r.stderr and "Traceback" not in r.stderr
