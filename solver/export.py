"""ParaView export of packing snapshots through pyevtk (no hand-written XML).

For each snapshot k, ``write_vtk`` writes
* ``{prefix}_particles_{k:04d}.vtu``: particles as points with point data
  ``radius`` [m], ``pressure`` [N/m] (particle stress trace / 2),
  ``contacts``, ``rattler`` (0/1), ``id`` and ``omega`` [rad/s];
* ``{prefix}_contacts_{k:04d}.vtu``: contacts as line cells from particle i
  to the periodic image of j in contact (x_i - l), so a contact that crosses
  the boundary is drawn with its true length (its far end lies outside the
  box), with cell data ``force`` [N] (normal), ``force_t`` [N]
  (tangential), ``force_total`` [N] (magnitude of the full force, for force
  chains), ``sliding`` (0/1, at the Coulomb limit), ``overlap`` [m];
and one ``{prefix}.pvd`` series per kind with the strain as time value
(``gamma`` for pure shear, ``eps_v`` otherwise, chosen by the caller).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["write_vtk"]


def write_vtk(snapshots: list[dict], out_dir, prefix: str = "packing", time_key: str = "gamma") -> dict:
    """Write the snapshots as VTK files and .pvd series; returns the paths.

    Parameters
    ----------
    snapshots : list of dict
        as recorded by ``Simulation`` (``solver.measure.measure_with_snapshot``).
    out_dir : path
    prefix : str
    time_key : "gamma" or "eps_v"
        snapshot value used as the time of the ParaView series.
    """
    # deferred: pyevtk (about 0.5 s) only for those who write ParaView files
    from pyevtk.hl import linesToVTK, pointsToVTK
    from pyevtk.vtk import VtkGroup

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    particles = VtkGroup(str(out / f"{prefix}_particles"))
    contacts = VtkGroup(str(out / f"{prefix}_contacts"))
    written = {"particles": [], "contacts": []}
    for k, snap in enumerate(snapshots):
        pos = np.asarray(snap["pos"], dtype=np.float64)
        n = pos.shape[0]
        x = np.ascontiguousarray(pos[:, 0])
        y = np.ascontiguousarray(pos[:, 1])
        z = np.zeros(n)
        point_data = {
            "radius": np.ascontiguousarray(snap["radius"], dtype=np.float64),
            "pressure": np.ascontiguousarray(snap["pressure"], dtype=np.float64),
            "contacts": np.ascontiguousarray(snap["contacts_per_particle"], dtype=np.float64),
            "rattler": np.ascontiguousarray(snap["rattler"], dtype=np.float64),
            "id": np.arange(n, dtype=np.float64),
            "omega": np.ascontiguousarray(snap.get("omega", np.zeros(n)), dtype=np.float64),
        }
        path = pointsToVTK(str(out / f"{prefix}_particles_{k:04d}"), x, y, z, data=point_data)
        particles.addFile(filepath=path, sim_time=float(snap[time_key]))
        written["particles"].append(path)
        ci = np.asarray(snap["contact_i"], dtype=np.int64)
        branch = np.asarray(snap["branch"], dtype=np.float64).reshape(-1, 2)
        m = ci.size
        start = pos[ci]
        end = start - branch
        lx = np.empty(2 * m)
        ly = np.empty(2 * m)
        lx[0::2], lx[1::2] = start[:, 0], end[:, 0]
        ly[0::2], ly[1::2] = start[:, 1], end[:, 1]
        force = np.asarray(snap["force"], dtype=np.float64)
        force_t = np.asarray(snap.get("force_t", np.zeros(m)), dtype=np.float64)
        cell_data = {
            "force": np.ascontiguousarray(force),
            "overlap": np.ascontiguousarray(snap["overlap"], dtype=np.float64),
            "force_t": np.ascontiguousarray(force_t),
            "force_total": np.ascontiguousarray(np.hypot(force, force_t)),
            "sliding": np.ascontiguousarray(snap.get("sliding", np.zeros(m)), dtype=np.float64),
        }
        if m:
            path = linesToVTK(str(out / f"{prefix}_contacts_{k:04d}"), lx, ly, np.zeros(2 * m), cellData=cell_data)
            contacts.addFile(filepath=path, sim_time=float(snap[time_key]))
            written["contacts"].append(path)
    particles.save()
    contacts.save()
    written["pvd"] = [str(out / f"{prefix}_particles.pvd"), str(out / f"{prefix}_contacts.pvd")]
    return written
