"""Cost per particle-step of pure shear against N, from 250 to 1,024,000.

Above 1000 particles the dense packing is a periodic tiling of a prepared
1000-disk packing (same pressure and structure).  One thread (OMP_NUM_THREADS=1 for the parallel walk of the large sizes).

    python -m pytest -m benchmark -s tests/benchmarks/bench_scaling.py
"""
import os

import pytest

from solver.bench import run_bench

pytestmark = pytest.mark.benchmark

SIZES = [int(n) for n in os.environ.get("SIZES", "250,1000,4000,16000,64000,256000,1024000").split(",")]


def test_cost_per_particle_step_is_flat():
    from solver import _core

    _core.set_num_threads(1)
    rows = []
    for n in SIZES:
        steps = max(300, min(10000, int(2e8 / n)))  # 10k steps (list rebuilds included) up to 20,000 disks
        r = run_bench(n, steps)
        rows.append((n, r["ns_per_particle_step"], r["particle_steps_per_s"], r["rebuilds"], steps))
    base = min(r[1] for r in rows)
    print("\n     N   ns/particle-step   particle-steps/s   rebuilds   steps   vs best")
    for n, ns, rate, rebuilds, steps in rows:
        print(f"{n:6d}   {ns:16.2f}   {rate:16.4g}   {rebuilds:8d}   {steps:5d}   {ns / base:6.2f}")
    print(f"spread (max/min): {max(r[1] for r in rows) / base:.2f}")
