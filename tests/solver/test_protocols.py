"""Preparation, determinism, checkpoint/resume, and strain paths."""
import numpy as np
import pytest

from solver.config import PrepareConfig, StrainLeg, TestConfig, Numerics
from solver.errors import SimulationError
from solver.measure import CURVE_NAMES
from solver.protocols import prepare, run_test
from solver.simulation import Simulation
from solver.state import load_packing


def test_preparation_reaches_p0_isotropically(small_packing):
    cfg = PrepareConfig(**small_packing.provenance["prepare"])
    d = small_packing.provenance["diagnostics"]
    assert abs(d["sigma_xx"] - cfg.p0) <= cfg.pressure_rtol * cfg.p0
    assert abs(d["sigma_yy"] - cfg.p0) <= cfg.pressure_rtol * cfg.p0
    assert d["kinetic_ratio"] <= cfg.kinetic_rtol
    # independent re-measurement of the saved state
    c = run_test(small_packing, TestConfig(test="isotropic", strain=1e-9, duration=1e-4, n_records=1))
    assert c["sigma_v"][0] == pytest.approx(cfg.p0, rel=2 * cfg.pressure_rtol)
    assert abs(c["sigma_dev"][0]) <= 2 * cfg.pressure_rtol * cfg.p0
    assert 0.8 < c["packing_fraction"][0] < 0.9  # dense, frictionless jammed state
    assert c["coordination_nonrattler"][0] >= 4.0  # isostatic bound for frictionless disks


def test_preparation_other_pressure():
    p = prepare(PrepareConfig(n_particles=100, seed=11, p0=30.0))
    d = p.provenance["diagnostics"]
    assert abs(d["pressure"] - 30.0) <= 1e-3 * 30.0


def test_same_seed_bit_identical_and_seeds_differ():
    cfg = PrepareConfig(n_particles=80, seed=5)
    a, b = prepare(cfg), prepare(cfg)
    assert np.array_equal(a.state.pos, b.state.pos)
    test = TestConfig(test="pure_shear", strain=0.02, duration=0.02, n_records=10)
    ca, cb = run_test(a, test), run_test(b, test)
    for name in CURVE_NAMES:
        assert np.array_equal(ca[name], cb[name]), name
    c = prepare(PrepareConfig(n_particles=80, seed=6))
    assert not np.array_equal(c.state.pos, a.state.pos)


def test_save_load_packing_roundtrip(tiny_packing, tmp_path):
    path = tiny_packing.save(tmp_path / "pack.npz")
    back = load_packing(path)
    assert back.provenance["seed"] == 3
    assert back.material == tiny_packing.material
    test = TestConfig(test="isotropic", strain=0.005, duration=0.02, n_records=5)
    ca, cb = run_test(tiny_packing, test), run_test(back, test)
    for name in CURVE_NAMES:
        assert np.array_equal(ca[name], cb[name]), name


def test_resume_midway_equals_uninterrupted(small_packing, tmp_path):
    legs = [StrainLeg(d_eps_xx=0.02, d_eps_yy=-0.02, duration=0.03),
            StrainLeg(d_eps_xx=-0.01, sigma_yy=100.0, duration=0.02)]
    test = TestConfig(legs=legs, n_records=20)
    full = Simulation(small_packing, test).run()
    first = Simulation(small_packing, test)
    first.run(stop_after_step=first.record_steps[13])   # inside the second leg
    assert not first.finished
    first.save(tmp_path / "ck.npz")
    resumed = Simulation.load(tmp_path / "ck.npz").run()
    for name in CURVE_NAMES:
        assert np.array_equal(full[name], resumed[name]), name


def test_chunk_size_does_not_change_results(tiny_packing):
    test = TestConfig(test="pure_shear", strain=0.02, duration=0.02, n_records=4)
    a = run_test(tiny_packing, test)
    p = tiny_packing.copy()
    p.numerics = Numerics(chunk_steps=7)
    b = run_test(p, test)
    for name in CURVE_NAMES:
        assert np.array_equal(a[name], b[name]), name


def test_mixed_control_and_cycle(small_packing):
    """x strain-controlled while y holds sigma_yy = p0 (stress control), then
    a load-unload cycle in pure shear returns the box to its start."""
    p0 = 100.0
    mixed = run_test(small_packing, TestConfig(
        legs=[StrainLeg(d_eps_xx=0.005, sigma_yy=p0, duration=0.2)], n_records=10))
    assert mixed["eps_xx"][-1] == pytest.approx(0.005, rel=1e-12)
    assert mixed["sigma_yy"][-1] == pytest.approx(p0, rel=0.03)
    assert mixed["eps_yy"][-1] < 0  # the free axis extends under lateral compression
    cycle = run_test(small_packing, TestConfig(
        legs=[StrainLeg(d_eps_xx=0.01, d_eps_yy=-0.01, duration=0.02),
              StrainLeg(d_eps_xx=-0.01, d_eps_yy=0.01, duration=0.02)], n_records=8))
    assert abs(cycle["gamma"][-1]) < 1e-15
    assert cycle["gamma"].max() == pytest.approx(0.01, rel=1e-12)


def test_isotropic_compression_raises_pressure(small_packing):
    c = run_test(small_packing, TestConfig(test="isotropic", strain=0.004, duration=0.1, n_records=10))
    assert np.all(np.diff(c["sigma_v"]) > 0)
    np.testing.assert_allclose(c["eps_xx"], c["eps_yy"], rtol=0, atol=1e-15)
    slope = np.polyfit(c["eps_v"], c["sigma_v"], 1)[0]  # = 2B
    # order of magnitude of the contact stiffness tensor's bulk modulus (2 B_c)
    assert 0.3 < slope / (2 * c["B_c"][0]) < 1.2


def test_shear_of_lammps_packing_matches_lammps(tmp_path):
    """Golden file from another code: the LAMMPS anchor's packed state
    (the ``packed.dump`` that ``tests/benchmarks/lammps/pack.in`` writes, kept gzipped in ``golden/`` with the
    LAMMPS thermo rows, so that it runs on any clone), sheared at true strain
    rate 0.2/s with LAMMPS's dt = 1.3e-5 s.

    Rows 0 and 5000: sigma_xx, sigma_yy, sigma_xy and sigma_v to 1e-3 of p
    (0.1 N/m; measured differences at most 0.011 N/m), Lx to 1e-7, the
    coordination to 0.011.  Row 10000: round-off differences grow chaotically
    (our own runs differing only in the round-off of L(t) part by 0.03 N/m
    within 10000 steps), so the stresses are compared to 5e-3 of p (0.5 N/m;
    measured against LAMMPS: sigma_xx 0.10, sigma_yy 0.22, sigma_xy 0.11,
    sigma_v 0.06 N/m) and the coordination to 0.02 (measured 0.006)."""
    import gzip
    import json
    import shutil
    from pathlib import Path

    from solver.bench import packing_from_lammps_dump

    golden = Path(__file__).parent / "golden"
    dump = tmp_path / "packed.dump"
    with gzip.open(golden / "lammps_packed.dump.gz", "rb") as packed, open(dump, "wb") as out:
        shutil.copyfileobj(packed, out)
    rows = {int(r["Step"]) - 300000: r for r in json.loads((golden / "lammps_shear_thermo.json").read_text())["rows"]}
    p = packing_from_lammps_dump(dump)
    p.numerics = Numerics(dt=1.3e-5)
    T = 10000 * 1.3e-5
    c = run_test(p, TestConfig(legs=[StrainLeg(d_eps_xx=0.2 * T, d_eps_yy=-0.2 * T, duration=T,
                                               profile="linear")], n_records=2))
    for k, step in enumerate((0, 5000, 10000)):
        ref = rows[step]
        stress_tol, z_tol = (1e-3 * 100, 0.011) if step <= 5000 else (5e-3 * 100, 0.02)
        assert c["sigma_xx"][k] == pytest.approx(ref["v_pxx"], abs=stress_tol), step
        assert c["sigma_yy"][k] == pytest.approx(ref["v_pyy"], abs=stress_tol), step
        assert c["sigma_xy"][k] == pytest.approx(ref["v_pxy"], abs=stress_tol), step
        assert c["sigma_v"][k] == pytest.approx(ref["v_P"], abs=stress_tol), step
        assert c["Lx"][k] == pytest.approx(ref["Lx"], rel=1e-7)
        assert c["Ly"][k] == pytest.approx(ref["Ly"], rel=1e-7)
        assert c["coordination"][k] == pytest.approx(ref["c_zavg"], abs=z_tol), step


@pytest.mark.parametrize("p0", [1.0, 1000.0])
def test_preparation_succeeds_at_the_ends_of_the_pressure_range(p0):
    """p0/k from 1e-4 to 0.1 with the default material: the capped
    box rate keeps the gas from being rammed into blow-up overlaps at
    1000 N/m (uncapped it fails within a few hundred steps), and the
    prepared state is at p0, isotropic and at rest."""
    from solver.measure import measure

    packing = prepare(PrepareConfig(n_particles=150, seed=1, p0=p0))
    d = packing.provenance["diagnostics"]
    assert d["pressure_error"] <= 1e-3 and d["kinetic_ratio"] <= 1e-6
    values = measure(packing.state, packing.material, (packing.state.Lx, packing.state.Ly), 0.0)
    assert values["sigma_v"] == pytest.approx(p0, rel=1e-3)
    assert values["max_overlap"] < packing.numerics.max_overlap
    # denser with pressure: near random close packing at 1 N/m, overlapping at 1000
    assert (0.82 < d["packing_fraction"] < 0.86) if p0 == 1.0 else (d["packing_fraction"] > 0.98)


def test_uncapped_compression_of_the_gas_at_high_pressure_blows_up():
    """The regression the rate cap fixes: without it the box collapses onto
    the gas faster than the contacts push back."""
    with pytest.raises(SimulationError, match="overlap"):
        prepare(PrepareConfig(n_particles=150, seed=1, p0=1000.0, max_strain_rate=0.0))


def test_box_dynamics_of_the_preparation_do_not_depend_on_n(small_packing):
    """The regression the N-independent default box mass fixes: m_L was 1e-3
    of the total particle mass, so the preparation's box got heavier with N
    (underdamped from a few thousand disks on, its ring-down time growing as
    N) and the preparation's step count grew with N.  Tiled 3 x 3 and 6 x 6,
    one packing is the same periodic system (both above 1000 disks); under
    the preparation's box (``preparation_control``: p0 raised by 10 %, a
    step the box must follow) both boxes must strain alike, L(t)/L(0) equal
    to round-off (with the former default they differed by a quarter of the
    strain: the 4x heavier box overshoots)."""
    from solver.config import PrepareConfig
    from solver.protocols import preparation_control, tile
    from solver.kernels import Kernel

    config = PrepareConfig(p0=110.0)
    strains = []
    for reps in (3, 6):
        packing = tile(small_packing, reps, reps)
        state = packing.state
        kernel = Kernel(state, packing.material, packing.numerics)
        control = preparation_control(config, 1.0 / state.invm)
        L0 = state.Lx
        eps = []
        for _ in range(30):
            kernel.advance(50, control)
            eps.append(-np.log(state.Lx / L0))
        strains.append(np.array(eps))
    small, large = strains
    assert small[-1] > 1e-4  # the box followed the raised target
    assert np.abs(small - large).max() <= 1e-9 * np.abs(small).max()


def test_preparation_reports_every_check_and_stops_at_the_first_that_holds():
    """``on_check`` sees each check's step and the values the tolerances are
    checked on; the preparation ends at the first check where both hold, and
    watching it changes nothing."""
    cfg = PrepareConfig(n_particles=100, seed=11)
    rows = []
    watched, plain = prepare(cfg, on_check=rows.append), prepare(cfg)
    assert np.array_equal(watched.state.pos, plain.state.pos)
    d = watched.provenance["diagnostics"]
    assert [r["step"] for r in rows] == list(range(cfg.check_every, d["steps"] + 1, cfg.check_every))
    holds = [r["pressure_error"] <= cfg.pressure_rtol and r["kinetic_ratio"] <= cfg.kinetic_rtol for r in rows]
    assert holds[-1] and not any(holds[:-1])
    for key in ("sigma_xx", "sigma_yy", "pressure_error", "kinetic_ratio"):
        assert rows[-1][key] == d[key], key
    assert rows[-1]["pressure"] == pytest.approx(0.5 * (rows[-1]["sigma_xx"] + rows[-1]["sigma_yy"]))


def test_preparation_time_step_is_the_preparations_only(small_packing):
    """``dt_divisor``: the preparation steps at t_c/10, the packing keeps the
    config's numerics (t_c/50) for the tests that follow; the tolerances hold
    and the stress, measured again, is p0; about a fifth of the steps of the
    same gas at t_c/50 (``small_packing``: 200 disks, seed 7)."""
    from pydantic import ValidationError
    from solver.config import contact_time

    cfg = PrepareConfig(n_particles=200, seed=7, dt_divisor=10.0)
    packing = prepare(cfg)
    d = packing.provenance["diagnostics"]
    assert packing.numerics == cfg.numerics and packing.numerics.dt_divisor == 50.0
    assert d["time"] == pytest.approx(d["steps"] * contact_time(cfg.material) / 10.0, rel=1e-12)
    assert d["pressure_error"] <= cfg.pressure_rtol and d["kinetic_ratio"] <= cfg.kinetic_rtol
    c = run_test(packing, TestConfig(test="isotropic", strain=1e-9, duration=1e-4, n_records=1))
    assert c["sigma_v"][0] == pytest.approx(cfg.p0, rel=2 * cfg.pressure_rtol)
    assert d["steps"] < 0.5 * small_packing.provenance["diagnostics"]["steps"]
    with pytest.raises(ValidationError, match="dt_divisor"):
        PrepareConfig(dt_divisor=5.0)
