"""A timed shear that runs in chunks on request: the worker of the paired
benchmarks (``harness.PairedShear``).  Run with the tree to time on
PYTHONPATH and in its directory:

    python chunk_worker.py DUMP MU STEPS [TILES]

shears the packed state of DUMP (``biaxdem bench``'s workload: pure shear at
true strain rate 0.2/s over STEPS steps, one thread, material
``Material(mu=MU)``), or its TILES x TILES periodic tiling (``protocols.tile``,
as ``biaxdem bench --particles`` builds the large packings); then reads a step count K per line of stdin, advances
K steps and prints the wall seconds of those steps.  At STEPS steps the shear
starts again from the packed state (outside the timing), so every chunk is a
part of the same STEPS-step workload.  An empty line or 0 ends it.
"""
import sys
import time

from solver import _core
from solver.bench import packing_from_lammps_dump
from solver.config import Material
from solver.protocols import tile
from workload import pure_shear  # the tree's own, or the same built for an older tree


def main(dump: str, mu: float, steps: int, tiles: int = 1) -> None:
    _core.set_num_threads(1)
    start = packing_from_lammps_dump(dump)
    start.material = Material(mu=mu)
    if tiles > 1:
        start = tile(start, tiles, tiles)

    def fresh():
        kernel, control = pure_shear(start.copy(), steps)
        kernel.advance(1, control)  # list build and first forces, as biaxdem bench leaves them out
        return kernel, control, 1

    kernel, control, done = fresh()
    print("ready", kernel.state.n, flush=True)
    for line in sys.stdin:
        k = int(line.strip() or 0)
        if k <= 0:
            break
        if done + k > steps:
            kernel, control, done = fresh()
        t = time.perf_counter()
        kernel.advance(k, control)
        wall = time.perf_counter() - t
        done += k
        print(f"{wall:.9f}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]) if len(sys.argv) > 4 else 1)
