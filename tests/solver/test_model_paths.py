"""The model on validation paths: mixed control and reversals, against closed
forms and against the strain-driven integration (docs/physics.md section 7)."""

import numpy as np
import pytest

from solver.model import ModelParameters, anisotropy_closed_form, integrate, integrate_mixed

PARAMS = ModelParameters(B=4800.0, G=500.0, s_max=0.08, A_max=250.0, beta_a=70.0, A0=0.0)


def test_mixed_control_holds_the_stress_and_matches_the_strain_driven_integration():
    """Drained biaxial: eps_yy prescribed, sigma_xx held at p0.  The solved
    path keeps sigma_xx to 1e-8 relative, and integrating the strains it
    produced strain-driven gives the same stresses."""
    m = 201
    p0 = 100.0
    eps_yy = 0.05 * (1 - np.cos(np.pi * np.linspace(0, 1, m))) / 2
    eps_xx = np.full(m, np.nan)
    eps_xx[0] = 0.0
    out = integrate_mixed(PARAMS, eps_xx, eps_yy, np.full(m, p0), np.full(m, np.nan), p0, 0.0, substeps=4)
    assert np.max(np.abs(out["sigma_xx"] - p0)) / p0 < 1e-8
    assert out["sigma_yy"][-1] > p0            # compression along y loads it
    assert np.all(np.diff(out["gamma"]) < 0)  # y compressed more than x: gamma < 0 and falling
    strain_driven = integrate(PARAMS, out["eps_v"], out["gamma"], p0, 0.0, substeps=4)
    for name in ("sigma_v", "sigma_dev", "A"):
        np.testing.assert_allclose(strain_driven[name], out[name], rtol=1e-12, atol=1e-9)


def test_mixed_control_linear_elastic_closed_form():
    """With no anisotropy and s_max huge (S = 1), holding sigma_xx gives
    d eps_xx = -d eps_yy (B - G)/(B + G) and d sigma_yy = 4BG/(B + G) d eps_yy."""
    params = ModelParameters(B=3000.0, G=700.0, s_max=1e9, A_max=0.0, beta_a=0.0)
    m = 51
    eps_yy = np.linspace(0.0, 0.01, m)
    eps_xx = np.full(m, np.nan)
    eps_xx[0] = 0.0
    out = integrate_mixed(params, eps_xx, eps_yy, np.full(m, 100.0), np.full(m, np.nan), 100.0, 0.0)
    B, G = params.B, params.G
    np.testing.assert_allclose(out["eps_xx"], -eps_yy * (B - G) / (B + G), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(out["sigma_yy"] - 100.0, 4 * B * G / (B + G) * eps_yy, rtol=1e-7, atol=1e-9)


def test_mixed_control_on_y_axis_and_input_errors():
    m = 21
    eps_xx = np.linspace(0, 0.01, m)
    eps_yy = np.full(m, np.nan)
    eps_yy[0] = 0.0
    out = integrate_mixed(PARAMS, eps_xx, eps_yy, np.full(m, np.nan), np.full(m, 100.0), 100.0, 0.0)
    assert np.max(np.abs(out["sigma_yy"] - 100.0)) < 1e-6
    with pytest.raises(ValueError, match="both axes"):
        integrate_mixed(PARAMS, np.r_[0.0, np.nan], np.r_[0.0, np.nan], [0, 100.0], [0, 100.0], 100.0, 0.0)
    with pytest.raises(ValueError, match="sigma_xx must be finite"):
        integrate_mixed(PARAMS, np.r_[0.0, np.nan], np.r_[0.0, 0.001], [0, np.nan], [0, 0], 100.0, 0.0)


def test_reversal_anisotropy_follows_the_closed_form_from_the_reversal_point():
    """After a reversal at gamma_r, A relaxes towards -A_max:
    A = -A_max (1 - exp(-beta |g|)) + A_r exp(-beta |g|), g = gamma - gamma_r
    (exact for the rate factor 1)."""
    up = np.linspace(0.0, 0.05, 101)
    down = np.linspace(0.05, -0.05, 201)[1:]
    gamma = np.concatenate((up, down))
    out = integrate(PARAMS, np.zeros_like(gamma), gamma, 100.0, 0.0, substeps=4)
    A_r = out["A"][100]
    np.testing.assert_allclose(A_r, anisotropy_closed_form(0.05, PARAMS.A_max, PARAMS.beta_a), rtol=1e-12)
    expect = anisotropy_closed_form(down - 0.05, PARAMS.A_max, PARAMS.beta_a, A_r)
    np.testing.assert_allclose(out["A"][101:], expect, rtol=1e-10, atol=1e-10)


def test_reversal_switches_the_stress_isotropy_at_once():
    """S = 1 - sign(d gamma) s/s_max: just before the reversal S = 1 - s/s_max,
    just after it 1 + s/s_max (the same s), so the shear stiffness 2GS jumps
    up on unloading."""
    gamma = np.concatenate((np.linspace(0, 0.05, 501), np.linspace(0.05, 0.0, 501)[1:]))
    out = integrate(PARAMS, np.zeros_like(gamma), gamma, 100.0, 0.0, substeps=4)
    s_r = out["sigma_dev"][500] / out["sigma_v"][500]
    assert out["S"][500] == pytest.approx(1 - s_r / PARAMS.s_max, rel=1e-12)
    # one small increment after the reversal: s barely moved, S on the other branch
    s_next = out["sigma_dev"][501] / out["sigma_v"][501]
    assert out["S"][501] == pytest.approx(1 + s_next / PARAMS.s_max, rel=1e-12)
    # unloading slope 2G S, S > 1: steeper than the loading slope just before
    load = (out["sigma_dev"][500] - out["sigma_dev"][499]) / (gamma[500] - gamma[499])
    unload = (out["sigma_dev"][501] - out["sigma_dev"][500]) / (gamma[501] - gamma[500])
    assert unload > load > 0
    # pure shear: d sigma_dev = 2G S d gamma, S between its values at both ends
    S_lo, S_hi = sorted((1 + s_r / PARAMS.s_max, 1 + s_next / PARAMS.s_max))
    assert 2 * PARAMS.G * S_lo * (1 - 1e-9) <= unload <= 2 * PARAMS.G * S_hi * (1 + 1e-9)
