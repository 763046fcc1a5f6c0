"""Bit fingerprints of the kernel, for A/B checks of a change meant to keep
every result to the bit.  Run with the tree to fingerprint on PYTHONPATH
and in its directory:

    python fingerprint.py DUMP [--scalar]

prints one line per case, ``name hash [hash]``: the first 16 hex digits of a
sha256 over the raw bytes of the arrays named below, after

* ``shear mu0.0`` / ``shear mu0.5``: 4000 steps of ``biaxdem bench``'s
  workload (pure shear at true strain rate 0.2/s of the packed state DUMP,
  ``Material(mu=...)``, one thread), hashing (pos, vel, omega, box, ids) and
  (acc, alpha); the same 4000 steps in eight calls must give the same
  bits ("chunks-equal", else both are printed);
* ``tile mu0.0`` / ``tile mu0.5``: 600 steps of the same shear of its 5 x 5
  tiling (25,000 disks: the walk in parallel particle ranges), 2 threads;
* ``prep300`` / ``prep501``: a stress-controlled preparation from the gas
  (300 disks with ``Material(mu=0.5)`` and 501 with ``mu=0``, the other
  fields of ``PrepareConfig`` at their defaults, seed 0),
  hashing (pos, vel, omega, box), then its step count.

``--scalar`` runs the scalar walks of the same build
(``_core.set_vector_walk(False)``).  ``bench_fingerprint.py`` compares two
trees (or two builds of one tree, e.g. ``BIAXDEM_MARCH=x86-64-v3`` against
the native AVX-512 build) this way.  The hashes depend on the machine's
floating-point unit only through the build (FMA or not): an FMA build and
``BIAXDEM_MARCH=x86-64-v2`` (no FMA) differ by design.
"""
import hashlib
import sys

import numpy as np

from solver import _core
from solver.bench import packing_from_lammps_dump
from solver.config import Material, PrepareConfig
from solver.protocols import prepare, tile
from workload import pure_shear  # the tree's own, or the same built for an older tree


def digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def shear(packing, steps: int, calls: int, threads: int) -> tuple[str, str]:
    _core.set_num_threads(threads)
    state = packing.state
    kernel, control = pure_shear(packing, steps)
    for _ in range(calls):
        kernel.advance(steps // calls, control)
    return (digest(state.pos, state.vel, state.omega, state.box, state.ids),
            digest(state.acc, state.alpha))


def main(dump: str, scalar: bool = False) -> None:
    if scalar:
        _core.set_vector_walk(False)
    start = packing_from_lammps_dump(dump)
    for mu in (0.0, 0.5):
        start.material = Material(mu=mu)
        one = shear(start.copy(), 4000, 1, 1)
        eight = shear(start.copy(), 4000, 8, 1)
        print(f"shear mu{mu}", *one, "chunks-equal" if one == eight else f"chunks-differ {' '.join(eight)}")
        print(f"tile mu{mu}", *shear(tile(start.copy(), 5, 5), 600, 1, 2))
    _core.set_num_threads(1)
    for n, mu in ((300, 0.5), (501, 0.0)):
        state = prepare(PrepareConfig(n_particles=n, material=Material(mu=mu))).state
        print(f"prep{n}", digest(state.pos, state.vel, state.omega, state.box), state.step)
    sys.stdout.flush()


if __name__ == "__main__":
    main(sys.argv[1], "--scalar" in sys.argv[2:])
