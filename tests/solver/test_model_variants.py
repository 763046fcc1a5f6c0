"""The model variants: closed forms on monotonic legs, the Masing reversal,
the critical state, the round-off sign, and mixed control (solver.model)."""
import numpy as np
import pytest

from solver.config import (DilatancyParameters, ElasticCouplingParameters, ModelParameters,
                           ReversalMemoryParameters)
from solver.errors import ModelError
from solver.model import EQUATIONS, MODEL_VARIANTS, integrate, integrate_mixed, law_of

SHARED = dict(B=5000.0, G=800.0, s_max=0.08, A_max=250.0, beta_a=60.0, A0=20.0)
P0 = 100.0


def _all(**update):
    fields = {**SHARED, **update}
    return [ModelParameters(**fields), ElasticCouplingParameters(**fields), ReversalMemoryParameters(**fields),
            DilatancyParameters(**fields, D=-200.0, gamma_cs=0.05)]


def test_every_variant_has_a_law_and_equations():
    assert [law_of(p).name for p in _all()] == list(MODEL_VARIANTS)
    assert all(EQUATIONS[name] for name in MODEL_VARIANTS)


def test_elastic_coupling_closed_form_with_constant_anisotropy():
    """beta_a = 0 keeps A = A0; on monotonic pure shear from an isotropic
    state S_e = S, so d sigma_v = A0 S d gamma = A0/(2G) d sigma_dev:
    sigma_v - p0 = A0/(2G) sigma_dev exactly (second order in the sub-step)."""
    params = ElasticCouplingParameters(**{**SHARED, "beta_a": 0.0, "A0": 300.0})
    gamma = np.linspace(0.0, 0.1, 201)
    errors = []
    for substeps in (4, 8, 16):
        out = integrate(params, np.zeros_like(gamma), gamma, P0, 0.0, substeps=substeps)
        assert np.all(out["A"] == 300.0)
        errors.append(np.max(np.abs(out["sigma_v"] - P0 - 300.0 / (2 * SHARED["G"]) * out["sigma_dev"])))
    assert errors[-1] < 1e-6 * P0
    assert errors[1] < errors[0] / 3.0 and errors[2] < errors[1] / 3.0


def test_reversal_memory_equals_elastic_coupling_on_a_monotonic_leg():
    """No reversal: s_r = 0 and S is the paper's, so the two variants agree bit for bit."""
    gamma = 0.1 * (1 - np.cos(np.pi * np.linspace(0, 1, 201))) / 2
    eps_v = 0.002 * np.linspace(0, 1, 201)
    a = integrate(ElasticCouplingParameters(**SHARED), eps_v, gamma, P0, 0.0, substeps=4)
    b = integrate(ReversalMemoryParameters(**SHARED), eps_v, gamma, P0, 0.0, substeps=4)
    for name in ("sigma_v", "sigma_dev", "A", "S"):
        assert np.array_equal(a[name], b[name])


def test_variants_equal_the_paper_without_coupling_on_a_monotonic_leg():
    """A = 0 and D = 0: the volumetric rows of paper and variants coincide
    (S_e = S only multiplies the coupling), so sigma_v stays p0 and sigma_dev
    follows the same exact relaxation in all of them."""
    gamma = np.linspace(0.0, 0.1, 101)
    outs = [integrate(p, np.zeros_like(gamma), gamma, P0, 0.0) for p in _all(A_max=0.0, A0=0.0)[:3]]
    G, s_max = SHARED["G"], SHARED["s_max"]
    exact = s_max * P0 * (1 - np.exp(-2 * G * gamma / (s_max * P0)))
    for out in outs:
        assert np.all(out["sigma_v"] == P0)
        np.testing.assert_allclose(out["sigma_dev"], exact, rtol=1e-12, atol=1e-12)


def test_reversal_memory_restarts_elastic_at_the_reversal_masing():
    """A = 0, d eps_v = 0: after the reversal at s_r the ratio follows
    s = s_r - (s_max + s_r)(1 - exp(-2G g/((s_max + s_r) p0))), g the shear
    since the reversal: twice the virgin curve (Masing); S = 1 there.  The
    scheme is exact for this linear relaxation."""
    params = ReversalMemoryParameters(**{**SHARED, "A_max": 0.0, "A0": 0.0})
    up = np.linspace(0.0, 0.02, 41)
    down = 0.02 - np.linspace(0.0, 0.06, 121)[1:]
    gamma = np.r_[up, down]
    out = integrate(params, np.zeros_like(gamma), gamma, P0, 0.0)
    G, s_max = SHARED["G"], SHARED["s_max"]
    s = out["sigma_dev"] / P0
    s_r = s[up.size - 1]
    span = s_max + s_r
    g = 0.02 - gamma[up.size:]
    np.testing.assert_allclose(s[up.size:], s_r - span * (1 - np.exp(-2 * G * g / (span * P0))),
                               rtol=1e-11, atol=1e-13)
    assert out["S"][up.size] == pytest.approx(1.0 - (1 - np.exp(-2 * G * g[0] / (span * P0))), rel=1e-9)
    # the paper's S jumps to 1 + s_r/s_max at the same reversal instead
    paper = integrate(ModelParameters(**{**SHARED, "A_max": 0.0, "A0": 0.0}), np.zeros_like(gamma), gamma, P0, 0.0)
    assert paper["S"][up.size] > 1.2


def test_dilatancy_closed_form_from_the_critical_ratio():
    """A = 0, constant volume, starting at the critical ratio (S = 0, so
    S_e = 0: all shear plastic): sigma_v relaxes to the critical-state
    pressure, sigma_v = p_cs + (p0 - p_cs) exp(-gamma/gamma_cs), p_cs = p0 + D gamma_cs
    (second order in the sub-step)."""
    D, gamma_cs = -600.0, 0.03
    params = DilatancyParameters(**{**SHARED, "A_max": 0.0, "A0": 0.0}, D=D, gamma_cs=gamma_cs)
    gamma = np.linspace(0.0, 0.1, 201)
    p_cs = P0 + D * gamma_cs
    exact = p_cs + (P0 - p_cs) * np.exp(-gamma / gamma_cs)
    errors = []
    for substeps in (2, 4, 8):
        out = integrate(params, np.zeros_like(gamma), gamma, P0, SHARED["s_max"] * P0, substeps=substeps)
        errors.append(np.max(np.abs(out["sigma_v"] - exact)))
    assert errors[-1] < 1e-5 * P0
    assert errors[1] < errors[0] / 3.0 and errors[2] < errors[1] / 3.0


def test_dilatancy_term_vanishes_at_the_critical_state():
    """On the critical-state line (D = 0: p_cs = p0 at the start volume) and at the
    critical ratio (S = 0) under shear towards it, no row moves."""
    params = DilatancyParameters(**{**SHARED, "A_max": 0.0, "A0": 0.0}, D=0.0, gamma_cs=0.01)
    gamma = np.linspace(0.0, 0.05, 51)
    out = integrate(params, np.zeros_like(gamma), gamma, P0, SHARED["s_max"] * P0, substeps=4)
    np.testing.assert_allclose(out["sigma_v"], P0, rtol=1e-13)
    np.testing.assert_allclose(out["sigma_dev"], SHARED["s_max"] * P0, rtol=1e-13)


def test_dilatancy_term_vanishes_at_the_elastic_start():
    """S_e = 1 at an isotropic start: the first increment's d sigma_v/d gamma
    is the coupling A0 alone, as in elastic_coupling."""
    gamma = np.linspace(0.0, 1e-9, 3)
    a = integrate(ElasticCouplingParameters(**SHARED), np.zeros(3), gamma, P0, 0.0, substeps=4)
    b = integrate(DilatancyParameters(**SHARED, D=-5000.0, gamma_cs=0.01), np.zeros(3), gamma, P0, 0.0, substeps=4)
    slope = np.diff(b["sigma_v"]) / np.diff(gamma)
    np.testing.assert_allclose(slope, np.diff(a["sigma_v"]) / np.diff(gamma), rtol=1e-3)


def test_undrained_pressure_settles_in_the_variants_not_in_the_paper():
    """Long constant-volume shear: every variant's d sigma_v/d gamma goes
    to 0 (the coupling acts on the elastic fraction, which vanishes at the
    critical state; the dilatancy term relaxes to the critical-state line,
    exponentially in the plastic shear over gamma_cs); the paper's tends to A_max."""
    gamma = np.linspace(0.0, 0.5, 1001)
    for params in _all():
        out = integrate(params, np.zeros_like(gamma), gamma, P0, 0.0, substeps=2)
        slope = np.diff(out["sigma_v"]) / np.diff(gamma)
        if params.variant == "paper":
            assert slope[-1] == pytest.approx(SHARED["A_max"], rel=1e-3)
        elif params.variant == "dilatancy":
            # 0.25 of plastic shear = 5 gamma_cs between the two: a factor e^5 = 150
            assert abs(slope[-1]) < abs(slope[499]) / 100 and abs(slope[-1]) < 1e-3 * SHARED["A_max"]
            assert out["sigma_v"][-1] == pytest.approx(0.9 * P0, rel=1e-3)   # settled at p_cs
        else:
            assert abs(slope[-1]) < 1e-9 * SHARED["A_max"], params.variant


def test_drained_volume_settles_with_dilatancy():
    """Drained biaxial (sigma_xx held): the dilatancy variant's eps_v stops
    changing once the critical ratio is reached; the paper's keeps changing
    (its coupling A d gamma never stops)."""
    m = 801
    eps_yy = np.linspace(0.0, 0.4, m)
    eps_xx = np.full(m, np.nan)
    eps_xx[0] = 0.0
    tail = slice(-81, None)
    changes = {}
    for params in (ModelParameters(**SHARED), DilatancyParameters(**SHARED, D=-200.0, gamma_cs=0.05)):
        out = integrate_mixed(params, eps_xx, eps_yy, np.full(m, P0), np.full(m, np.nan), P0, 0.0, substeps=2)
        ev = out["eps_v"]
        changes[params.variant] = abs(ev[-1] - ev[tail.start]) / np.max(np.abs(ev))
    assert changes["dilatancy"] < 1e-3
    assert changes["paper"] > 1e-2


def test_roundoff_shear_on_an_isotropic_leg_has_sign_zero():
    """The recorded gamma of an isotropic leg is round-off (~1e-17): the
    variants take sign 0 there (S = 1, anisotropy target 0); the paper, unchanged,
    takes the sign of the noise."""
    rng = np.random.default_rng(3)
    eps_v = np.linspace(0.0, 0.01, 101)
    gamma = rng.choice([-2.8e-17, 0.0, 2.8e-17], size=101)
    for params in _all():
        out = integrate(params, eps_v, gamma, P0, 0.5, substeps=4)
        if params.variant == "paper":
            assert np.ptp(out["S"]) > 1e-3
        else:
            assert np.all(out["S"] == 1.0), params.variant


@pytest.mark.parametrize("variant", range(4))
def test_mixed_control_is_consistent_for_every_variant(variant):
    """Drained biaxial: sigma_xx held to 1e-8, and the solved strains fed
    back strain-driven give the same stresses to 1e-8."""
    params = _all()[variant]
    m = 201
    eps_yy = 0.05 * (1 - np.cos(np.pi * np.linspace(0, 1, m))) / 2
    eps_xx = np.full(m, np.nan)
    eps_xx[0] = 0.0
    out = integrate_mixed(params, eps_xx, eps_yy, np.full(m, P0), np.full(m, np.nan), P0, 0.0, substeps=4)
    assert np.max(np.abs(out["sigma_xx"] - P0)) / P0 < 1e-8
    again = integrate_mixed(params, out["eps_xx"], eps_yy, np.full(m, np.nan), np.full(m, np.nan), P0, 0.0,
                            substeps=4)
    for name in ("sigma_v", "sigma_dev", "A"):
        np.testing.assert_allclose(again[name], out[name], rtol=1e-8, atol=1e-8 * P0)


def test_variant_parameters_are_validated():
    with pytest.raises(ValueError, match="gamma_cs"):
        DilatancyParameters(**SHARED, gamma_cs=0.0)
    with pytest.raises(ValueError, match="D"):
        DilatancyParameters(**SHARED, D=float("nan"))
    with pytest.raises(ValueError, match="params must be a ModelParameters"):
        integrate({"B": 1.0}, [0.0, 0.1], [0.0, 0.0], P0, 0.0)


def test_paper_variant_is_bit_identical_to_the_model_before_the_variants():
    """golden/paper_model.json holds the paper's model as it was before the
    variants existed (the single-module solver/model.py), on a reversing
    pure shear, a diagonal path and an isotropic leg with round-off gamma,
    both rate factors, and a drained biaxial path under mixed control: the
    reference variant reproduces every number exactly."""
    import json
    from pathlib import Path

    golden = json.loads((Path(__file__).parent / "golden" / "paper_model.json").read_text())
    for name, case in golden["strain_driven"].items():
        params = ModelParameters(**golden["parameters"], anisotropy_rate_factor=case["rate"])
        out = integrate(params, case["eps_v"], case["gamma"], 100.0, 0.3, substeps=3)
        for key in ("sigma_v", "sigma_dev", "A", "S"):
            assert out[key].tolist() == case[key], (name, key)
    case = golden["mixed"]["biaxial"]
    m = len(case["eps_yy"])
    eps_xx = np.full(m, np.nan)
    eps_xx[0] = 0.0
    out = integrate_mixed(ModelParameters(**golden["parameters"]), eps_xx, case["eps_yy"], np.full(m, 100.0),
                          np.full(m, np.nan), 100.0, 0.0, substeps=4)
    for key in ("eps_xx", "sigma_v", "sigma_dev", "A", "S"):
        assert out[key].tolist() == case[key], key


def _oracle_path(params, eps_v, gamma, sigma_v0, sigma_dev0, substeps):
    """The strain-controlled path of ``integrate`` with the Python increments
    of before solver.model._laws (tests/solver/oracles.py)."""
    from oracles import paper_increment_py, variant_increment_py

    law = law_of(params)
    state = law.start(params, sigma_v0, sigma_dev0, float(params.A0))
    d_eps, d_gam = np.diff(eps_v) / substeps, np.diff(gamma) / substeps
    rows = []
    for de, dg in zip(d_eps.tolist(), d_gam.tolist()):
        if law.name == "paper":
            step = paper_increment_py(params, state, de, dg, substeps)
        else:
            step = variant_increment_py(params, law.memory, law.dilatancy, state, de, dg, substeps)
        if step is None:
            return rows, len(rows)   # sigma_v <= 0 in increment k = len(rows)
        state, S = step
        rows.append((state[0], state[1], state[2], S))
    return rows, None


@pytest.mark.parametrize("rate", ["one", "S"])
@pytest.mark.parametrize("substeps", [1, 4])
def test_c_laws_give_the_bits_of_the_python_scheme(rate, substeps):
    """The increments in C (solver.model._laws, compiled without FMA
    contraction) give exactly the bits of the Python scheme they replace,
    for every variant, on random reversing diagonal paths from a sheared
    start, with isotropic stretches of round-off shear; and a path that
    extends too far fails at the same increment with the same message."""
    rng = np.random.default_rng(11)
    for trial in range(3):
        m = 400
        t = np.linspace(0.0, 1.0, m)
        gamma = 0.03 * np.sin(2 * np.pi * (1.5 + trial) * t) + rng.normal(0.0, 2e-4, m)
        gamma[150:200] = gamma[150] + rng.normal(0.0, 1e-17, 50)   # round-off shear on an isotropic stretch
        eps_v = np.cumsum(rng.normal(2e-5, 1e-4, m))
        for params in _all(anisotropy_rate_factor=rate, A0=rng.uniform(-50, 50)):
            out = integrate(params, eps_v, gamma, P0, 3.0, substeps=substeps)
            rows, failed = _oracle_path(params, eps_v, gamma, P0, 3.0, substeps)
            assert failed is None
            want = np.array(rows)
            for col, key in enumerate(("sigma_v", "sigma_dev", "A")):
                assert np.array_equal(out[key][1:], want[:, col]), (type(params).__name__, key)
            assert np.array_equal(out["S"][1:], want[:, 3]), type(params).__name__
    eps_v = -np.linspace(0.0, 0.05, 200)   # extension: 2B eps_v takes sigma_v below zero
    gamma = np.linspace(0.0, 0.01, 200)
    for params in _all(anisotropy_rate_factor=rate):
        _, failed = _oracle_path(params, eps_v, gamma, P0, 0.0, substeps)
        assert failed is not None
        with pytest.raises(ModelError, match=f"in the increment to point {failed + 1}:"):
            integrate(params, eps_v, gamma, P0, 0.0, substeps=substeps)
