"""The whole experiment in miniature: results.json, CSV files, the report, and
the model prediction along the simulated mean path."""
from __future__ import annotations

import csv
import json
import math
import re

import numpy as np
import pytest

from solver.config import ExperimentConfig
from helpers import miniature_config
from solver.config import QUICK, experiment_config
from solver.errors import ConfigError
from solver.outputs import MAIN_CURVES, reproduce
from solver.fit import FitOptions
from solver.model import integrate

PARAMETERS = ("B", "G", "s_max", "A_max", "beta_a", "A0")


def miniature() -> ExperimentConfig:
    """200 disks, 2 + 2 realizations (``helpers.miniature_config``)."""
    return miniature_config(200, 0.3, 1.0, 60, 100, n_bootstrap=20)


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    returned = reproduce(out, workers=2, progress=False, config=miniature())
    return out, returned


def test_results_json_has_the_parameters_in_si(reproduced):
    out, returned = reproduced
    data = json.loads((out / "results.json").read_text())
    assert list(data)[0] == "parameters"
    assert set(data["parameters"]) == set(PARAMETERS)
    for name in PARAMETERS:
        est = data["parameters"][name]
        assert set(est) == {"value", "stderr"}
        assert math.isfinite(est["value"]) and est["stderr"] >= 0.0
        assert est["value"] == data["fit"]["parameters"][name]["value"]
    assert data["parameter_units"]["B"] == "N/m" and data["parameter_units"]["s_max"] == "1"
    p = data["parameters"]
    # frictionless disks at p0 = 100 N/m with k = 1e4 N/m: B of the order of k/2,
    # a soft shear modulus, a small positive critical stress ratio
    assert 2000.0 < p["B"]["value"] < 10000.0
    assert 0.0 < p["G"]["value"] < p["B"]["value"]
    assert 0.0 < p["s_max"]["value"] < 0.5
    assert p["beta_a"]["value"] > 0.0 and p["A_max"]["value"] > 0.0
    assert data["fit"]["diagnostics"]["uncertainty"] == "bootstrap"
    assert data["curves"]["isotropic"]["n_ok"] == 2 and data["curves"]["pure_shear"]["n_ok"] == 2
    assert data["failures"] == []
    assert returned["files"]["report"].endswith("report.html")


def test_model_is_integrated_along_the_simulated_mean_path(reproduced):
    out, _ = reproduced
    data = json.loads((out / "results.json").read_text())
    for test, strain in (("isotropic", "eps_v"), ("pure_shear", "gamma")):
        sim = data["curves"][test]
        model = data["model"][test]
        assert model[strain] == sim["strain"]
        # starts from the simulated initial mean stress
        assert model["sigma_v"][0] == pytest.approx(sim["mean"]["sigma_v"][0], rel=1e-12)
        assert model["sigma_dev"][0] == pytest.approx(sim["mean"]["sigma_dev"][0], rel=1e-12, abs=1e-12)
        mean_v, mean_d = np.array(sim["mean"]["sigma_v"]), np.array(sim["mean"]["sigma_dev"])
        scale = mean_v.mean()
        err = data["prediction_error"][test]
        assert err["stress_scale"] == pytest.approx(scale)
        assert err["sigma_v"] == pytest.approx(np.sqrt(np.mean((np.array(model["sigma_v"]) - mean_v) ** 2)) / scale)
        assert err["sigma_dev"] == pytest.approx(np.sqrt(np.mean((np.array(model["sigma_dev"]) - mean_d) ** 2)) / scale)
    # the identified model, integrated independently along gamma with eps_v = 0
    from solver.model import ModelParameters

    params = ModelParameters(**{name: data["parameters"][name]["value"] for name in PARAMETERS})
    shear = data["curves"]["pure_shear"]
    gamma = np.array(shear["strain"])
    again = integrate(params, np.zeros_like(gamma), gamma, shear["mean"]["sigma_v"][0],
                      shear["mean"]["sigma_dev"][0], substeps=4)
    np.testing.assert_allclose(data["model"]["pure_shear"]["sigma_dev"], again["sigma_dev"], rtol=1e-12)
    # isotropic compression: the model's sigma_v is the straight line of slope 2B
    iso = data["curves"]["isotropic"]
    eps = np.array(iso["strain"])
    np.testing.assert_allclose(data["model"]["isotropic"]["sigma_v"],
                               iso["mean"]["sigma_v"][0] + 2.0 * params.B * (eps - eps[0]), rtol=1e-9)
    # a reasonable prediction where the model holds: the isotropic pressure and
    # the pure-shear deviator within 20 %
    assert data["prediction_error"]["isotropic"]["sigma_v"] < 0.2
    assert data["prediction_error"]["pure_shear"]["sigma_dev"] < 0.2
    # the pure-shear pressure is the model's known miss (the diagnosis on the page and in the report):
    # its sigma_v rises by int A d gamma while the frictionless packing's does
    # not; the recorded model A is the one that drives it
    A = np.array(data["model"]["pure_shear"]["A"])
    rise = np.array(data["model"]["pure_shear"]["sigma_v"]) - data["model"]["pure_shear"]["sigma_v"][0]
    integral = np.concatenate(([0.0], np.cumsum(0.5 * (A[1:] + A[:-1]) * np.diff(gamma))))
    np.testing.assert_allclose(rise, integral, atol=1e-3 * abs(integral[-1]))
    assert rise[-1] > 0.0


def test_csv_files_hold_the_curves(reproduced):
    out, _ = reproduced
    data = json.loads((out / "results.json").read_text())
    for test, strain in (("isotropic", "eps_v"), ("pure_shear", "gamma")):
        with open(out / f"curves_{test}.csv", newline="") as handle:
            rows = list(csv.reader(handle))
        header, body = rows[0], rows[1:]
        assert header[0] == strain and header[1] == "time"
        for name in MAIN_CURVES:
            assert {f"{name}_mean", f"{name}_std", f"{name}_single"} <= set(header)
        assert {"model_sigma_v", "model_sigma_dev"} <= set(header)
        sim = data["curves"][test]
        assert len(body) == len(sim["strain"])
        column = {name: np.array([float(r[k]) for r in body]) for k, name in enumerate(header)}
        np.testing.assert_array_equal(column[strain], sim["strain"])
        np.testing.assert_array_equal(column["sigma_dev_mean"], sim["mean"]["sigma_dev"])
        np.testing.assert_array_equal(column["sigma_v_std"], sim["std"]["sigma_v"])
        np.testing.assert_array_equal(column["sigma_v_single"], sim["single"]["sigma_v"])
    npz = np.load(out / "realizations.npz")
    assert npz["pure_shear/sigma_dev"].shape == (2, 101)
    np.testing.assert_allclose(npz["pure_shear/sigma_dev"].mean(axis=0),
                               data["curves"]["pure_shear"]["mean"]["sigma_dev"], rtol=1e-14)


def test_report_is_self_contained(reproduced):
    out, _ = reproduced
    page = (out / "report.html").read_text(encoding="utf-8")
    assert page.startswith("<!DOCTYPE html>")
    from plotly.offline import get_plotlyjs

    plotlyjs = get_plotlyjs()
    assert plotlyjs[:500] in page and plotlyjs[-500:] in page  # inlined whole
    assert page.count("Plotly.newPlot") == 6  # iso, shear, zoom, anisotropy, model, sigma_v diagnosis
    assert not re.search(r"<script[^>]*\bsrc\s*=", page, re.I)
    assert not re.search(r"<link[^>]*\bhref\s*=\s*[\"']?https?:", page, re.I)
    for text in ("Identified parameters", "s_max", "beta_a", "initial slope 2B", "initial slope 2G",
                 "eq. 21 fit", "mean ± std", "one realization",
                 # model vs simulation: sigma_v and sigma_dev on panels of their own
                 "pure shear: σ_v", "pure shear: σ_dev"):
        # figure labels sit in plotly's JSON, where non-ASCII is \u-escaped
        assert text in page or json.dumps(text)[1:-1] in page, text


def test_quick_and_default_configs():
    full = experiment_config()
    assert (full.n_particles, full.iso_realizations, full.shear_realizations) == (1000, 10, 100)
    assert full.fit == FitOptions() and full.pure_shear == ExperimentConfig().pure_shear
    quick = experiment_config(quick=True)
    assert (quick.n_particles, quick.iso_realizations, quick.shear_realizations) == (
        QUICK["n_particles"], QUICK["iso_realizations"], QUICK["shear_realizations"])
    assert experiment_config(n_particles=300, quick=True).n_particles == 300
    # explicit sizes win over --quick's, even when they equal the full-size defaults
    assert experiment_config(n_particles=1000, quick=True).n_particles == 1000
    # None leaves a field to the preset, as an unset CLI option does
    assert experiment_config(n_particles=None, quick=True).n_particles == QUICK["n_particles"]


def test_experiment_config_takes_exactly_the_fields_of_the_model():
    """Every keyword of ``experiment_config`` is an ``ExperimentConfig``
    field (declared once, in the model): any field is accepted, a name that
    is not one is a ConfigError naming it, a value out of range names the
    field and its bound."""
    assert experiment_config(p0=30.0, validation_time_scale=2.0).p0 == 30.0
    with pytest.raises(ConfigError, match="particles"):
        experiment_config(particles=300)
    with pytest.raises(ConfigError, match="iso_realizations.*greater than or equal to 1"):
        experiment_config(iso_realizations=0)
    with pytest.raises(ConfigError, match="either config or"):
        reproduce("/nonexistent/never", config=miniature(), n_particles=300)
    with pytest.raises(ValueError):
        reproduce("/nonexistent/never", config=miniature().model_copy(update={"kind": "isotropic"}))
