"""Honest figures: rattlers by the contact law, an empty backbone without a
coordination, the pure-shear sigma_v diagnosis computed from the run's
numbers, one number format, and pressure studies whose amplitudes follow
p0/k with the tangent moduli of the initial window."""
from __future__ import annotations

import math

import numpy as np
import pytest

import oracles
from solver import Material, PrepareConfig, TestConfig, prepare, run_test
from solver.config import ExperimentConfig
from solver.ensemble import EnsembleCurves
from solver.measure import nonrattler_mask, rattler_min_contacts
from solver.present import diagnosis, error_table, fit_notes, number, percent
from solver.study import (ISO_STRAIN_PER_P_OVER_K, MIN_POWER_LAW_POINTS, StudyConfig, _fits, power_law_fit,
                          tangent_moduli)


@pytest.fixture(scope="module")
def sheared_frictional():
    """200 frictional disks (mu = 0.5, prepared with friction) sheared to gamma = 0.1."""
    packing = prepare(PrepareConfig(n_particles=200, seed=3, material=Material(mu=0.5)))
    return run_test(packing, TestConfig(test="pure_shear", strain=0.1, duration=1.0, n_records=20, snapshots=3),
                    return_snapshots=True)


def test_frictional_packing_is_not_stripped_by_the_frictionless_rattler_rule(sheared_frictional):
    """mu = 0.5: the fewer-than-3 rule, removed iteratively, marked every disk
    of a sheared frictional packing (isostatic at z = 3) as a rattler and gave
    coordination_nonrattler = 0."""
    curves, snaps = sheared_frictional
    assert rattler_min_contacts(Material(mu=0.5)) == 2 and rattler_min_contacts(Material()) == 3
    last = snaps[-1]
    n = last["radius"].size
    assert last["rattler_min_contacts"] == 2
    # the old rule on the same contacts strips a large part of the backbone: a z = 3
    # packing loses disk after disk when each must keep 3 contacts, and how far the
    # cascade runs depends on the realization (this packing, seed 3, keeps 0 %, 32 % or
    # 47 % of its disks under the old rule for three roundings of the same trajectory:
    # the former sequential stress sums, the present kernel, the -O0 debug build), while
    # the frictional rule keeps 94-95 %: at least a quarter of the packing apart
    old, _ = nonrattler_mask(n, last["contact_i"], last["contact_j"], 3)
    assert old.mean() <= (1.0 - last["rattler"].mean()) - 0.25
    # the frictional rule keeps the load-bearing backbone, as the brute-force oracle finds it
    np.testing.assert_array_equal(last["rattler"],
                                  oracles.rattlers_from_contacts(n, last["contact_i"], last["contact_j"], 2))
    assert last["rattler"].mean() < 0.25
    z = curves["coordination_nonrattler"]
    assert np.all(np.isfinite(z)) and np.all(z > 2.0)
    assert z[-1] == pytest.approx(oracles.coordination_nonrattler_from_contacts(
        n, last["contact_i"], last["contact_j"], 2), rel=1e-14)


def test_empty_backbone_has_no_coordination_and_ensemble_means_skip_it():
    """4 of 8 realizations with an empty backbone reported 0, which dragged
    the ensemble mean of coordination_nonrattler to 1.75."""
    mask, contacts = nonrattler_mask(3, np.array([0]), np.array([1]), 3)
    assert not mask.any() and contacts == 0
    z = np.array([[math.nan, 3.5, math.nan], [3.0, 3.7, math.nan], [3.2, 3.6, math.nan]])
    ens = EnsembleCurves(test="pure_shear", strain_name="gamma",
                         realizations={"gamma": np.tile([0.0, 0.05, 0.1], (3, 1)), "coordination_nonrattler": z},
                         indices=[0, 1, 2], seeds=[1, 2, 3])
    mean, std = ens.mean["coordination_nonrattler"], ens.std["coordination_nonrattler"]
    np.testing.assert_allclose(mean[:2], [3.1, 3.6])
    assert math.isnan(mean[2])  # no realization has a value there
    assert std[0] == pytest.approx(np.std([3.0, 3.2], ddof=1)) and std[1] > 0
    assert ens.to_json()["mean"]["coordination_nonrattler"][2] is None  # null in JSON, never 0


def _shear_doc(mu: float, sim_sigma_v, model_sigma_v, A=120.0, A_c=150.0, slope=-5.0) -> dict:
    n = len(sim_sigma_v)
    gamma = list(np.linspace(0, 0.1, n))
    return {"config": {"material": {"mu": mu}},
            "curves": {"pure_shear": {"strain": gamma, "mean": {"sigma_v": list(sim_sigma_v)}}},
            "model": {"pure_shear": {"gamma": gamma, "sigma_v": list(model_sigma_v), "A": [A] * n,
                                     "dsigma_v_dgamma_sim": [slope] * n, "A_c_sim": [A_c] * n}}}


def test_diagnosis_is_computed_from_the_runs_numbers():
    """A mu = 0.5 run read "the frictionless packing shows almost no pressure
    change" beside a measured change of -19.8 N/m."""
    frictional = diagnosis(_shear_doc(0.5, np.linspace(100.0, 80.2, 11), np.linspace(100.0, 110.0, 11)))
    text = " ".join(frictional["sentences"])
    assert frictional["numbers"]["sim_change"] == pytest.approx(-19.8)
    assert "frictional packing (μ = 0.5)" in text and "frictionless" not in text
    assert "σ_v falls by 19.80 N/m (19.8 % of the initial 100.0 N/m)" in text
    assert "the model raises σ_v by 10.00 N/m" in text
    assert "opposite sign" in text and "almost no pressure change" not in text
    frictionless = diagnosis(_shear_doc(0.0, np.linspace(100.0, 100.5, 11), np.linspace(100.0, 112.0, 11)))
    text = " ".join(frictionless["sentences"])
    assert "frictionless packing" in text and "almost no pressure change" in text and "rises by 0.5000 N/m" in text
    agreeing = diagnosis(_shear_doc(0.0, np.linspace(100.0, 109.0, 11), np.linspace(100.0, 112.0, 11)))
    assert "within a factor 2" in agreeing["sentences"][-1]


def test_one_number_format_for_page_and_report():
    """The page printed 0.785 % where the report printed 0.00785 under a
    plain header, and only the report said how many bootstrap resamples
    failed."""
    assert [number(x) for x in (0.00785, 12.3456, 12345.6, 123456.0, 1.234e-4, -19.8, 0.0, None, math.nan)] == \
        ["0.007850", "12.35", "12346", "1.235e5", "1.234e-4", "-19.80", "0", "–", "–"]
    assert percent(0.00785) == "0.785 %"
    table = error_table({"prediction_error": {"pure_shear": {"sigma_v": 0.00785, "sigma_dev": 0.1,
                                                              "stress_scale": 101.3, "within_band": {"sigma_v": 1.0}}}})
    assert table["columns"][1] == "RMS σ_v [% of stress scale]"
    assert table["rows"][0]["cells"][:2] == ["pure_shear", "0.785 %"]
    notes = fit_notes({"fit": {"parameters": {}, "diagnostics": {"uncertainty": "bootstrap", "bootstrap_failures": 64,
                                                                 "n_realizations_isotropic": 2,
                                                                 "n_realizations_shear": 4}}})
    assert "64 bootstrap resamples could not be fitted" in notes[0]


def test_pressure_study_amplitudes_follow_p0_over_k():
    """B was fitted over eps_v = 0.01 at every p0 (at p0 = 10 N/m from 10 to 105 N/m)."""
    base = ExperimentConfig(n_particles=100)
    k = base.material.k
    points = StudyConfig(base=base, vary=[{"field": "p0", "values": [10.0, 100.0, 1000.0]}]).points()
    default_leg = base.isotropic.resolved_legs()[0]
    for values, point in points:
        strain = ISO_STRAIN_PER_P_OVER_K * values["p0"] / k
        assert point.isotropic.strain == pytest.approx(strain)
        # the base's strain rate is kept
        assert point.isotropic.duration / strain == pytest.approx(default_leg.duration / default_leg.d_eps_xx)
    # the default p0/k gives the default amplitude
    assert points[1][1].isotropic.strain == pytest.approx(default_leg.d_eps_xx)
    # overridable: an explicit strain holds at every point, and other fields are not scaled
    fixed = ExperimentConfig(n_particles=100, isotropic=TestConfig(test="isotropic", strain=0.01))
    assert {p.isotropic.strain for _, p in StudyConfig(base=fixed, vary=[{"field": "p0", "values": [10.0, 1000.0]}])
            .points()} == {0.01}
    assert {p.isotropic.strain for _, p in StudyConfig(base=base, vary=[{"field": "n_particles",
                                                                        "values": [100, 200]}]).points()} == {None}


def test_tangent_moduli_of_the_initial_window():
    eps = np.linspace(0.0, 0.01, 101)
    gamma = np.linspace(0.0, 0.1, 101)
    B, G = 4000.0, 900.0
    doc = {"curves": {"isotropic": {"mean": {"eps_v": list(eps), "sigma_v": list(50 + 2 * B * eps + 1e6 * eps ** 2)}},
                      "pure_shear": {"mean": {"gamma": list(gamma),
                                              "sigma_dev": list(2 * G * gamma - 2e5 * gamma ** 2)}}},
           "fit": {"diagnostics": {"G_window": 0.002}}}
    tangent = tangent_moduli(doc)
    # the initial window (10 % of the range) sees the tangent, not the secant of the whole curve
    assert tangent["B_initial"] == pytest.approx(B + 0.5 * 1e6 * 0.001, rel=1e-6)
    assert tangent["G_initial"] == pytest.approx(G - 0.5 * 2e5 * 0.002, rel=1e-6)


def test_power_law_only_with_at_least_three_points():
    """Exponents through 2 points are exact by construction and were shown."""
    assert MIN_POWER_LAW_POINTS == 3
    assert power_law_fit([10.0, 100.0], [1.0, 3.0]) is None
    fit = power_law_fit([10.0, 100.0, 1000.0], [1.0, 3.1, 10.2])
    assert fit["n_points"] == 3 and math.isfinite(fit["exponent_stderr"]) and fit["exponent_stderr"] > 0
    config = StudyConfig(base=ExperimentConfig(n_particles=100), vary=[{"field": "p0", "values": [10.0, 100.0]}])
    points = [{"values": {"p0": p0}, "parameters": {"B": {"value": b, "stderr": 0.1 * b}}, "tangent": {},
               "state": {}} for p0, b in ((10.0, 1.0), (100.0, 3.0))]
    entry = _fits(config, points)["B"]["series"][0]
    assert entry["power_law"] is None and "needs at least 3" in entry["power_law_note"]


def test_reproduce_help_documents_out_workers_and_one_quick_figure(capsys):
    """reproduce --help had no help for --out and --workers, and three
    durations were claimed for --quick."""
    from solver.cli import main
    from solver.config import QUICK_WALL_SECONDS

    with pytest.raises(SystemExit):
        main(["reproduce", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--out DIR output directory: results.json" in text
    assert "--workers W local worker processes" in text
    assert f"measured {QUICK_WALL_SECONDS} s" in text and "minute" not in text
