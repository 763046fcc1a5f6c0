"""Parameter studies: grid expansion, one pool of work, reuse of computed
points, power-law fits, and a point equal to the same experiment run alone."""
from __future__ import annotations

import json

import numpy as np
import pytest

from helpers import miniature_config
from solver.cli import main
from solver.config import ExperimentConfig
from solver.errors import ConfigError
from solver.experiment import run_experiment
from solver.study import StudyConfig, power_law_fit, run_study, write_study


def base(**overrides) -> ExperimentConfig:
    return miniature_config(120, 0.2, 0.8, 40, 80, n_bootstrap=10, **overrides)


def test_grid_is_the_product_of_the_axes_with_dotted_paths():
    config = StudyConfig(base=base(), vary=[{"field": "p0", "values": [50, 100]},
                                            {"field": "material.r_max", "values": [6e-3, 7.4e-3, 8e-3]}])
    points = config.points()
    assert [tuple(v.values()) for v, _ in points] == [(50.0, 6e-3), (50.0, 7.4e-3), (50.0, 8e-3),
                                                     (100.0, 6e-3), (100.0, 7.4e-3), (100.0, 8e-3)]
    for values, point in points:
        assert point.p0 == values["p0"] and point.material.r_max == values["material.r_max"]
        assert point.material.k == base().material.k and point.seed == 0
    optional = StudyConfig(base=base(), vary=[{"field": "pure_shear.strain", "values": [0.1, 0.2]}]).points()
    assert [p.pure_shear.strain for _, p in optional] == [0.1, 0.2]
    ints = StudyConfig(base=base(), vary=[{"field": "n_particles", "values": [100, 200]}]).points()
    assert [p.n_particles for _, p in ints] == [100, 200] and isinstance(ints[0][1].n_particles, int)


@pytest.mark.parametrize("vary, match", [
    ([{"field": "p1", "values": [1]}], "not a field"),
    ([{"field": "material.colour", "values": [1]}], "no 'colour' in Material"),
    ([{"field": "kind", "values": [1]}], "not a numeric field"),
    ([{"field": "n_particles", "values": [100.5]}], "integer field"),
    ([{"field": "p0", "values": [10, 10]}], "distinct"),
    ([{"field": "p0", "values": [-1]}], "p0"),
    ([{"field": "material.r_min", "values": [1.0]}], "r_min"),
])
def test_bad_axes_are_refused_naming_the_field(vary, match):
    with pytest.raises((ValueError, ConfigError), match=match):
        StudyConfig(base=base(), vary=vary)


def test_power_law_fit_recovers_known_exponents():
    x = np.array([10.0, 30.0, 100.0, 300.0, 1000.0])
    exact = power_law_fit(x, 3.0 * x ** 0.5)
    assert exact["exponent"] == pytest.approx(0.5, abs=1e-12) and exact["prefactor"] == pytest.approx(3.0)
    rng = np.random.default_rng(1)
    z = []
    for _ in range(200):
        y = 3.0 * x ** -0.25 * np.exp(rng.normal(0, 0.05, x.size))
        fit = power_law_fit(x, y, yerr=0.05 * y)
        z.append((fit["exponent"] + 0.25) / fit["exponent_stderr"])
    z = np.abs(np.array(z))
    assert 0.5 < np.median(z) < 0.9  # calibrated stderrs: median |z| = 0.674
    assert power_law_fit(x, -x) is None and power_law_fit([1.0], [2.0]) is None


@pytest.fixture(scope="module")
def studied(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    config = StudyConfig(base=base(), vary=[{"field": "p0", "values": [50.0, 100.0, 200.0]}])
    return out, config, run_study(config, out_dir=out, workers=2)


def test_all_points_share_one_pool_and_one_equals_its_experiment_alone(studied):
    out, config, result = studied
    assert result.provenance["realizations_run"] == 3 * 2 and result.provenance["reused_points"] == 0
    alone = run_experiment(config.points()[1][1], workers=2).to_json()
    point = result.points[1]
    for name, est in point["parameters"].items():
        assert est["value"] == alone["fit"]["parameters"][name]["value"], name
    assert point["errors"]["pure_shear"]["sigma_v"] == alone["prediction_error"]["pure_shear"]["sigma_v"]
    # prepared state: denser and better connected at higher pressure
    z = [p["state"]["coordination_nonrattler"] for p in result.points]
    phi = [p["state"]["packing_fraction"] for p in result.points]
    assert z[0] < z[1] < z[2] and phi[0] < phi[1] < phi[2]
    assert all(p["wall_seconds"] > 0 for p in result.points)


def test_computed_points_are_reused_and_only_new_ones_run(studied):
    out, config, first = studied
    again = run_study(config, out_dir=out, workers=2)
    assert again.provenance["reused_points"] == 3 and again.provenance["realizations_run"] == 0
    assert [p["parameters"] for p in again.points] == [p["parameters"] for p in first.points]
    wider = StudyConfig(base=base(), vary=[{"field": "p0", "values": [50.0, 100.0, 200.0, 400.0]}])
    extended = run_study(wider, out_dir=out, workers=2)
    assert extended.provenance["reused_points"] == 3 and extended.provenance["realizations_run"] == 2
    assert extended.points[1]["parameters"] == first.points[1]["parameters"]
    # a changed base (another seed) is a different point
    other = StudyConfig(base=base(seed=1), vary=[{"field": "p0", "values": [50.0]}])
    assert run_study(other, out_dir=out, workers=2).provenance["reused_points"] == 0


def test_study_files_and_fits(studied):
    out, _, result = studied
    files = write_study(result, out)
    data = json.loads(open(files["json"]).read())
    assert len(data["points"]) == 3
    z_fit = data["fits"]["coordination_nonrattler"]["series"][0]["power_law"]
    assert z_fit["of"].startswith("coordination_nonrattler - 4") and z_fit["exponent"] > 0
    assert data["fits"]["B"]["log_axes"] is True
    rows = open(files["csv"]).read().splitlines()
    assert rows[0].startswith("p0,B,B_stderr") and len(rows) == 4
    page = open(files["html"]).read()
    assert page.startswith("<!DOCTYPE html>") and "Plotly.newPlot" in page and "<script src" not in page


def test_cli_study_refuses_bad_vary(capsys, tmp_path):
    out = tmp_path / "never"
    assert main(["study", "--vary", "p0", "--out", str(out)]) == 2
    assert "FIELD=V1,V2" in capsys.readouterr().err
    assert main(["study", "--vary", "colour=1,2", "--out", str(out)]) == 2
    assert "not a field" in capsys.readouterr().err
    assert not out.exists()  # refused before anything is written
