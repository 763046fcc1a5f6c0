"""Calibration and ranking of the model variants (solver.fit_variants) on
curves the variants generated themselves."""
from types import SimpleNamespace

import numpy as np
import pytest

from solver.config import (PARAMETER_NAMES, DilatancyParameters, ElasticCouplingParameters, ExperimentConfig,
                           FitOptions, ModelParameters, StrainLeg)
from solver.ensemble import EnsembleCurves
from solver.errors import ConfigError
from solver.fit_variants import CurveSet, calibrate, identify_variants, mean_curves
from solver.model import MODEL_VARIANTS, integrate, integrate_mixed

SHARED = dict(B=5000.0, G=800.0, s_max=0.08, A_max=250.0, beta_a=60.0, A0=20.0)
P0 = 100.0


def _ensemble(name, strain_name, curves, rows=1, noise=0.0, seed=0):
    """An ensemble of ``rows`` realizations: the curves plus white noise on the stresses."""
    rng = np.random.default_rng(seed)
    realizations = {}
    for key, values in curves.items():
        values = np.asarray(values, dtype=float)
        scatter = noise if key in ("sigma_v", "sigma_dev") else 0.0
        realizations[key] = values + scatter * rng.standard_normal((rows, values.size))
    return EnsembleCurves(test=name, strain_name=strain_name, realizations=realizations,
                          indices=list(range(rows)), seeds=list(range(rows)))


def _pure_shear(params, rows=1, noise=0.0, seed=0):
    gamma = 0.1 * (1 - np.cos(np.pi * np.linspace(0, 1, 121))) / 2
    zeros = np.zeros_like(gamma)
    out = integrate(params, zeros, gamma, P0, 0.0, substeps=4)
    curves = dict(gamma=gamma, eps_v=zeros, eps_xx=gamma, eps_yy=-gamma, time=np.linspace(0, 5, gamma.size),
                  sigma_v=out["sigma_v"], sigma_dev=out["sigma_dev"], A_c=np.full(gamma.size, params.A0))
    return CurveSet("pure_shear", _ensemble("pure_shear", "gamma", curves, rows, noise, seed))


def _reversal(params):
    up = np.linspace(0.0, 0.05, 41)
    gamma = np.r_[up, 0.05 - np.linspace(0.0, 0.1, 81)[1:]]
    legs = [StrainLeg(d_eps_xx=0.05, d_eps_yy=-0.05, duration=2.5), StrainLeg(d_eps_xx=-0.1, d_eps_yy=0.1, duration=5)]
    nan = np.full(gamma.size, np.nan)
    out = integrate_mixed(params, gamma, -gamma, nan, nan, P0, 0.0)
    curves = dict(gamma=gamma, eps_v=np.zeros_like(gamma), eps_xx=gamma, eps_yy=-gamma,
                  time=np.linspace(0.0, 7.5, gamma.size), sigma_v=out["sigma_v"], sigma_dev=out["sigma_dev"],
                  A_c=np.full(gamma.size, params.A0))
    return CurveSet("shear_reversal", _ensemble("shear_reversal", "gamma", curves), legs=legs, dt=1e-3)


def _fit_stub(values):
    return SimpleNamespace(**{name: SimpleNamespace(value=values[name], stderr=0.0) for name in PARAMETER_NAMES})


def test_dilatancy_parameters_are_recovered_from_its_own_curves():
    truth = DilatancyParameters(**SHARED, D=-375.0, gamma_cs=0.04)
    cs = _pure_shear(truth)
    values, jac, cost = calibrate("dilatancy", SHARED, [cs], {cs.name: mean_curves(cs)}, FitOptions())
    assert values["D"] == pytest.approx(-375.0, rel=1e-6)
    assert values["gamma_cs"] == pytest.approx(0.04, rel=1e-5)
    assert cost < 1e-8


def test_a_shared_parameter_is_recovered_when_asked_for():
    """calibrate_parameters=("A_max",): the least squares on sigma_v and
    sigma_dev recovers A_max from a start 30 % off."""
    truth = ElasticCouplingParameters(**SHARED)
    cs = _pure_shear(truth)
    options = FitOptions(calibrate_parameters=("A_max",), calibrate_curves=("sigma_v", "sigma_dev"))
    values, _, _ = calibrate("elastic_coupling", {**SHARED, "A_max": 0.7 * SHARED["A_max"]}, [cs],
                             {cs.name: mean_curves(cs)}, options)
    assert values["A_max"] == pytest.approx(SHARED["A_max"], rel=1e-5)


def test_perturbing_an_uncalibrated_curve_set_leaves_every_parameter_identical():
    truth = DilatancyParameters(**SHARED, D=-200.0, gamma_cs=0.05)
    shear = _pure_shear(truth, rows=4, noise=0.2)
    reversal = _reversal(truth)
    options = FitOptions(calibrate_on=("pure_shear",), n_bootstrap=10)
    rng = np.random.default_rng(1)
    resamples = [(None, rng.integers(0, 4, 4), dict(SHARED)) for _ in range(6)]

    def run(path):
        return identify_variants(_fit_stub(SHARED), {"pure_shear": shear, "shear_reversal": path}, options, resamples)

    first = run(reversal)
    bent = reversal.ens.realizations["sigma_v"] * (1.0 + 0.1 * np.linspace(0, 1, reversal.ens.strain.size))
    perturbed = CurveSet(reversal.name, EnsembleCurves(
        test=reversal.name, strain_name="gamma", realizations={**reversal.ens.realizations, "sigma_v": bent},
        indices=[0], seeds=[0]), legs=reversal.legs, dt=reversal.dt)
    second = run(perturbed)
    for variant in MODEL_VARIANTS:
        assert first["variants"][variant]["parameters"] == second["variants"][variant]["parameters"], variant
        assert (first["variants"][variant]["errors"]["shear_reversal"]["sigma_v"]["rms"]
                != second["variants"][variant]["errors"]["shear_reversal"]["sigma_v"]["rms"])
    dil = first["variants"]["dilatancy"]
    assert dil["calibration"]["uncertainty"] == "bootstrap" and dil["calibration"]["n_resamples"] == 6
    assert all(np.isfinite(dil["parameters"][n]["stderr"]) and dil["parameters"][n]["stderr"] > 0
               for n in ("D", "gamma_cs"))
    # calibrated and predicted sets are summarised apart
    assert first["variants"]["dilatancy"]["errors"]["pure_shear"]["calibrated"] is True
    assert first["variants"]["dilatancy"]["errors"]["shear_reversal"]["calibrated"] is False
    assert dil["summary"]["predicted"]["n_curve_sets"] == 1 and dil["summary"]["calibrated"]["n_curve_sets"] == 1
    # calibrating on the path as well does move the parameters
    both = identify_variants(_fit_stub(SHARED), {"pure_shear": shear, "shear_reversal": perturbed},
                             FitOptions(calibrate_on=("pure_shear", "shear_reversal")), [])
    assert both["variants"]["dilatancy"]["parameters"]["D"] != dil["parameters"]["D"]


def test_each_variant_predicts_its_own_curves_exactly():
    """Curves generated by a variant are predicted by that variant to round-off
    (the A0 of the curve set is its first A_c record)."""
    for cls in (ModelParameters, ElasticCouplingParameters, DilatancyParameters):
        params = cls(**SHARED)
        cs = _reversal(params)
        out = identify_variants(_fit_stub(SHARED), {"shear_reversal": cs},
                                FitOptions(calibrate_on=("shear_reversal",)), [])
        err = out["variants"][params.variant]["errors"]["shear_reversal"]
        assert err["sigma_v"]["rms"] < 1e-6 and err["sigma_dev"]["rms"] < 1e-6, params.variant


def test_eps_v_error_is_relative_to_the_simulated_change_and_states_the_sign():
    """A stress-controlled path whose model eps_v has the wrong sign: the
    figure relative to the simulated change is > 1 and sign_agrees is False,
    where the figure relative to the prescribed strain would look small."""
    from solver.validation import curve_set_errors

    m = 50
    eps_yy = np.linspace(0, 0.05, m)
    sim_ev = np.linspace(0, 8e-4, m)
    mean = dict(sigma_v=np.full(m, P0), sigma_dev=np.zeros(m), eps_v=sim_ev, eps_xx=2 * sim_ev - eps_yy,
                eps_yy=eps_yy)
    std = {key: np.full(m, 1e-9) for key in mean}
    model = dict(mean, eps_v=-0.1 * sim_ev)
    err = curve_set_errors(model, mean, std, eps_yy, stress_controlled=True)
    assert err["eps_v"]["sign_agrees"] is False
    assert err["eps_v"]["rms"] > 0.5 and err["eps_v"]["rms_strain_scale"] < 0.02
    assert err["eps_v"]["max_at"] == eps_yy[-1]


def test_calibrate_on_names_are_validated():
    with pytest.raises(ValueError, match="calibrate_on: unknown curve set"):
        ExperimentConfig(fit=FitOptions(calibrate_on=("cyclic_shear",)))
    with pytest.raises(ValueError, match="model"):
        FitOptions(model="cam_clay")
    with pytest.raises(ValueError, match="must not repeat"):
        FitOptions(calibrate_on=("pure_shear", "pure_shear"))
    from solver.config import validate
    with pytest.raises(ConfigError, match="calibrate_parameters"):
        validate(FitOptions, calibrate_parameters=("A0",))
