"""The kernel's performance workload: pure shear of the paper's dense state.

``run_bench`` prepares (or loads) a packing at p0 = 100 N/m and times
``steps`` steps of pure shear at a constant true strain rate (each axis
+-rate, constant area: the LAMMPS ``fix deform ... trate`` workload of
tests/benchmarks/lammps/shear.in) on one thread (``threads``), excluding
measurement.
"""
from __future__ import annotations

import math
import time

import numpy as np

from .config import Material, Numerics, PrepareConfig
from .kernels import BoxControl, Kernel
from .protocols import prepare, tile
from .state import I_REBUILDS, Packing, State, load_packing

__all__ = ["run_bench", "dense_packing", "packing_from_lammps_dump", "pure_shear"]


def dense_packing(particles: int, seed: int = 0):
    """A packing at p0 = 100 N/m with ``particles`` disks.

    Above 1000 particles, a 1000-disk packing is tiled periodically (a square
    number of copies), which keeps the state dense and at the same pressure
    without paying a long preparation.
    """
    reps = int(round(math.sqrt(particles / 1000)))
    if reps >= 2 and 1000 * reps * reps == particles:
        base = 1000
    else:
        reps, base = 1, particles
    packing = prepare(PrepareConfig(n_particles=base, seed=seed))
    return tile(packing, reps, reps) if reps > 1 else packing


def packing_from_lammps_dump(path, material=None):
    """The packed state of tests/benchmarks/lammps (``write_dump ... id radius
    mass x y vx vy``) as a Packing, so that both codes shear the same state."""
    lines = open(path).read().split("\n")
    b = lines.index(next(line for line in lines if line.startswith("ITEM: BOX BOUNDS")))
    (xlo, xhi), (ylo, yhi) = (map(float, lines[b + k].split()[:2]) for k in (1, 2))
    h = lines.index(next(line for line in lines if line.startswith("ITEM: ATOMS")))
    cols = lines[h].split()[2:]
    rows = np.array([[float(v) for v in line.split()] for line in lines[h + 1:] if line.strip()])
    col = {name: rows[:, k] for k, name in enumerate(cols)}
    order = np.argsort(col["id"])
    pos = np.column_stack([col["x"] - xlo, col["y"] - ylo])[order]
    vel = np.column_stack([col["vx"], col["vy"]])[order]
    state = State.new(pos, col["radius"][order], col["mass"][order], xhi - xlo, yhi - ylo, velocities=vel)
    return Packing(state, material or Material(), Numerics(), {"kind": "lammps-dump", "file": str(path)})


def run_bench(particles: int = 1000, steps: int = 50000, rate: float = 0.2, seed: int = 0,
              packing_path=None, material=None, threads: int | None = 1) -> dict:
    """Time pure shear; returns figures including ``particle_steps_per_s``.

    ``material`` (e.g. ``Material(mu=0.5)``) replaces the packing's for the
    timed shear: the packing is prepared frictionless, the shear is timed
    with that material's friction (the LAMMPS ``MU=0.5`` variant).

    ``threads``: OpenMP threads of the walk of a large packing (from
    ``PARALLEL_MIN_PARTICLES`` on), 1 by default; None keeps the OpenMP
    default (all cores).  A per-core figure must not depend on what the other
    cores do: with two threads and the other core busy, every parallel region
    of a step waits for the thread the scheduler parked.
    """
    from . import _core

    before = _core.max_threads()
    if threads is not None:
        _core.set_num_threads(threads)
    try:
        result = _timed_shear(particles, steps, rate, seed, packing_path, material)
        result["threads"] = _core.max_threads()
        return result
    finally:
        _core.set_num_threads(before)


def pure_shear(packing, steps: int, rate: float = 0.2):
    """The benchmark workload on ``packing``: a kernel (its list invalidated) and
    the box control of a pure shear at true strain rate ``rate`` [1/s] on each
    axis (x contracts, y extends, the area kept: LAMMPS' ``x trate -rate y trate
    rate``) over ``steps`` steps from the packing's current step.  Returns
    (kernel, control)."""
    state = packing.state
    kernel = Kernel(state, packing.material, packing.numerics)
    kernel.invalidate()
    T = steps * kernel.dt
    t0 = state.step * kernel.dt
    control = BoxControl()
    control.strain(0, state.Lx, 0.0, rate * T, t0, T, "linear")
    control.strain(1, state.Ly, 0.0, -rate * T, t0, T, "linear")
    return kernel, control


def _timed_shear(particles, steps, rate, seed, packing_path, material) -> dict:
    if packing_path and str(packing_path).endswith(".dump"):
        packing = packing_from_lammps_dump(packing_path)
    elif packing_path:
        packing = load_packing(packing_path)
    else:
        packing = dense_packing(particles, seed)
    if material is not None:
        packing.material = material
    state = packing.state
    kernel, control = pure_shear(packing, steps, rate)
    dt = kernel.dt
    T = steps * dt
    kernel.advance(1, control)  # list build and first forces outside the timing
    rebuilds0 = int(state.count[I_REBUILDS])
    t = time.perf_counter()
    kernel.advance(steps - 1, control)
    wall = time.perf_counter() - t
    n = state.n
    return {
        "particles": n,
        "steps": steps - 1,
        "wall_seconds": wall,
        "particle_steps_per_s": n * (steps - 1) / wall,
        "ns_per_particle_step": 1e9 * wall / (n * (steps - 1)),
        "us_per_step": 1e6 * wall / (steps - 1),
        "rebuilds": int(state.count[I_REBUILDS]) - rebuilds0,
        "pairs": state.npairs,
        "dt": dt,
        "true_strain": rate * T,
        "mu": packing.material.mu,
    }
