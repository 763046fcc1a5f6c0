"""Snapshots agree with the recorded curves; VTK export opens in VTK."""
import json
import subprocess
import sys

import numpy as np
import pytest

import oracles
from solver.config import TestConfig
from solver.export import write_vtk
from solver.protocols import run_test
from solver.simulation import Simulation


@pytest.fixture(scope="module")
def sheared(small_packing):
    test = TestConfig(test="pure_shear", strain=0.03, duration=0.03, n_records=12, snapshots=4)
    return run_test(small_packing, test, return_snapshots=True)


def test_snapshot_contacts_reproduce_recorded_stress(sheared):
    curves, snaps = sheared
    assert [s["record"] for s in snaps] == [0, 4, 8, 12]
    for snap in snaps:
        k = snap["record"]
        V = snap["Lx"] * snap["Ly"]
        l = snap["branch"]
        dist = np.hypot(l[:, 0], l[:, 1])
        fx = snap["force"] * l[:, 0] / dist
        fy = snap["force"] * l[:, 1] / dist
        for name, value in (("sigma_xx", np.sum(fx * l[:, 0]) / V), ("sigma_yy", np.sum(fy * l[:, 1]) / V),
                            ("sigma_xy", np.sum(fx * l[:, 1]) / V)):
            assert value == pytest.approx(curves[name][k], rel=1e-12, abs=1e-12 * curves["sigma_v"][k]), name
        # the geometry is consistent: overlap = r_i + r_j - |l|, contacts from positions
        r = snap["radius"]
        np.testing.assert_allclose(snap["overlap"], r[snap["contact_i"]] + r[snap["contact_j"]] - dist, atol=1e-15)
        d = snap["pos"][snap["contact_i"]] - snap["pos"][snap["contact_j"]]
        d -= np.round(d / [snap["Lx"], snap["Ly"]]) * [snap["Lx"], snap["Ly"]]
        np.testing.assert_allclose(d, l, atol=1e-12)
        assert snap["contacts_per_particle"].sum() == 2 * len(snap["force"])
        assert 2 * len(snap["force"]) / len(r) == pytest.approx(curves["coordination"][k])
        # particle pressures add up to the total: sum V_p p_p = (1/2) sum_c f (r_i + r_j)
        # = V sigma_v + (1/2) sum_c f delta, since |l| = r_i + r_j - delta
        Vp = np.pi * r**2
        assert np.sum(Vp * snap["pressure"]) == pytest.approx(
            V * curves["sigma_v"][k] + 0.5 * np.sum(snap["force"] * snap["overlap"]), rel=1e-12)
        assert np.all(snap["pressure"][snap["rattler"] & (snap["contacts_per_particle"] == 0)] == 0)


TENSOR_CURVES = ("C1111", "C2222", "C1122", "B_c", "G_c", "A_c", "A_over_2B")


def test_snapshot_contacts_reproduce_recorded_stiffness_fabric_and_rattlers(sheared, small_packing):
    """Numpy oracles from the snapshot's contacts
    (tests/solver/oracles.py) for the stiffness tensor, B_c, G_c, A_c,
    A/(2B), the fabric tensor, the rattler mask and the non-rattler
    coordination, against the kernel's recorded values."""
    curves, snaps = sheared
    k = small_packing.material.k
    n = len(small_packing.state.radius)
    for snap in snaps:
        r = snap["record"]
        stiffness = oracles.stiffness_from_contacts(snap, k)
        C = stiffness["tensor"]
        # the minor and major symmetries of a sum of n n n n
        # (numpy's sums of n n n n round by up to ~1e-16 of the tensor's scale: an element
        # near zero, e.g. C1112, is held to that scale, not to its own size)
        for perm in ("jikl", "ijlk", "klij", "ikjl"):
            np.testing.assert_allclose(np.einsum(f"ijkl->{perm}", C), C, rtol=0, atol=1e-14 * np.abs(C).max())
        for name in TENSOR_CURVES:
            assert stiffness[name] == pytest.approx(curves[name][r], rel=1e-12, abs=1e-14), (name, r)
        fabric = oracles.fabric_from_contacts(snap)
        assert fabric["F_xy"] == fabric["F_yx"]
        for name in ("F_xx", "F_yy", "F_xy"):
            assert fabric[name] == pytest.approx(curves[name][r], rel=1e-12, abs=1e-14 * curves["F_xx"][r]), (name, r)
        rattler = oracles.rattlers_from_contacts(n, snap["contact_i"], snap["contact_j"])
        np.testing.assert_array_equal(snap["rattler"], rattler)
        assert 0 < rattler.sum() < n  # the comparison has rattlers to find
        assert oracles.coordination_nonrattler_from_contacts(n, snap["contact_i"], snap["contact_j"]) == \
            pytest.approx(curves["coordination_nonrattler"][r], rel=1e-14)
    # pure shear makes the stiffness and the fabric anisotropic: the oracles see it too
    first, last = (oracles.stiffness_from_contacts(s, k)["A_over_2B"] for s in (snaps[0], snaps[-1]))
    assert abs(last) > abs(first)


def test_rattler_oracle_peels_chains_to_the_core():
    """A cluster hanging off a 3-core by one contact: peeling must remove
    the whole cluster, one particle exposing the next (the iterative rule),
    and agree with the solver's ``nonrattler_mask``."""
    from solver.measure import nonrattler_mask

    # a 4-clique (every particle 3 contacts: the core), a cluster 4-5-6-7
    # attached to particle 0 by the contact 0-4, and particle 8 with no contact
    edges = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3), (0, 4), (4, 5), (5, 6), (6, 7), (7, 5), (4, 6)]
    ci, cj = (np.array(side) for side in zip(*edges))
    rattler = oracles.rattlers_from_contacts(9, ci, cj)
    # 4, 5 and 6 have 3 contacts each, but 7 has 2: 7 goes, then 5 and 6 fall below 3, then 4
    np.testing.assert_array_equal(rattler, [False] * 4 + [True] * 5)
    mask, n_contacts = nonrattler_mask(9, ci, cj)
    np.testing.assert_array_equal(mask, ~rattler)
    assert n_contacts == 6
    assert oracles.coordination_nonrattler_from_contacts(9, ci, cj) == 2.0 * 6 / 4


def test_snapshots_survive_checkpoint(small_packing, tmp_path):
    test = TestConfig(test="pure_shear", strain=0.02, duration=0.02, n_records=6, snapshots=3)
    full = Simulation(small_packing, test)
    full.run()
    part = Simulation(small_packing, test)
    part.run(stop_after_step=part.record_steps[4])
    part.save(tmp_path / "ck.npz")
    resumed = Simulation.load(tmp_path / "ck.npz")
    resumed.run()
    assert len(resumed.snapshots) == 3
    for a, b in zip(full.snapshots, resumed.snapshots):
        for key in ("pos", "force", "branch", "contact_i"):
            assert np.array_equal(np.asarray(a[key]), np.asarray(b[key])), key


def read_vtu(path):
    import vtk

    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    return reader.GetOutput()


def test_vtk_files_open_with_vtk_and_carry_counts(sheared, tmp_path):
    pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    curves, snaps = sheared
    files = write_vtk(snaps, tmp_path, prefix="shear")
    assert len(files["particles"]) == 4 and len(files["contacts"]) == 4
    for snap, pfile, cfile in zip(snaps, files["particles"], files["contacts"]):
        grid = read_vtu(pfile)
        assert grid.GetNumberOfPoints() == len(snap["radius"])
        np.testing.assert_allclose(vtk_to_numpy(grid.GetPointData().GetArray("radius")), snap["radius"])
        np.testing.assert_allclose(vtk_to_numpy(grid.GetPointData().GetArray("pressure")), snap["pressure"])
        lines = read_vtu(cfile)
        assert lines.GetNumberOfCells() == len(snap["force"])
        np.testing.assert_allclose(vtk_to_numpy(lines.GetCellData().GetArray("force")), snap["force"])
        # each line spans the contact's branch vector (periodic image drawn whole)
        pts = vtk_to_numpy(lines.GetPoints().GetData())
        np.testing.assert_allclose(pts[0::2, :2] - pts[1::2, :2], snap["branch"], atol=1e-12)
    import xml.etree.ElementTree as ET
    from pathlib import Path

    datasets = ET.parse(files["pvd"][0]).getroot().iter("DataSet")
    entries = [(float(d.get("timestep")), d.get("file")) for d in datasets]
    np.testing.assert_allclose([t for t, _ in entries], [s["gamma"] for s in snaps])
    assert all((Path(files["pvd"][0]).parent / f).is_file() or Path(f).is_file() for _, f in entries)


def test_cli_snapshots_and_vtk(small_packing, tmp_path):
    pack = small_packing.save(tmp_path / "p.npz")
    out = tmp_path / "run.json"
    r = subprocess.run([sys.executable, "-m", "solver", "run", "--packing", str(pack), "--test", "pure_shear",
                        "--strain", "0.01", "--duration", "0.01", "--records", "4", "--snapshots", "2",
                        "--vtk", str(tmp_path / "vtk"), "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert len(doc["snapshots"]) == 2 and len(doc["snapshots"][1]["pos"]) == 200
    assert (tmp_path / "vtk" / "packing_particles.pvd").is_file()
    assert len(list((tmp_path / "vtk").glob("packing_contacts_*.vtu"))) == 2
