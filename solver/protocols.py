"""Protocols: preparation under stress control (docs/physics.md section 4.2)
and strain-controlled element tests (section 4.3).  They drive the box; the kernel moves
the particles.
"""
from __future__ import annotations

import math
import time as _time
from typing import Callable, Optional

import numpy as np

from . import __version__
from .config import Material, PrepareConfig, TestConfig, default_box_mass
from .errors import Cancelled, SimulationError
from .kernels import BoxControl, Kernel, contact_sums
from .measure import measure_with_snapshot
from .simulation import Simulation
from ._core import C_MASS, S_ELASTIC, S_FX_LX, S_FY_LY
from .state import B_LXDOT, B_LYDOT, Packing, State

__all__ = ["random_gas", "prepare", "preparation_control", "run_test", "tile"]


def random_gas(n: int, material: Material, packing_fraction: float, rng: np.random.Generator,
               min_length: float = 0.0):
    """Overlap-free random disks in a square periodic box.

    Radii uniform in [r_min, r_max]; random sequential addition, largest
    first, on a cell grid of size 2 r_max (each trial checks the 3x3 cells).
    The box is at least ``min_length`` wide.

    Returns
    -------
    pos : ndarray, shape (n, 2) [m]; radius : ndarray, shape (n,) [m]; L : float [m]
    """
    radius = rng.uniform(material.r_min, material.r_max, size=n)
    L = math.sqrt(math.pi * np.sum(radius**2) / packing_fraction)
    L = max(L, min_length)
    ncell = max(1, int(L / (2 * material.r_max)))
    cell = L / ncell
    grid: dict[tuple[int, int], list[int]] = {}
    pos = np.zeros((n, 2))
    for i in np.argsort(-radius, kind="stable"):
        r = radius[i]
        for _ in range(100_000):
            x, y = rng.uniform(0.0, L, size=2)
            cx, cy = int(x / cell) % ncell, int(y / cell) % ncell
            ok = True
            for ox in (-1, 0, 1):
                for oy in (-1, 0, 1):
                    for j in grid.get(((cx + ox) % ncell, (cy + oy) % ncell), ()):
                        dx = x - pos[j, 0]
                        dy = y - pos[j, 1]
                        dx -= L * round(dx / L)
                        dy -= L * round(dy / L)
                        if dx * dx + dy * dy < (r + radius[j]) ** 2:
                            ok = False
                            break
                    if not ok:
                        break
                if not ok:
                    break
            if ok:
                pos[i] = (x, y)
                grid.setdefault((cx, cy), []).append(int(i))
                break
        else:
            raise SimulationError(
                f"could not place particle {i} in the random gas: lower "
                f"prepare.gas_packing_fraction (now {packing_fraction})")
    return pos, radius, L


def preparation_control(config: PrepareConfig, mass: np.ndarray) -> BoxControl:
    """The preparation's box for particles of masses ``mass`` [kg], shape (n,):
    both axes stress-controlled at p0 (eqs. 7-8) with ``config.box_mass`` or
    ``default_box_mass`` (independent of n above 1000 disks), gamma_L and the
    rate cap."""
    box_mass = config.box_mass if config.box_mass is not None else default_box_mass(mass.sum(), mass.shape[0])
    control = BoxControl()
    for axis in (0, 1):
        control.stress(axis, config.p0, box_mass, config.gamma_L, config.max_strain_rate)
    return control


def prepare(config: PrepareConfig = PrepareConfig(),
            progress: Optional[Callable[[float], None]] = None,
            cancel: Optional[Callable[[], bool]] = None,
            on_check: Optional[Callable[[dict], None]] = None) -> Packing:
    """Prepare an isotropic packing at pressure p0.

    A seeded random gas is compressed by the box dynamics of eqs. 7-8 on both
    axes (target p0, box mass m_L, damping gamma_L) with particle and
    background damping, until the tolerances of ``PrepareConfig`` hold at a
    check; the box velocity is then zeroed.  The steps are of
    ``config.preparation_numerics()``; the packing keeps ``config.numerics``.
    Progress is reported as the fraction of ``max_time`` used (an upper
    bound).  ``on_check``, if given, receives at every check a dict of
    ``step`` and the values the tolerances are checked on (``sigma_xx``,
    ``sigma_yy``, ``pressure``, ``pressure_error``, ``isotropy_error``,
    ``kinetic_ratio``): the convergence history, e.g. of a large preparation.

    Returns
    -------
    Packing
        whose provenance records the config, seed, version, steps and the
        final pressure, isotropy and kinetic-energy ratios.
    """
    m = config.material
    rng = np.random.default_rng(config.seed)
    # the neighbour search needs a box of at least two list cutoffs (10 % margin)
    cutoff = 2.0 * m.r_max + config.numerics.skin * m.d_mean
    pos, radius, L = random_gas(config.n_particles, m, config.gas_packing_fraction, rng,
                                min_length=2.2 * cutoff)
    mass = m.rho * math.pi * radius**2
    vel = rng.normal(0.0, config.initial_speed / math.sqrt(2.0), size=pos.shape) if config.initial_speed else None
    state = State.new(pos, radius, mass, L, L, velocities=vel)
    kernel = Kernel(state, m, config.preparation_numerics())
    control = preparation_control(config, mass)
    box_mass = float(control.rows[0, C_MASS])
    max_steps = int(math.ceil(config.max_time / kernel.dt))
    p0 = config.p0
    wall = _time.perf_counter()
    diag = {}
    while True:
        kernel.advance(config.check_every, control)
        cs = contact_sums(state, m, with_contacts=False)
        V = state.Lx * state.Ly
        sxx, syy = cs.sums[S_FX_LX] / V, cs.sums[S_FY_LY] / V
        e_el = cs.sums[S_ELASTIC]
        e_kin = 0.5 * float(np.sum(state.mass[:, None] * state.vel**2))
        diag = {
            "sigma_xx": sxx, "sigma_yy": syy, "pressure": 0.5 * (sxx + syy),
            "pressure_error": max(abs(sxx - p0), abs(syy - p0)) / p0,
            "isotropy_error": abs(sxx - syy) / p0,
            "kinetic_ratio": e_kin / e_el if e_el > 0 else math.inf,
        }
        if on_check is not None:
            on_check(dict(diag, step=state.step))
        if diag["pressure_error"] <= config.pressure_rtol and diag["kinetic_ratio"] <= config.kinetic_rtol:
            break
        if state.step >= max_steps:
            raise SimulationError(
                f"preparation did not converge within prepare.max_time = {config.max_time} s "
                f"({state.step} steps): pressure error {diag['pressure_error']:.3g} "
                f"(tolerance {config.pressure_rtol}), kinetic/elastic energy "
                f"{diag['kinetic_ratio']:.3g} (tolerance {config.kinetic_rtol}); raise max_time, "
                "loosen the tolerances or raise the damping", step=state.step)
        if progress is not None:
            progress(min(1.0, state.step / max_steps))
        if cancel is not None and cancel():
            raise Cancelled(f"preparation cancelled at step {state.step}")
    state.box[B_LXDOT] = 0.0
    state.box[B_LYDOT] = 0.0
    # the prepared state's contact network (for studies: coordination against p0)
    values, snap = measure_with_snapshot(state, m, (state.Lx, state.Ly), 0.0, snapshot=True)
    diag.update({
        "steps": state.step, "time": state.step * kernel.dt,
        "coordination": values["coordination"], "coordination_nonrattler": values["coordination_nonrattler"],
        "rattler_fraction": float(np.mean(snap["rattler"])),
        "packing_fraction": float(math.pi * np.sum(radius**2) / (state.Lx * state.Ly)),
        "box_mass": box_mass, "wall_seconds": _time.perf_counter() - wall,
    })
    provenance = {
        "kind": "packing",
        "biaxdem_version": __version__,
        "seed": config.seed,
        "prepare": config.model_dump(mode="json"),
        "diagnostics": diag,
    }
    return Packing(state, m, config.numerics, provenance)


def run_test(packing: Packing, test: TestConfig = TestConfig(),
             progress: Optional[Callable[[float], None]] = None,
             cancel: Optional[Callable[[], bool]] = None,
             return_snapshots: bool = False):
    """Run a strain-controlled test (or any strain path) from ``packing``.

    Returns
    -------
    curves : dict
        curves keyed by ``CURVE_NAMES`` (float64 arrays of n_records + 1
        points, the first at the start of the test).
    snapshots : list of dict, only if ``return_snapshots``
        ``test.snapshots`` packing snapshots (see
        ``solver.measure.measure_with_snapshot``), for ``solver.export.write_vtk``.
    """
    sim = Simulation(packing, test, progress=progress, cancel=cancel)
    curves = sim.run()
    return (curves, sim.snapshots) if return_snapshots else curves


def tile(packing: Packing, nx: int, ny: int) -> Packing:
    """Periodic copies of a packing, ``nx`` by ``ny``: the same dense state
    at the same stress with nx*ny times the particles (for scaling runs)."""
    s = packing.state
    pos = s.wrapped_positions()
    shifts = np.array([(i * s.Lx, j * s.Ly) for j in range(ny) for i in range(nx)])
    big = (pos[None, :, :] + shifts[:, None, :]).reshape(-1, 2)
    reps = nx * ny
    vel = np.tile(s.vel, (reps, 1))
    state = State.new(big, np.tile(s.radius, reps), np.tile(s.mass, reps), s.Lx * nx, s.Ly * ny, velocities=vel)
    prov = dict(packing.provenance, tiled=[nx, ny])
    return Packing(state, packing.material, packing.numerics, prov)
