"""Validation paths on the DEM: the built-in paths run as ensembles on the
identification's packings, in miniature, and their outputs; the physics each
path must show (reversal changes the sign of sigma_dev, the drained biaxial
test holds sigma_xx at p0)."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from helpers import miniature_config
from solver.config import ExperimentConfig, StrainLeg, TestConfig, ValidationPath
from solver.errors import ConfigError
from solver.outputs import reproduce
from solver.config import VALIDATION_NAMES, parse_validation_names
from solver.protocols import run_test
from solver.validation import control_arrays


def miniature(**overrides) -> ExperimentConfig:
    """The identification miniature plus all five validation paths at ten
    times their default rate (tiny and fast; not quasi-static)."""
    fields = dict(validation=[ValidationPath(name=name, n_records=80) for name in VALIDATION_NAMES],
                  validation_realizations=2, validation_time_scale=0.1)
    fields.update(overrides)
    return miniature_config(150, 0.3, 1.0, 60, 100, n_bootstrap=20, **fields)


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("validation")
    return out, reproduce(out, workers=2, progress=False, config=miniature())


def test_every_path_has_curves_model_error_and_band_in_results_json(reproduced):
    out, _ = reproduced
    data = json.loads((out / "results.json").read_text())
    assert list(data["validation"]) == list(VALIDATION_NAMES)
    for name, path in data["validation"].items():
        assert path["model_error"] is None, (name, path["model_error"])
        curves, model = path["curves"], path["model"]
        assert curves["n_ok"] == 2 and len(curves["strain"]) == len(model["sigma_v"]) == 81
        assert set(path["error"]) >= {"sigma_v", "sigma_dev", "stress_scale"}
        assert all(0.0 <= v <= 1.0 for v in path["within_band"].values())
        # the model starts from the simulated mean state
        assert model["sigma_v"][0] == pytest.approx(curves["mean"]["sigma_v"][0], rel=1e-12)
    assert "eps_v" in data["validation"]["biaxial"]["error"]
    assert data["validation"]["biaxial"]["curves"]["strain_name"] == "eps_yy"
    assert data["validation"]["iso_after_shear"]["curves"]["strain_name"] == "path_strain"
    for name in ("isotropic", "pure_shear"):
        assert set(data["prediction_error"][name]["within_band"]) == {"sigma_v", "sigma_dev"}


def test_validation_csv_and_report_sections(reproduced):
    out, returned = reproduced
    for name in VALIDATION_NAMES:
        with open(out / f"validation_{name}.csv") as fh:
            rows = list(csv.reader(fh))
        header = rows[0]
        assert header[:2] == [returned["validation"][name]["curves"]["strain_name"], "time"]
        assert "sigma_dev_mean" in header and "sigma_dev_std" in header and "model_sigma_dev" in header
        assert len(rows) == 82
    report = (out / "report.html").read_text()
    for name in VALIDATION_NAMES:
        assert f"Validation path {name}" in report and f"{name} (validation)" in report
    assert "Diagnosis: σ_v in pure shear" in report
    # the anisotropy figure's construction lines (trace names in plotly's escaped JSON)
    assert "saturation A_max\\u002f(2B)" in report and "initial slope \\u03b2_a A_max\\u002f(2B)" in report


def test_reversal_changes_the_sign_of_sigma_dev_in_dem_and_model(reproduced):
    _, returned = reproduced
    path = returned["validation"]["shear_reversal"]
    gamma = np.array(path["curves"]["strain"])
    sd = np.array(path["curves"]["mean"]["sigma_dev"])
    model_sd = np.array(path["model"]["sigma_dev"])
    turn = int(np.argmax(gamma))
    # records are evenly spaced in time: the turning point lies between two of them
    assert gamma[turn] == pytest.approx(0.05, rel=0.01) and gamma[-1] == pytest.approx(-0.05, rel=1e-9)
    assert sd[turn] > 0.02 * 100 and sd[-1] < -0.02 * 100
    assert model_sd[turn] > 0 and model_sd[-1] < 0


def test_cyclic_path_visits_both_amplitudes_three_times(reproduced):
    _, returned = reproduced
    gamma = np.array(returned["validation"]["cyclic_shear"]["curves"]["strain"])
    assert gamma.max() == pytest.approx(0.02, rel=0.01) and gamma.min() == pytest.approx(-0.02, rel=0.01)
    turns = np.flatnonzero(np.diff(np.sign(np.diff(gamma))) != 0)
    assert len(turns) == 7  # +a, then -a, +a three times, and back to 0


def test_drained_biaxial_holds_sigma_xx_at_p0(small_packing):
    """The default box of a stress-controlled axis (1e-3 of the particle
    mass, gamma_L = 10 N s/m, as in the preparation) holds sigma_xx at p0
    along the default biaxial path while y is compressed by 5 % and loads:
    RMS deviation below 1 % of p0 and 95 % of the records within 2 %
    (measured on these 200 disks: 0.61 % and 1.3 %).  Not every record: a
    200-disk packing slips (sigma_yy drops by 10 %, the kinetic energy jumps
    tenfold within one record) and the box lags such an avalanche by a few
    percent (measured 4 %); the validate tier checks every record on 1000
    disks.  sigma_yy jumps too, so its mean over the second half is checked,
    not its last value."""
    leg = ValidationPath(name="biaxial").resolved_legs(p0=100.0)
    assert leg == [StrainLeg(d_eps_yy=0.05, sigma_xx=100.0, duration=2.5)]
    curves = run_test(small_packing.copy(), TestConfig(legs=leg, n_records=100))
    deviation = np.abs(curves["sigma_xx"] - 100.0)
    assert np.sqrt(np.mean(deviation ** 2)) < 1.0 and np.percentile(deviation, 95) < 2.0
    assert curves["eps_yy"][-1] == pytest.approx(0.05, rel=1e-9)
    assert np.mean(curves["sigma_yy"][50:]) > 105.0


def test_control_arrays_free_the_stress_controlled_axis():
    legs = [StrainLeg(d_eps_xx=0.01, d_eps_yy=-0.01, duration=1.0),
            StrainLeg(d_eps_yy=0.02, sigma_xx=120.0, duration=1.0)]
    dt = 0.01
    time = np.linspace(0.0, 2.0, 21)
    eps = np.linspace(0, 0.02, 21)
    exx, eyy, txx, tyy = control_arrays(legs, time, dt, eps, -eps)
    first = time <= 1.0 + 1e-12  # a point at the end of leg 0 belongs to it
    assert np.all(np.isfinite(exx[first])) and np.all(np.isnan(exx[~first]))
    assert np.all(txx[~first] == 120.0) and np.all(np.isnan(txx[first]))
    assert np.all(np.isfinite(eyy)) and np.all(np.isnan(tyy))


def test_path_names_and_custom_paths_are_validated():
    assert parse_validation_names("all") == VALIDATION_NAMES
    assert parse_validation_names("biaxial, shear_reversal,biaxial") == ("biaxial", "shear_reversal")
    with pytest.raises(ConfigError, match="allowed: all, or a comma-separated list of shear_reversal"):
        parse_validation_names("biaxal")
    with pytest.raises(ValueError, match="not built in"):
        ValidationPath(name="my_path")
    with pytest.raises(ValueError, match="is a built-in path"):
        ValidationPath(name="biaxial", legs=[StrainLeg(d_eps_yy=0.01, duration=1.0)])
    custom = ValidationPath(name="my_path", legs=[StrainLeg(d_eps_xx=0.01, d_eps_yy=-0.01, duration=1.0),
                                                  StrainLeg(d_eps_xx=-0.01, d_eps_yy=0.01, duration=1.0)])
    assert custom.abscissa == "gamma"
    with pytest.raises(ValueError, match="unique"):
        miniature(validation=[ValidationPath(name="biaxial"), ValidationPath(name="biaxial")])
    with pytest.raises(ValueError, match="kind='identification'"):
        miniature(kind="pure_shear")
    config = miniature(validation=[custom])
    assert config.tests[-1] == "my_path" and config.test_config("my_path").legs == custom.legs


def test_every_variant_is_ranked_on_every_curve_set(reproduced):
    """results.json ``models``: each variant's parameters, prediction and
    error figures on the two identification tests and all five paths; the
    selected variant (paper, the default) is the one in ``model`` and
    ``validation``; the report carries the ranking and every variant's curve."""
    from solver.config import MODEL_VARIANTS

    out, _ = reproduced
    data = json.loads((out / "results.json").read_text())
    models = data["models"]
    sets = ["isotropic", "pure_shear", *VALIDATION_NAMES]
    assert models["selected"] == "paper" and models["curve_sets"] == sets
    assert list(models["variants"]) == list(MODEL_VARIANTS)
    for name, entry in models["variants"].items():
        assert set(entry["errors"]) == set(sets), name
        assert entry["errors"]["pure_shear"]["calibrated"] and not entry["errors"]["biaxial"]["calibrated"]
        assert "sign_agrees" in entry["errors"]["biaxial"]["eps_v"]
        assert "eps_v" not in entry["errors"]["shear_reversal"]
    paper = models["variants"]["paper"]
    assert paper["predictions"]["shear_reversal"]["sigma_v"] == data["validation"]["shear_reversal"]["model"]["sigma_v"]
    assert paper["predictions"]["pure_shear"]["sigma_v"] == data["model"]["pure_shear"]["sigma_v"]
    # every variant but paper starts each curve set from its own first A_c record
    for name in sets:
        first = (data["validation"].get(name) or {}).get("curves") or data["curves"][name]
        assert models["variants"]["elastic_coupling"]["A0"][name] == first["mean"]["A_c"][0]
        assert paper["A0"][name] == data["fit"]["parameters"]["A0"]["value"]
    dil = models["variants"]["dilatancy"]["parameters"]
    assert dil["D"]["source"] == "calibrated" and dil["D"]["stderr"] is not None
    report = (out / "report.html").read_text()
    assert "Model variants: ranking on every curve set" in report and "variant dilatancy" in report


def test_refit_from_the_saved_curves_reproduces_the_experiment(reproduced, tmp_path):
    """``biaxdem refit DIR``: the saved realizations identified again give the
    same parameters and the same ranking; ``--model`` selects another variant
    for ``model`` and ``validation`` without simulating."""
    from solver.cli import main

    out, _ = reproduced
    saved = json.loads((out / "results.json").read_text())
    assert main(["refit", str(out), "--out", str(tmp_path / "same")]) == 0
    again = json.loads((tmp_path / "same" / "results.json").read_text())
    assert again["fit"] == saved["fit"]
    for name, entry in saved["models"]["variants"].items():
        assert again["models"]["variants"][name]["parameters"] == entry["parameters"], name
        assert again["models"]["variants"][name]["errors"] == entry["errors"], name
    assert main(["refit", str(out), "--out", str(tmp_path / "dil"), "--model", "dilatancy"]) == 0
    dil = json.loads((tmp_path / "dil" / "results.json").read_text())
    assert dil["models"]["selected"] == "dilatancy" and dil["config"]["fit"]["model"] == "dilatancy"
    assert (dil["validation"]["biaxial"]["model"]["sigma_v"]
            == saved["models"]["variants"]["dilatancy"]["predictions"]["biaxial"]["sigma_v"])
    assert main(["refit", str(out), "--out", str(tmp_path / "bad"), "--calibrate-on", "nowhere"]) == 2
