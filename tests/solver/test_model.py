"""Physics and numerics of the constitutive model (solver.model, docs/physics.md section 7).

Oracles are closed forms of the rate equations, invariants of the model
(mirror symmetry, bounds) and the convergence order of the integrator.
"""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from pydantic import ValidationError

from helpers import SIGMA_V0, half_cosine, true_params
from solver.model import ModelError, ModelParameters, anisotropy_closed_form, integrate

params = true_params


# ----------------------------------------------------------------------- closed forms

def test_isotropic_compression_is_linear_in_eps_v_without_anisotropy():
    # d gamma = 0: S and the anisotropy do not evolve, d sigma_v = 2B d eps_v (eq. 14)
    p = params(A0=0.0)
    eps_v = np.concatenate((np.linspace(0.0, 0.01, 40), np.linspace(0.01, 0.004, 25)[1:]))
    out = integrate(p, eps_v, np.full_like(eps_v, 0.02), SIGMA_V0, 3.0, substeps=3)
    np.testing.assert_allclose(out["sigma_v"], SIGMA_V0 + 2.0 * p.B * eps_v, rtol=1e-12)
    np.testing.assert_allclose(out["sigma_dev"], 3.0, rtol=1e-12)
    np.testing.assert_array_equal(out["A"], 0.0)
    np.testing.assert_allclose(out["S"], 1.0)


def test_isotropic_compression_of_an_anisotropic_state_builds_shear_stress():
    # constant A couples the volumetric strain into sigma_dev: d sigma_dev = A d eps_v
    A0 = -150.0
    p = params(A0=A0)
    eps_v = np.linspace(0.0, 0.01, 30)
    out = integrate(p, eps_v, np.zeros_like(eps_v), SIGMA_V0, 0.0)
    np.testing.assert_allclose(out["sigma_v"], SIGMA_V0 + 2.0 * p.B * eps_v, rtol=1e-12)
    np.testing.assert_allclose(out["sigma_dev"], A0 * eps_v, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(out["A"], A0)


@pytest.mark.parametrize("sigma_dev0", [0.0, 12.0, -20.0])
def test_pure_shear_without_anisotropy_relaxes_exponentially_to_s_max(sigma_dev0):
    # A = 0, d eps_v = 0: sigma_v is constant and d sigma_dev/d gamma = 2G (1 - sigma_dev/(s_max sigma_v)),
    # so sigma_dev = s_max sigma_v + (sigma_dev0 - s_max sigma_v) exp(-2G gamma/(s_max sigma_v)).
    # The exponential integrator is exact here even with coarse increments.
    p = params(A_max=0.0, A0=0.0)
    gamma = np.linspace(0.0, 0.05, 11)  # 2G dgamma/(s_max sigma_v) = 0.5 per increment
    out = integrate(p, np.zeros_like(gamma), gamma, SIGMA_V0, sigma_dev0)
    target = p.s_max * SIGMA_V0
    expected = target + (sigma_dev0 - target) * np.exp(-2.0 * p.G * gamma / (p.s_max * SIGMA_V0))
    np.testing.assert_allclose(out["sigma_v"], SIGMA_V0, rtol=1e-14)
    np.testing.assert_allclose(out["sigma_dev"], expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out["S"], 1.0 - out["sigma_dev"] / (p.s_max * SIGMA_V0), rtol=1e-12)


@pytest.mark.parametrize("A", [300.0, -200.0])
def test_pure_shear_with_constant_anisotropy_matches_closed_form(A):
    # beta_a = 0 freezes A = A0.  With u = sigma_v = sigma_v0 + A gamma the shear law
    # d sigma_dev/d gamma = 2G - (2G/s_max) sigma_dev/u is linear; its solution is
    # sigma_dev = c u + (sigma_dev0 - c u0) (u0/u)^n, c = 2G s_max/(2G + A s_max), n = 2G/(A s_max).
    p = params(beta_a=0.0, A0=A, A_max=999.0)
    gamma = np.linspace(0.0, 0.1, 201)
    sigma_dev0 = 5.0
    out = integrate(p, np.zeros_like(gamma), gamma, SIGMA_V0, sigma_dev0, substeps=4)
    u = SIGMA_V0 + A * gamma
    c = 2.0 * p.G * p.s_max / (2.0 * p.G + A * p.s_max)
    n = 2.0 * p.G / (A * p.s_max)
    expected = c * u + (sigma_dev0 - c * SIGMA_V0) * (SIGMA_V0 / u) ** n
    np.testing.assert_allclose(out["A"], A)
    np.testing.assert_allclose(out["sigma_v"], u, rtol=1e-13)
    np.testing.assert_allclose(out["sigma_dev"], expected, rtol=1e-6)


@pytest.mark.parametrize("substeps", [1, 3])
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_anisotropy_follows_eq21_on_a_monotonic_leg(substeps, direction):
    # with f = 1, A depends on |gamma| only, whatever eps_v does, and the integrator is exact for it
    p = params(A0=35.0)
    gamma0 = 0.01
    gamma = gamma0 + direction * half_cosine(0.1, 120)
    eps_v = 0.004 * np.sin(np.linspace(0.0, 3.0, 120))
    out = integrate(p, eps_v, gamma, SIGMA_V0, 0.0, substeps=substeps)
    expected = anisotropy_closed_form(gamma - gamma0, p.A_max, p.beta_a, p.A0)
    np.testing.assert_allclose(out["A"], expected, rtol=1e-12, atol=1e-12)
    assert math.copysign(1.0, out["A"][-1]) == direction


def test_anisotropy_closed_form_limits_and_initial_slope():
    A_max, beta_a, A0 = 400.0, 60.0, 25.0
    assert anisotropy_closed_form(0.0, A_max, beta_a, A0) == pytest.approx(A0)
    assert anisotropy_closed_form(1.0, A_max, beta_a, A0) == pytest.approx(A_max, rel=1e-12)
    assert anisotropy_closed_form(-1.0, A_max, beta_a, A0) == pytest.approx(-A_max, rel=1e-12)
    h = 1e-7
    slope = (anisotropy_closed_form(h, A_max, beta_a, A0) - A0) / h
    assert slope == pytest.approx(beta_a * (A_max - A0), rel=1e-5)  # docs/physics.md section 8: beta_a A_max at A0 = 0
    gamma = np.linspace(-0.1, 0.1, 21)
    np.testing.assert_allclose(anisotropy_closed_form(-gamma, A_max, beta_a, -A0),
                               -anisotropy_closed_form(gamma, A_max, beta_a, A0), rtol=1e-14)


# ------------------------------------------------------------------------ saturation

def test_shear_stress_saturates_at_s_max_without_anisotropy():
    p = params(A_max=0.0)
    gamma = half_cosine(0.4, 400)  # 2G gamma/(s_max sigma_v) = 40 at the end
    out = integrate(p, np.zeros_like(gamma), gamma, SIGMA_V0, 0.0, substeps=4)
    assert out["sigma_dev"][-1] / out["sigma_v"][-1] == pytest.approx(p.s_max, rel=1e-9)
    assert out["S"][-1] == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.diff(out["sigma_dev"]) >= 0.0)


def test_saturated_stress_ratio_is_lowered_by_a_growing_pressure():
    # at saturation A = A_max, d sigma_v/d gamma = A_max and s is steady:
    # s A_max = 2G (1 - s/s_max)  =>  s = s_max / (1 + A_max s_max/(2G))
    p = params(A_max=400.0, beta_a=60.0)
    gamma = half_cosine(0.5, 400)
    out = integrate(p, np.zeros_like(gamma), gamma, SIGMA_V0, 0.0, substeps=4)
    expected = p.s_max / (1.0 + p.A_max * p.s_max / (2.0 * p.G))
    assert out["sigma_dev"][-1] / out["sigma_v"][-1] == pytest.approx(expected, rel=1e-6)
    assert out["sigma_v"][-1] > SIGMA_V0  # the anisotropy raises the pressure in pure shear


# ------------------------------------------------------------------ reversal, cycles

def test_reversal_switches_isotropy_and_anisotropy_direction():
    p = params()
    up = half_cosine(0.15, 200)
    gamma = np.concatenate((up, up[-1] - half_cosine(0.3, 400)[1:]))
    k = up.size - 1  # the reversal point
    out = integrate(p, np.zeros_like(gamma), gamma, SIGMA_V0, 0.0, substeps=2)
    s = out["sigma_dev"] / out["sigma_v"]
    assert np.all(np.isfinite(np.column_stack(list(out.values()))))
    # loading into saturation drives S to ~0; the first unloading increment sees S = 1 + s/s_max ~ 2
    assert 0.0 < out["S"][k] < 0.1
    assert out["S"][k + 1] == pytest.approx(1.0 + s[k + 1] / p.s_max, rel=1e-12)
    assert out["S"][k + 1] > 1.9
    # A relaxes monotonically from +A_max towards -A_max, sigma_dev changes sign
    assert np.all(np.diff(out["A"][k:]) <= 0.0)
    assert out["A"][-1] == pytest.approx(-p.A_max, rel=1e-6)
    assert out["sigma_dev"][-1] < 0.0
    # mirror of the loading saturation (test above)
    assert s[-1] == pytest.approx(-p.s_max / (1.0 + p.A_max * p.s_max / (2.0 * p.G)), rel=1e-6)


def _cyclic_path(amplitude, cycles, m_per_cycle):
    phase = np.linspace(0.0, 2.0 * np.pi * cycles, cycles * m_per_cycle + 1)
    return amplitude * np.sin(phase)


def _check_cycle_bounds(p, gamma, out, sigma_dev0):
    """Bounds implied by the rate equations in pure shear with f = 1."""
    a_bound = max(abs(p.A0), abs(p.A_max))
    assert np.all(np.isfinite(np.column_stack(list(out.values()))))
    # A relaxes towards +-A_max, so it never leaves [-a_bound, a_bound]
    assert np.max(np.abs(out["A"])) <= a_bound * (1.0 + 1e-12)
    # |d sigma_v| = |A| |d gamma|
    assert np.max(np.abs(out["sigma_v"] - SIGMA_V0)) <= a_bound * np.sum(np.abs(np.diff(gamma))) * (1 + 1e-9) + 1e-9
    # sigma_dev relaxes towards sign(d gamma) s_max sigma_v: never beyond that envelope
    envelope = max(abs(sigma_dev0), p.s_max * np.max(out["sigma_v"]) * (1.0 + 1e-3))
    assert np.max(np.abs(out["sigma_dev"])) <= envelope


def test_cyclic_shear_stays_bounded_and_ratchets_the_pressure():
    p = params(A0=-50.0)
    per, cycles, amplitude = 120, 6, 0.05
    gamma = _cyclic_path(amplitude, cycles, per)
    out = integrate(p, np.zeros_like(gamma), gamma, SIGMA_V0, 0.0, substeps=2)
    _check_cycle_bounds(p, gamma, out, 0.0)
    # A follows the sign of d gamma, so A d gamma > 0 on loading and unloading
    # alike once A has turned: sigma_v grows every cycle, by less than A_max 4 amplitude
    growth = np.diff(out["sigma_v"][::per][1:])
    assert np.all(growth > 0.0)
    assert np.all(growth < p.A_max * 4.0 * amplitude)


def test_cyclic_shear_with_isotropy_rate_factor_stays_finite():
    p = params(anisotropy_rate_factor="S")
    gamma = _cyclic_path(0.05, 4, 100)
    eps_v = 0.002 * np.sin(np.linspace(0, 9, gamma.size))
    out = integrate(p, eps_v, gamma, SIGMA_V0, 0.0, substeps=2)
    assert np.all(np.isfinite(np.column_stack(list(out.values()))))
    # with f = S the rate may turn negative where s overshoots s_max: A stays near its range
    assert np.max(np.abs(out["A"])) < 1.5 * p.A_max
    bound = SIGMA_V0 + 2.0 * p.B * np.max(np.abs(eps_v)) + 1.5 * p.A_max * np.sum(np.abs(np.diff(gamma)))
    assert np.max(out["sigma_v"]) < bound


@settings(max_examples=30, deadline=None)
@given(
    B=st.floats(500.0, 2e4), G=st.floats(200.0, 1e4), s_max=st.floats(0.05, 0.9),
    A_max=st.floats(-150.0, 150.0), beta_a=st.floats(0.0, 300.0), A0=st.floats(-150.0, 150.0),
    amplitude=st.floats(1e-4, 0.04), cycles=st.integers(1, 3), sigma_dev0=st.floats(-20.0, 20.0),
)
def test_cyclic_shear_bounds_hold_for_any_parameters(B, G, s_max, A_max, beta_a, A0, amplitude, cycles,
                                                     sigma_dev0):
    # |A| <= 150 N/m over at most 12 amplitudes of 0.04 moves sigma_v by < 72 N/m: it stays > 0
    p = ModelParameters(B=B, G=G, s_max=s_max, A_max=A_max, beta_a=beta_a, A0=A0)
    gamma = _cyclic_path(amplitude, cycles, 40)
    out = integrate(p, np.zeros_like(gamma), gamma, SIGMA_V0, sigma_dev0, substeps=2)
    _check_cycle_bounds(p, gamma, out, sigma_dev0)


def test_mirror_symmetry_of_the_shear_direction():
    # reflecting x <-> y flips gamma, sigma_dev and A and leaves sigma_v and eps_v unchanged
    p = params(A0=40.0)
    mirrored = params(A0=-40.0)
    t = np.linspace(0.0, 1.0, 150)
    gamma = 0.06 * np.sin(5 * t) + 0.02 * t
    eps_v = 0.003 * t - 0.002 * np.sin(7 * t)
    out = integrate(p, eps_v, gamma, SIGMA_V0, 8.0, substeps=2)
    mir = integrate(mirrored, eps_v, -gamma, SIGMA_V0, -8.0, substeps=2)
    np.testing.assert_allclose(mir["sigma_v"], out["sigma_v"], rtol=1e-13)
    np.testing.assert_allclose(mir["sigma_dev"], -out["sigma_dev"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mir["A"], -out["A"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mir["S"], out["S"], rtol=1e-12)


# ------------------------------------------------------------------------ convergence

@pytest.mark.parametrize("rate_factor", ["one", "S"])
def test_integration_error_is_second_order_in_the_substep(rate_factor):
    # mixed eps_v and gamma, with reversals, on a coarse record: 2G |dgamma|/(s_max sigma_v) ~ 1 per point
    p = params(A0=20.0, anisotropy_rate_factor=rate_factor)
    t = np.linspace(0.0, 1.0, 25)
    gamma = 0.04 * np.sin(3.0 * np.pi * t)
    eps_v = 0.01 * t - 0.005 * np.sin(3.0 * np.pi * t)
    reference = integrate(p, eps_v, gamma, SIGMA_V0, 5.0, substeps=1024)

    def error(substeps):
        out = integrate(p, eps_v, gamma, SIGMA_V0, 5.0, substeps=substeps)
        return max(np.max(np.abs(out[k] - reference[k])) for k in ("sigma_v", "sigma_dev", "A"))

    errors = [error(n) for n in (4, 8, 16)]
    ratios = [errors[i] / errors[i + 1] for i in range(2)]
    assert all(3.5 < r < 4.5 for r in ratios), ratios


# ------------------------------------------------------------------------ validation

def test_single_point_path_returns_the_initial_state():
    out = integrate(params(A0=7.0), [0.0], [0.0], SIGMA_V0, 2.0)
    assert out["sigma_v"].tolist() == [SIGMA_V0]
    assert out["sigma_dev"].tolist() == [2.0]
    assert out["A"].tolist() == [7.0]


@pytest.mark.parametrize("kwargs, name", [
    (dict(eps_v=np.zeros(5), gamma=np.zeros(4)), "same length"),
    (dict(eps_v=[0.0, np.nan, 0.0]), "eps_v"),
    (dict(gamma=[0.0, 0.01, np.inf]), "gamma"),
    (dict(eps_v=np.zeros((2, 3)), gamma=np.zeros((2, 3))), "one-dimensional"),
    (dict(eps_v=[], gamma=[]), "at least one point"),
    (dict(sigma_v0=0.0), "sigma_v0"),
    (dict(sigma_v0=-5.0), "sigma_v0"),
    (dict(sigma_dev0=np.nan), "sigma_dev0"),
    (dict(substeps=0), "substeps"),
    (dict(substeps=1.5), "substeps"),
])
def test_invalid_inputs_raise_value_error_naming_the_argument(kwargs, name):
    args = dict(eps_v=[0.0, 0.0, 0.0], gamma=[0.0, 0.01, 0.02], sigma_v0=SIGMA_V0, sigma_dev0=0.0, substeps=1)
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        integrate(params(), **args)


def test_params_must_be_model_parameters():
    with pytest.raises(ValueError, match="ModelParameters"):
        integrate({"B": 1.0}, [0.0, 0.0], [0.0, 0.01], SIGMA_V0, 0.0)


def test_extension_to_zero_pressure_raises_model_error():
    p = params(A0=0.0)
    eps_v = np.linspace(0.0, -1.5 * SIGMA_V0 / (2.0 * p.B), 20)  # sigma_v0 + 2B eps_v < 0 at the end
    with pytest.raises(ModelError, match="sigma_v"):
        integrate(p, eps_v, np.zeros_like(eps_v), SIGMA_V0, 0.0)


@pytest.mark.parametrize("overrides", [
    dict(B=0.0), dict(G=-1.0), dict(s_max=0.0), dict(beta_a=-1.0), dict(B=float("nan")),
    dict(A_max=float("inf")), dict(anisotropy_rate_factor="2"), dict(unknown=1.0),
])
def test_model_parameters_reject_out_of_range_values(overrides):
    with pytest.raises(ValidationError):
        params(**overrides)


def test_model_parameters_are_frozen_with_documented_defaults():
    p = ModelParameters(B=1.0, G=1.0, s_max=0.2, A_max=0.0, beta_a=0.0)
    assert p.A0 == 0.0 and p.anisotropy_rate_factor == "one"
    with pytest.raises(ValidationError):
        p.B = 2.0
    for name, field in ModelParameters.model_fields.items():
        assert field.description, name
