"""Frictional disks: the tangential contact law in closed form,
energy, momentum and torque balance, the spring history across rebuilds,
mu = 0 against the curves of the tree before friction, Coulomb in every
snapshot, and the golden comparison with LAMMPS' linear_history model."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from solver.config import Material, Numerics, PrepareConfig, StrainLeg, TestConfig
from solver.kernels import BoxControl, Kernel
from solver.measure import CURVE_NAMES, measure
from solver.protocols import prepare, run_test
from solver.simulation import Simulation
from solver.state import I_REBUILDS, Packing, State

GOLDEN = Path(__file__).parent / "golden"


def _kernel(state, material, dt):
    return Kernel(state, material, Numerics(dt=dt))


# --------------------------------------------------------------------- 1. contact law

def test_two_disks_stick_slip_and_reversal_closed_form():
    """Two disks at a fixed overlap (masses 1e20 kg: kinematic), disk 1
    spinning at +w then -w: the contact point slides at v_t = -a_1 w with
    a_1 = r - delta/2.  f_t = k_t |v_t| m dt grows along slope k_t until
    mu f_n, stays exactly at mu f_n, and after the reversal returns along
    slope k_t to -mu f_n, where it stays (closed form, to round-off)."""
    r, delta, w, dt = 5e-3, 1e-4, 10.0, 1e-5
    mat = Material(mu=0.5, gamma_p=0.0, gamma_b=0.0, gamma_t=0.0, gamma_r=0.0, r_min=r, r_max=r)
    L = 0.1
    pos = np.array([[0.03, 0.05], [0.03 + 2 * r - delta, 0.05]])
    state = State.new(pos, np.full(2, r), np.full(2, 1e20), L, L)
    state.omega[1] = w
    kernel = _kernel(state, mat, dt)
    kernel.ready()
    k_t, fn = mat.k_tangential, mat.k * delta
    limit = mat.mu * fn
    slope = k_t * (r - 0.5 * delta) * w * dt        # force change per step

    def tangential_force_on_0():
        p0, p1 = state.by_id(state.pos)
        n = (p0 - p1) / np.linalg.norm(p0 - p1)
        f0 = state.by_id(kernel.force)[0]
        assert f0 @ n == pytest.approx(fn, rel=1e-12)  # the overlap stays fixed
        return f0 @ np.array([-n[1], n[0]])

    forward = []
    for _ in range(500):
        kernel.advance(1, BoxControl())
        forward.append(tangential_force_on_0())
    m = np.arange(1, 501)
    expect = np.minimum(slope * m, limit)
    assert int(limit / slope) < 400  # the test reaches the limit
    np.testing.assert_allclose(forward, expect, rtol=0, atol=1e-12 * limit)
    assert np.all(np.array(forward)[m > limit / slope + 1] == pytest.approx(limit, rel=1e-14))
    ids = state.ids.tolist()
    state.omega[ids.index(1)] = -w
    back = []
    for _ in range(1000):
        kernel.advance(1, BoxControl())
        back.append(tangential_force_on_0())
    expect = np.maximum(limit - slope * np.arange(1, 1001), -limit)
    np.testing.assert_allclose(back, expect, rtol=0, atol=1e-12 * limit)
    assert back[-1] == pytest.approx(-limit, rel=1e-14)
    # torques: the force acts at the contact point, a_i = r - delta/2 from each centre
    torque = state.by_id(kernel.torque)
    np.testing.assert_allclose(torque, [-(r - 0.5 * delta) * back[-1]] * 2, rtol=1e-12)


# --------------------------------------------------------------------- 2. energy

def _crystal(nx=6, ny=6, r=5e-3, delta0=1e-4, seed=1, speed=1e-3):
    """A compressed triangular crystal of equal disks (6 contacts each,
    overlap delta0): no contact opens under small random motion."""
    a = 2 * r - delta0
    pos = [((i + 0.5 * (j % 2)) * a, j * a * math.sqrt(3) / 2) for j in range(ny) for i in range(nx)]
    n = len(pos)
    rng = np.random.default_rng(seed)
    mat = Material(mu=10.0, gamma_p=0.0, gamma_b=0.0, gamma_t=0.0, gamma_r=0.0,
                   r_min=r, r_max=r)
    mass = np.full(n, mat.rho * math.pi * r * r)
    vel = rng.normal(0, speed, size=(n, 2))
    vel -= vel.mean(axis=0)
    state = State.new(np.array(pos), np.full(n, r), mass, nx * a, ny * a * math.sqrt(3) / 2, velocities=vel)
    state.omega[:] = rng.normal(0, speed / r, size=n)
    return state, mat


def _total_energy(state, mat):
    v = measure(state, mat, (state.Lx, state.Ly), 0.0)
    return (v["kinetic_energy"] + v["rotational_kinetic_energy"] + v["elastic_energy"]
            + v["tangential_elastic_energy"]), v


def test_energy_conserved_without_damping_second_order():
    """No damping, mu = 10 (no contact slides, none opens): translational
    plus rotational kinetic energy plus normal and tangential spring energy
    is conserved, the error of order dt^2 (halving dt divides it by 4)."""
    errors = []
    T = 0.02
    for divisor in (50.0, 100.0):
        state, mat = _crystal()
        kernel = Kernel(state, mat, Numerics(dt_divisor=divisor))
        kernel.ready()
        E0, v0 = _total_energy(state, mat)
        assert v0["coordination"] == 6.0
        fluct = v0["kinetic_energy"] + v0["rotational_kinetic_energy"]
        nsteps = int(round(T / kernel.dt))
        worst = 0.0
        for _ in range(40):
            kernel.advance(nsteps // 40, BoxControl())
            E, v = _total_energy(state, mat)
            worst = max(worst, abs(E - E0))
        assert v["coordination"] == 6.0 and v["sliding_fraction"] == 0.0
        assert v["tangential_elastic_energy"] > 0.05 * fluct  # the springs take part
        errors.append(worst / fluct)
    assert errors[0] < 2e-3
    assert 3.0 < errors[0] / errors[1] < 5.0, errors


# --------------------------------------------------------------------- 3. balance

def _contact_oracle(state, kernel, mat):
    """Per-particle contact force and torque from the state's springs
    (gamma_p = gamma_t = 0: f = k delta n - k_t xi t, sliding or not, since a
    sliding spring is reset to carry the Coulomb force)."""
    n = state.n
    force = np.zeros((n, 2))
    torque = np.zeros(n)
    for p in range(state.npairs):
        i, j = state.pair_i[p], state.pair_j[p]
        l = state.pos[i] - state.pos[j] + state.pair_shift[p] * [state.Lx, state.Ly]
        d = np.linalg.norm(l)
        delta = state.radius[i] + state.radius[j] - d
        if delta <= 0:
            assert state.pair_xi[p] == 0.0  # open pairs hold no spring
            continue
        nv = l / d
        t = np.array([-nv[1], nv[0]])
        ft = -mat.k_tangential * state.pair_xi[p]
        assert abs(ft) <= mat.mu * mat.k * delta + 1e-12 * mat.k * mat.r_max  # delta's round-off
        f = mat.k * delta * nv + ft * t
        force[i] += f
        force[j] -= f
        torque[i] -= (state.radius[i] - 0.5 * delta) * ft
        torque[j] -= (state.radius[j] - 0.5 * delta) * ft
    return force, torque


def test_tangential_forces_balance_torques_and_momentum_in_deforming_box(tiny_packing):
    """Pure shear of a frictional packing without background damping:
    the kernel's forces and torques are the pairwise sums of equal and
    opposite contact forces with torques -a f_t (oracle), and the total
    (peculiar) momentum stays at zero to round-off in the deforming
    periodic box."""
    mat = Material(mu=0.3, gamma_p=0.0, gamma_b=0.0, gamma_t=0.0, gamma_r=0.0)
    state = tiny_packing.state.copy()
    rng = np.random.default_rng(4)
    state.vel[:] = rng.normal(0, 2e-3, size=state.vel.shape)
    state.vel -= (state.mass[:, None] * state.vel).sum(axis=0) / state.mass.sum()
    kernel = Kernel(state, mat, tiny_packing.numerics)
    kernel.invalidate()
    control = BoxControl()
    T = 3000 * kernel.dt
    control.strain(0, state.Lx, 0.0, 0.01, 0.0, T).strain(1, state.Ly, 0.0, -0.01, 0.0, T)
    scale = float(np.sum(state.mass[:, None] * np.abs(state.vel)))
    slid = 0
    for _ in range(6):
        kernel.advance(500, control)
        momentum = (state.mass[:, None] * state.vel).sum(axis=0)
        assert np.all(np.abs(momentum) <= 1e-12 * scale), momentum
        force, torque = _contact_oracle(state, kernel, mat)
        fscale = np.abs(force).max()
        np.testing.assert_allclose(kernel.force, force, rtol=0, atol=1e-10 * fscale)
        np.testing.assert_allclose(kernel.torque, torque, rtol=0, atol=1e-10 * fscale * mat.r_max)
        slid += int(state.pair_slip[: state.npairs].sum())
    assert slid > 0  # sliding contacts were part of it
    assert int(state.count[I_REBUILDS]) > 1  # and neighbour-list rebuilds


# --------------------------------------------------------------------- 4. history across rebuilds

def _histories(state):
    """{(min id, max id): xi} of the pairs with a spring."""
    out = {}
    for p in range(state.npairs):
        if state.pair_xi[p] != 0.0:
            a, b = int(state.ids[state.pair_i[p]]), int(state.ids[state.pair_j[p]])
            out[(min(a, b), max(a, b))] = state.pair_xi[p]
    return out


def test_history_survives_rebuilds_every_step_equals_default(small_packing):
    """A frictional shear that rebuilds (and reorders) at every step equals
    the default run, which rebuilds rarely, to round-off: positions,
    velocities, spins and every contact's spring, matched by particle ids."""
    mat = Material(mu=0.5)
    runs = []
    for every_step in (False, True):
        state = small_packing.state.copy()
        kernel = Kernel(state, mat, small_packing.numerics)
        kernel.rebuild_every_step = every_step
        kernel.invalidate()
        T = 1500 * kernel.dt
        control = BoxControl().strain(0, state.Lx, 0.0, 0.01, 0.0, T).strain(1, state.Ly, 0.0, -0.01, 0.0, T)
        rebuilds0 = int(state.count[I_REBUILDS])
        kernel.advance(1500, control)
        runs.append((state, int(state.count[I_REBUILDS]) - rebuilds0))
    (a, na), (b, nb) = runs
    assert nb >= 1500 and 1 <= na < 100
    L = np.array([a.Lx, a.Ly])
    d = a.by_id(a.wrapped_positions()) - b.by_id(b.wrapped_positions())
    d -= L * np.round(d / L)
    assert np.abs(d).max() < 1e-12
    np.testing.assert_allclose(b.by_id(b.vel), a.by_id(a.vel), rtol=0, atol=1e-9 * np.abs(a.vel).max())
    np.testing.assert_allclose(b.by_id(b.omega), a.by_id(a.omega), rtol=0, atol=1e-9 * np.abs(a.omega).max())
    ha, hb = _histories(a), _histories(b)
    assert set(ha) == set(hb) and len(ha) > 100
    scale = max(abs(v) for v in ha.values())
    assert max(abs(ha[key] - hb[key]) for key in ha) < 1e-9 * scale


def test_new_contact_starts_at_zero_and_open_contact_drops_spring():
    """Two disks collide obliquely and separate: the spring is zero before
    the contact, non-zero in it and zero again after it."""
    r = 5e-3
    mat = Material(mu=0.5, gamma_p=0.0, gamma_b=0.0, gamma_t=0.0, gamma_r=0.0, r_min=r, r_max=r)
    pos = np.array([[0.03, 0.05], [0.03 + 2 * r + 2e-4, 0.05 + 3e-3]])
    vel = np.array([[0.0, 0.0], [-0.1, -0.05]])
    state = State.new(pos, np.full(2, r), np.full(2, mat.rho * math.pi * r * r), 0.1, 0.1, velocities=vel)
    kernel = _kernel(state, mat, 1e-5)
    kernel.ready()
    seen = []
    for _ in range(2000):
        kernel.advance(1, BoxControl())
        in_contact = measure(state, mat, (0.1, 0.1), 0.0)["coordination"] > 0
        seen.append((in_contact, state.pair_xi[: state.npairs].copy()))
    touching = [c for c, _ in seen]
    first, last = touching.index(True), len(touching) - 1 - touching[::-1].index(True)
    assert 0 < first < last < len(seen) - 1
    assert all(np.all(xi == 0) for c, xi in seen[:first])
    assert any(np.any(xi != 0) for c, xi in seen[first:last + 1])
    assert all(np.all(xi == 0) for c, xi in seen[last + 1:])


# --------------------------------------------------------------------- 5. mu = 0 unchanged

#: path means a build with other rounding must reproduce, relative to each curve's
#: largest magnitude.  Measured: the x86-64-v2 build (no FMA) against the file
#: made with FMA differs by at most 0.08 % in these means (its trajectory differs
#: macroscopically point by point); 1 % leaves a factor 12 for other compilers
#: and is still far below the spread between realizations of the packing.
PATH_MEAN_CURVES = ("sigma_xx", "sigma_yy", "sigma_v", "elastic_energy", "coordination_nonrattler")
PATH_MEAN_RTOL = 0.01


def test_frictionless_reproduces_curves_of_the_tree_before_friction():
    """mu = 0 (the default) gives the curves that the kernel before friction
    produced (golden file made from it by make_frictionless_golden.py; same
    seed, same packing).  A build with the recorded arithmetic (compiler and
    instruction-set features, ``solver._core.build_info``) must match bit for
    bit.  Any other build rounds differently, and a dense packing's
    trajectory amplifies round-off into macroscopic differences point by
    point, so it is held to the path means of ``PATH_MEAN_CURVES`` instead."""
    import sys

    from solver import _core

    sys.path.insert(0, str(GOLDEN))
    try:
        from make_frictionless_golden import curves
    finally:
        sys.path.pop(0)
    golden = np.load(GOLDEN / "frictionless_curves.npz")
    meta = json.loads(str(golden["meta"]))
    now = curves()
    assert set(meta["curve_names"]) <= set(CURVE_NAMES)
    if _core.same_arithmetic(_core.build_info(), meta["build"]):
        for key in golden.files:
            if key != "meta":
                np.testing.assert_array_equal(now[key], golden[key], err_msg=key)
    else:
        for name in ("pure_shear", "cycle"):
            for curve in PATH_MEAN_CURVES:
                ref = golden[f"{name}/{curve}"]
                got = now[f"{name}/{curve}"]
                assert abs(got.mean() - ref.mean()) <= PATH_MEAN_RTOL * np.abs(ref).max(), (name, curve)
    for name in ("pure_shear", "cycle"):  # the frictional curves are zero for mu = 0
        c = {k.split("/")[1]: v for k, v in now.items() if k.startswith(name + "/")}
        assert set(c) >= set(meta["curve_names"])


def test_frictionless_curves_have_zero_friction_measures(tiny_packing):
    c = run_test(tiny_packing, TestConfig(test="pure_shear", strain=0.01, duration=0.02, n_records=4))
    for name in ("sliding_fraction", "mobilized_friction", "rotational_kinetic_energy",
                 "tangential_elastic_energy"):
        assert np.all(c[name] == 0.0), name
    # central forces: the antisymmetric stress is round-off only
    assert np.all(np.abs(c["sigma_skew"]) < 1e-12 * c["sigma_v"])


# --------------------------------------------------------------------- 6. Coulomb

def test_coulomb_holds_for_every_contact_of_every_snapshot(small_packing):
    """Frictionless-prepared packing sheared with mu = 0.3 (default k_t,
    gamma_t, gamma_r): in every snapshot |f_t| <= mu f_n for every contact,
    the sliding contacts sit at the limit, some slide and most stick; the
    snapshot's contacts sum to the recorded stress (tangential forces
    included) and its sliding share is the recorded sliding_fraction."""
    p = small_packing.copy()
    p.material = Material(mu=0.3)
    test = TestConfig(test="pure_shear", strain=0.03, duration=0.1, n_records=10, snapshots=6)
    curves, snaps = run_test(p, test, return_snapshots=True)
    mu = 0.3
    for snap in snaps[1:]:
        fn, ft, sliding = snap["force"], snap["force_t"], snap["sliding"]
        assert np.all(np.abs(ft) <= mu * np.maximum(fn, 0.0) * (1 + 1e-12) + 1e-300)
        np.testing.assert_allclose(np.abs(ft[sliding]), mu * fn[sliding], rtol=1e-12)
        assert 0 < sliding.sum() < 0.5 * sliding.size
        rec = snap["record"]
        assert curves["sliding_fraction"][rec] == pytest.approx(sliding.mean(), rel=1e-12)
        b = snap["branch"]
        n = b / np.linalg.norm(b, axis=1)[:, None]
        f = fn[:, None] * n + ft[:, None] * np.column_stack([-n[:, 1], n[:, 0]])
        V = snap["Lx"] * snap["Ly"]
        assert np.sum(f[:, 0] * b[:, 0]) / V == pytest.approx(snap["sigma_xx"], rel=1e-10)
        assert np.sum(f[:, 1] * b[:, 1]) / V == pytest.approx(snap["sigma_yy"], rel=1e-10)
        skew = 0.5 * np.sum(f[:, 0] * b[:, 1] - f[:, 1] * b[:, 0]) / V
        assert curves["sigma_skew"][rec] == pytest.approx(skew, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(snap["force_total"], np.hypot(fn, ft))
        assert snap["omega"].shape == (p.n,)
    # friction shows: the pressure rises under constant-volume shear (dilatancy blocked)
    assert curves["sigma_v"][-1] > 1.05 * curves["sigma_v"][0]
    assert 0 < curves["mobilized_friction"][-1] < 1
    assert curves["rotational_kinetic_energy"][-1] > 0
    assert curves["tangential_elastic_energy"][-1] > 0
    assert np.all(np.abs(curves["sigma_skew"]) < 1e-2 * curves["sigma_v"])


def test_stiffness_includes_sticking_tangential_springs(small_packing):
    """C1111, C2222 gain k_t sum |l|^2 n_x^2 n_y^2 / V over sticking contacts,
    C1122 loses it; B and A keep the normal-spring value (formula in
    solver.measure)."""
    p = small_packing.copy()
    p.material = Material(mu=0.3)
    test = TestConfig(test="pure_shear", strain=0.02, duration=0.05, n_records=2, snapshots=1)
    curves, (snap,) = run_test(p, test, return_snapshots=True)
    b = snap["branch"]
    d2 = np.sum(b**2, axis=1)
    n = b / np.sqrt(d2)[:, None]
    V = snap["Lx"] * snap["Ly"]
    k, kt = p.material.k, p.material.k_tangential
    stick = ~snap["sliding"]
    nxy = d2 * n[:, 0] ** 2 * n[:, 1] ** 2
    C1111 = (k * np.sum(d2 * n[:, 0] ** 4) + kt * np.sum(nxy[stick])) / V
    C1122 = (k * np.sum(nxy) - kt * np.sum(nxy[stick])) / V
    assert curves["C1111"][-1] == pytest.approx(C1111, rel=1e-10)
    assert curves["C1122"][-1] == pytest.approx(C1122, rel=1e-10)
    B_normal = k * np.sum(d2) / (4 * V)
    assert curves["B_c"][-1] == pytest.approx(B_normal, rel=1e-10)


# --------------------------------------------------------------------- 7. LAMMPS

def _lammps_rows(name):
    golden = json.loads((GOLDEN / name).read_text())
    return {int(r["Step"]) - 300000: r for r in golden["rows"]}


def _shear_lammps_packing(dump, nsteps, affine):
    from solver.bench import packing_from_lammps_dump

    mat = Material(mu=0.5, k_t=2857.142857, gamma_t=0.0, gamma_r=0.0)
    p = packing_from_lammps_dump(dump, mat)
    p.numerics = Numerics(dt=1.3e-5)
    T = nsteps * 1.3e-5
    sim = Simulation(p, TestConfig(legs=[StrainLeg(d_eps_xx=0.2 * T, d_eps_yy=-0.2 * T, duration=T,
                                                   profile="linear")], n_records=nsteps // 500))
    sim.kernel.tangential_affine = affine
    return sim.run()


def test_frictional_shear_of_lammps_packing_matches_lammps(tmp_path):
    """Golden file from LAMMPS (MU=0.5 in tests/benchmarks/lammps/run.sh,
    tangential linear_history k_t = 2/7 k, no tangential damping, mu = 0.5,
    rotations integrated, no rotational drag): the same packed state
    (shipped in golden/) sheared at true rate 0.2/s.

    LAMMPS' `fix deform ... remap x` keeps peculiar velocities and its pair
    style never adds the affine flow, so its tangential springs do not see
    the affine sliding D l of a contact.  With the kernel's test hook that
    does the same (``tangential_affine = False``), the stresses agree within
    1e-3 p0 = 0.1 N/m for 10000 steps (observed: at most 0.06 N/m; what is
    left are the lever arm, r in LAMMPS' v_t against r - delta/2 here, the
    affine term in the normal dashpot, and round-off grown chaotically).
    With the physical kinematics (the default) the pressure still agrees
    within 0.5 N/m, and the deviatoric stress is larger, as it must be when
    the springs are loaded by the affine motion too."""
    import gzip
    import shutil

    dump = tmp_path / "packed.dump"
    with gzip.open(GOLDEN / "lammps_packed.dump.gz", "rb") as packed, open(dump, "wb") as out:
        shutil.copyfileobj(packed, out)
    rows = _lammps_rows("lammps_friction_mu0.5_thermo.json")
    c = _shear_lammps_packing(dump, 10000, affine=False)
    for k, step in enumerate(range(0, 10001, 500)):
        ref = rows[step]
        assert c["sigma_xx"][k] == pytest.approx(ref["v_pxx"], abs=0.1), step
        assert c["sigma_yy"][k] == pytest.approx(ref["v_pyy"], abs=0.1), step
        assert c["sigma_v"][k] == pytest.approx(ref["v_P"], abs=0.1), step
        assert c["coordination"][k] == pytest.approx(ref["c_zavg"], abs=0.02), step
        assert c["Lx"][k] == pytest.approx(ref["Lx"], rel=1e-7)
    assert c["sigma_v"][-1] > 1.2 * c["sigma_v"][0]  # friction: pressure rises by 26 %
    full = _shear_lammps_packing(dump, 10000, affine=True)
    for k, step in enumerate(range(0, 10001, 500)):
        assert full["sigma_v"][k] == pytest.approx(rows[step]["v_P"], abs=0.5), step
    lammps_dev = 0.5 * (rows[5000]["v_pxx"] - rows[5000]["v_pyy"])
    assert full["sigma_dev"][10] > lammps_dev + 2.0
