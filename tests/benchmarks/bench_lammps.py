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

``test_paired_ratios`` measures the same ratios where the machine's speed
drifts (``harness.PairedShear``): ROUNDS (200) rounds of one CHUNK-step
(1000) chunk of every run back to back, the median of the per-round
ratios; against LAMMPS, LAMMPS_ROUNDS (9) LAMMPS runs of the workload's
first LAMMPS_STEPS (5000) steps, each between two runs of the same steps of
this tree.
"""
import os
import statistics

import pytest

from harness import (CPU, REPEATS, ROOT, STEPS, PairedShear, biaxdem, cpu_name, lammps, machine_load,
                     packed_dump, paired_ratio, rate, reference_tree)

CHUNK = int(os.environ.get("CHUNK", "1000"))
ROUNDS = int(os.environ.get("ROUNDS", "200"))
LAMMPS_STEPS = int(os.environ.get("LAMMPS_STEPS", "5000"))
LAMMPS_ROUNDS = int(os.environ.get("LAMMPS_ROUNDS", "9"))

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


def test_paired_ratios(tmp_path):
    dump = packed_dump(tmp_path)
    ref = reference_tree()
    runs = {f"biaxdem mu={mu}": (ROOT, mu) for mu in (0.0, 0.5)}
    if ref:
        runs |= {f"reference mu={mu}": (ref, mu) for mu in (0.0, 0.5)}
    loads = [machine_load()]
    with PairedShear(runs, dump) as ps:
        ps.rounds(4, CHUNK)  # warm-up
        walls = ps.rounds(ROUNDS, CHUNK)
        n = ps.n
    loads.append(machine_load())
    print(f"\n{cpu_name()}; core {CPU}; {ROUNDS} paired rounds of {CHUNK}-step chunks of the {STEPS}-step "
          f"workload; ratios: median of the rounds [10th, 90th percentile]")
    for name in runs:
        print(f"{name:20s}: {rate(walls[name], n, CHUNK):.4g} particle-steps/s over all its chunks")

    def show(label, a, b):
        med, lo, hi = paired_ratio(walls, a, b)
        print(f"{label:38s}: {med:.3f} [{lo:.3f}, {hi:.3f}]")

    show("frictional / frictionless step time", "biaxdem mu=0.0", "biaxdem mu=0.5")
    if ref:
        show("reference: frictional / frictionless", "reference mu=0.0", "reference mu=0.5")
        show("this tree / reference, frictionless", "biaxdem mu=0.0", "reference mu=0.0")
        show("this tree / reference, mu = 0.5", "biaxdem mu=0.5", "reference mu=0.5")
        print(f"reference tree: {ref}")
    for mu in (0.0, 0.5):
        ratios, lmp = [], []
        with PairedShear({"biaxdem": (ROOT, mu)}, dump, steps=LAMMPS_STEPS + 1) as ps:
            for _ in range(LAMMPS_ROUNDS):
                before = ps.chunk("biaxdem", LAMMPS_STEPS)
                lmp.append(lammps(mu, LAMMPS_STEPS))
                after = ps.chunk("biaxdem", LAMMPS_STEPS)
                ratios.append(n * LAMMPS_STEPS / (0.5 * (before + after)) / lmp[-1])
        ratios.sort()
        print(f"biaxdem / LAMMPS, mu = {mu}: {statistics.median(ratios):.2f}x (rounds {ratios[0]:.2f} .. "
              f"{ratios[-1]:.2f}; LAMMPS {statistics.median(lmp):.4g} particle-steps/s, first {LAMMPS_STEPS} steps,"
              f" {LAMMPS_ROUNDS} runs each between two biaxdem runs of the same steps)")
    loads.append(machine_load())
    print("machine: " + "; ".join(loads))
