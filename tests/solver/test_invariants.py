"""Conservation laws and invariances of the integrator and the box."""
import math

import numpy as np
import pytest

from solver.config import Material, Numerics, StrainLeg, TestConfig
from solver._core import S_ELASTIC
from solver.kernels import BoxControl, Kernel, contact_sums
from solver.measure import stress_tensor
from solver.simulation import Simulation
from solver.state import B_LXDOT, B_LYDOT, I_FORCES_READY, I_NPAIRS, Packing, State


def undamped(packing, rms_speed=0.05, seed=0):
    """The packing with all damping off and random velocities (zero total momentum)."""
    p = packing.copy()
    p.material = Material(gamma_p=0.0, gamma_b=0.0)
    rng = np.random.default_rng(seed)
    v = rng.normal(0, rms_speed, p.state.vel.shape)
    v -= (p.state.mass[:, None] * v).sum(0) / p.state.mass.sum()
    p.state.vel[:] = v
    p.state.count[I_FORCES_READY] = 0  # forces must be recomputed for the new velocities
    return p


def energy_series(packing, dt, total_time, samples):
    p = packing.copy()
    p.numerics = Numerics(dt=dt)
    k = Kernel(p.state, p.material, p.numerics)
    k.invalidate()
    steps = int(round(total_time / dt))
    every = steps // samples
    energies = []
    for _ in range(samples + 1):
        cs = contact_sums(p.state, p.material, with_contacts=False)
        energies.append(cs.sums[S_ELASTIC] + 0.5 * np.sum(p.state.mass[:, None] * p.state.vel**2))
        k.advance(every, BoxControl())
    return np.array(energies)


def test_energy_conservation_without_damping(small_packing):
    """Vigorous motion (contacts open and close): drift below 1e-4 over 1e4 steps."""
    p = undamped(small_packing, rms_speed=0.05)
    dt = p.numerics.time_step(p.material)
    e = energy_series(p, dt, 10_000 * dt, 200)
    assert abs(e[-1] - e[0]) / e[0] < 1e-4
    assert np.max(np.abs(e - e[0])) / e[0] < 1e-3


def test_energy_fluctuation_scales_as_dt_squared(small_packing):
    """Velocity Verlet is second order: halving dt divides the energy
    fluctuation by 4.  Small vibrations about the packed state, so that the
    smooth part of the error dominates; with many contact openings per
    trajectory (kinks of the force law) the ratio becomes noisy, chaos
    making the dt and dt/2 trajectories differ."""
    p = undamped(small_packing, rms_speed=0.003)
    dt = p.numerics.time_step(p.material)
    stds = [np.std(energy_series(p, h, 10_000 * dt, 200)) for h in (dt, dt / 2, dt / 4)]
    for coarse, fine in zip(stds, stds[1:]):
        assert 3.3 < coarse / fine < 4.8, stds


def test_momentum_conserved_with_contact_damping_and_deforming_box(small_packing):
    p = small_packing.copy()
    p.material = Material(gamma_b=0.0)  # contact damping on, background drag off
    rng = np.random.default_rng(1)
    p.state.vel[:] = rng.normal(0, 0.05, p.state.vel.shape)
    p.state.count[I_FORCES_READY] = 0
    p0 = (p.state.mass[:, None] * p.state.vel).sum(0)
    sim = Simulation(p, TestConfig(legs=[StrainLeg(d_eps_xx=0.02, d_eps_yy=-0.01, duration=0.03)], n_records=5))
    sim.run()
    p1 = (sim.state.mass[:, None] * sim.state.vel).sum(0)
    scale = np.sum(p.state.mass * np.linalg.norm(p.state.vel, axis=1))
    assert np.all(np.abs(p1 - p0) < 1e-12 * scale)


def test_translation_across_periodic_boundaries_changes_nothing(small_packing):
    test = TestConfig(legs=[StrainLeg(d_eps_xx=0.01, d_eps_yy=-0.01, duration=0.02)], n_records=10)
    ref = Simulation(small_packing, test).run()

    def moved_run(move):
        moved = small_packing.copy()
        moved.state.pos[:] = move(moved.state.pos)
        moved.state.count[I_NPAIRS] = 0  # force a fresh list from the moved positions
        sim = Simulation(moved, test)
        sim.kernel.invalidate()
        return sim.run()

    got = moved_run(lambda pos: pos + np.array([0.37, 0.61]) * [small_packing.state.Lx, small_packing.state.Ly])
    # the shifted positions round differently (by an ulp or so), and a dense packing's
    # dynamics amplify round-off (by about 1e6 over this run, more without FMA): the
    # oracle is the same run with every coordinate moved by one ulp, and the shift may
    # change the curves no more than that (10x margin for the few ulps of the shift)
    ulp = moved_run(lambda pos: np.nextafter(pos, np.inf))
    scales = {"sigma_xy": np.max(ref["sigma_v"])}
    for name in ("sigma_xx", "sigma_yy", "sigma_xy", "elastic_energy", "coordination", "F_xx", "C1111"):
        scale = scales.get(name, np.max(np.abs(ref[name])))
        chaos = np.max(np.abs(ulp[name] - ref[name]))
        assert chaos <= 1e-6 * scale, name  # round-off amplification, not a change of state
        assert np.max(np.abs(got[name] - ref[name])) <= 10 * chaos + 1e-12 * scale, name


def test_stress_tensor_is_symmetric(small_packing):
    sim = Simulation(small_packing, TestConfig(legs=[StrainLeg(d_eps_xx=0.03, d_eps_yy=-0.03, duration=0.02)], n_records=2))
    sim.run()
    s = stress_tensor(sim.state, small_packing.material)
    assert abs(s[0, 1] - s[1, 0]) <= 1e-12 * abs(s[0, 0])
    assert s[0, 0] > 0 and s[1, 1] > 0  # compression positive


def test_no_contacts_no_fluctuating_velocity():
    """A dilute gas at rest follows the affine flow exactly: the peculiar
    velocities stay zero through a cycle of deformation."""
    rng = np.random.default_rng(2)
    m = Material()
    n = 30
    L = 1.0
    pos = (np.arange(n)[:, None] * [0.031, 0.029] + 0.01) % L  # far apart
    st = State.new(pos + rng.uniform(0, 1e-3, (n, 2)), np.full(n, m.r_min), np.full(n, m.m_min), L, L)
    p = Packing(st, m)
    legs = [StrainLeg(d_eps_xx=0.2, d_eps_yy=-0.2, duration=0.02), StrainLeg(d_eps_xx=-0.3, d_eps_yy=0.1, duration=0.02)]
    sim = Simulation(p, TestConfig(legs=legs, n_records=10))
    c = sim.run()
    assert np.all(c["coordination"] == 0)
    assert np.all(sim.state.vel == 0.0)
    # positions moved affinely: scaled coordinates unchanged
    s0 = st.pos / [L, L]
    s1 = sim.state.by_id(sim.state.wrapped_positions()) / [sim.state.Lx, sim.state.Ly]
    np.testing.assert_allclose(s1, s0, atol=1e-12)


def test_pure_shear_keeps_area_and_reaches_target(small_packing):
    test = TestConfig(test="pure_shear", strain=0.05, duration=0.05, n_records=20)
    c = Simulation(small_packing, test).run()
    area = c["Lx"] * c["Ly"]
    assert np.max(np.abs(area / area[0] - 1)) < 1e-14
    assert c["gamma"][-1] == pytest.approx(0.05, rel=1e-12)
    assert np.max(np.abs(c["eps_v"])) < 1e-14
    # half-cosine profile
    t = c["time"] / c["time"][-1]
    np.testing.assert_allclose(c["gamma"], 0.05 * (1 - np.cos(np.pi * t)) / 2, atol=1e-13)
    assert c["sigma_dev"][-1] > 0  # horizontal compression: sigma_dev > 0


def test_stress_is_derivative_of_elastic_energy(small_packing):
    """sigma_aa = (1/V) dU/d eps_aa under an affine strain (static state,
    no dashpot contribution), by central finite differences."""
    p = small_packing.copy()
    p.state.vel[:] = 0.0
    p.state.box[[B_LXDOT, B_LYDOT]] = 0.0
    k = Kernel(p.state, p.material, p.numerics)
    k.build()
    V = p.state.Lx * p.state.Ly
    s = stress_tensor(p.state, p.material)
    h = 1e-6
    for axis in (0, 1):
        U = []
        for eps in (h, -h):
            q = p.state.copy()
            lam = math.exp(-eps)
            q.pos[:, axis] *= lam
            q.box[axis] *= lam
            U.append(contact_sums(q, p.material, with_contacts=False).sums[S_ELASTIC])
        dU = (U[0] - U[1]) / (2 * h)
        assert dU / V == pytest.approx(s[axis, axis], rel=1e-6)
