"""biaxdem against LAMMPS and against a reference build, on the same core.

The workload of ``tests/benchmarks/lammps``: N = 1000 dense disks at
p0 = 100 N/m (the LAMMPS anchor's packed state, shipped as
tests/solver/golden/lammps_packed.dump.gz), pure shear at true strain rate
0.2/s, 50,000 steps, one thread, pinned with taskset to one core.
Interleaved rounds, so that machine noise hits every column, of

* LAMMPS ``pair granular``, frictionless and ``MU=0.5`` (run.sh);
* biaxdem, this tree, mu = 0 and mu = 0.5 (``biaxdem bench --mu``);
* the same two for the tree of ``BIAXDEM_REF`` (if set, e.g. the kernel
  before a change);

prints the median of REPEATS rounds, the CPU and the machine load, and the
ratios: biaxdem / LAMMPS per core (frictionless and frictional), the cost
of a frictional step over a frictionless one, and this tree / reference.

    BIAXDEM_REF=DIR python -m pytest -m benchmark -s tests/benchmarks/bench_lammps.py
"""
import statistics

import pytest

from harness import (CPU, REPEATS, ROOT, STEPS, biaxdem, cpu_name, lammps, machine_load, packed_dump,
                     reference_tree)

pytestmark = pytest.mark.benchmark


def test_ratios_to_lammps_and_reference(tmp_path):
    dump = packed_dump(tmp_path)
    ref = reference_tree()
    trees = {"biaxdem": ROOT} | ({"reference": ref} if ref else {})
    rates: dict[str, list[float]] = {}
    loads = [machine_load()]
    for _ in range(REPEATS):
        for mu in (0.0, 0.5):
            rates.setdefault(f"LAMMPS mu={mu}", []).append(lammps(mu))
            for name, tree in trees.items():
                r = biaxdem(tree, "--packing", str(dump), "--steps", str(STEPS), "--mu", str(mu))
                rates.setdefault(f"{name} mu={mu}", []).append(r["particle_steps_per_s"])
        loads.append(machine_load())
    med = {k: statistics.median(v) for k, v in rates.items()}
    print(f"\n{cpu_name()}; core {CPU}; {STEPS} steps; median of {REPEATS} interleaved rounds")
    print("machine: " + "; ".join(loads))
    for k, v in rates.items():
        print(f"{k:20s}: {med[k]:.4g} particle-steps/s (runs {', '.join(f'{x:.3g}' for x in v)})")
    print(f"biaxdem / LAMMPS, frictionless      : {med['biaxdem mu=0.0'] / med['LAMMPS mu=0.0']:.2f}x")
    print(f"biaxdem / LAMMPS, mu = 0.5          : {med['biaxdem mu=0.5'] / med['LAMMPS mu=0.5']:.2f}x")
    print(f"frictional / frictionless step time : {med['biaxdem mu=0.0'] / med['biaxdem mu=0.5']:.3f}")
    if ref:
        print(f"this tree / reference, frictionless: {med['biaxdem mu=0.0'] / med['reference mu=0.0']:.3f}x")
        print(f"this tree / reference, mu = 0.5     : {med['biaxdem mu=0.5'] / med['reference mu=0.5']:.3f}x")
        print(f"reference tree: {ref}")
