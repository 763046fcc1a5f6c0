"""biaxdem against LAMMPS on the same workload, back to back on the same core.

The workload of shared/bench/lammps: N = 1000 dense frictionless disks at
p0 = 100 N/m, pure shear at true strain rate 0.2/s, 50,000 steps.  Both codes
start from the LAMMPS anchor's packed state (packed.dump / packed.restart),
one thread each, pinned with taskset to the same core.  Prints the median of
REPEATS runs of each and their ratio.

    python -m pytest -m benchmark -s tests/benchmarks/bench_lammps.py
"""
import json
import os
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.benchmark

LAMMPS_DIR = Path(__file__).resolve().parents[3] / "shared" / "bench" / "lammps"
REPEATS = int(os.environ.get("REPEATS", "3"))
CPU = os.environ.get("CPU", "1")


def pinned(cmd):
    return (["taskset", "-c", CPU] if shutil.which("taskset") else []) + cmd


def ours(steps=50000):
    out = subprocess.run(pinned([sys.executable, "-m", "solver", "bench", "--packing",
                                 str(LAMMPS_DIR / "packed.dump"), "--steps", str(steps), "--json"]),
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])["particle_steps_per_s"]


def lammps():
    env = dict(os.environ, USE_SAVED="1", REPEATS="1", CPU=CPU)
    out = subprocess.run(["bash", str(LAMMPS_DIR / "run.sh")], capture_output=True, text=True, env=env)
    if out.returncode != 0:
        pytest.skip(f"LAMMPS could not run: {out.stderr[-500:]}")
    line = next(line for line in out.stdout.splitlines() if line.startswith("MEDIAN"))
    return float(line.split("us/step")[1].split()[0])


def test_ratio_to_lammps():
    if not (LAMMPS_DIR / "run.sh").is_file():
        pytest.skip(f"{LAMMPS_DIR} not found")
    ours_rates, lmp_rates = [], []
    for _ in range(REPEATS):   # interleaved, so that machine noise hits both
        lmp_rates.append(lammps())
        ours_rates.append(ours())
    o, l = statistics.median(ours_rates), statistics.median(lmp_rates)
    print(f"\nLAMMPS pair granular: {l:.4g} particle-steps/s (runs {[f'{x:.3g}' for x in lmp_rates]})")
    print(f"biaxdem             : {o:.4g} particle-steps/s (runs {[f'{x:.3g}' for x in ours_rates]})")
    print(f"ratio biaxdem/LAMMPS: {o / l:.2f} (median of {REPEATS}, core {CPU})")
