"""What friction costs (issue 10), measured side by side in one run.

Workload: the LAMMPS anchor's packed state (N = 1000 dense disks at
p0 = 100 N/m, shipped as tests/solver/golden/lammps_packed.dump.gz), pure shear
at true strain rate 0.2/s for 50,000 steps, one thread pinned with taskset to
one core.  Interleaved rounds of

* LAMMPS, ``MU=0.5 USE_SAVED=1 run.sh`` (pair granular with tangential
  linear_history, nve/sphere disc), in WORK=/tmp/lmp-work-bench;
* biaxdem with mu = 0.5 (``biaxdem bench --mu 0.5``), this tree;
* biaxdem with mu = 0, this tree;
* biaxdem with mu = 0, the tree before friction (``BIAXDEM_REF``, default
  /work/old-ref, built in place; ``PYTHONPATH`` points at it);

prints the median of REPEATS rounds and the three ratios against their
targets: mu = 0.5 at least 5x LAMMPS' frictional rate, mu = 0.5 at most
1.5x the cost of mu = 0, mu = 0 at most 3 % slower than before.

    python -m pytest -m benchmark -s tests/benchmarks/bench_friction.py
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

ROOT = Path(__file__).resolve().parents[2]
DUMP_GZ = ROOT / "tests" / "solver" / "golden" / "lammps_packed.dump.gz"
LAMMPS_DIR = ROOT.parent / "shared" / "bench" / "lammps"
REF = Path(os.environ.get("BIAXDEM_REF", "/work/old-ref"))
REPEATS = int(os.environ.get("REPEATS", "3"))
CPU = os.environ.get("CPU", "1")
STEPS = int(os.environ.get("NSTEPS", "50000"))


def pinned(cmd):
    return (["taskset", "-c", CPU] if shutil.which("taskset") else []) + cmd


def biaxdem(tree: Path, dump: Path, mu=None):
    cmd = [sys.executable, "-m", "solver", "bench", "--packing", str(dump), "--steps", str(STEPS), "--json"]
    if mu is not None:
        cmd += ["--mu", str(mu)]
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1")
    out = subprocess.run(pinned(cmd), capture_output=True, text=True, check=True, cwd=tree, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])["particle_steps_per_s"]


def lammps_frictional():
    env = dict(os.environ, MU="0.5", USE_SAVED="1", REPEATS="1", CPU=CPU, NSTEPS=str(STEPS),
               WORK=os.environ.get("LMP_WORK", "/tmp/lmp-work-bench"))
    out = subprocess.run(["bash", str(LAMMPS_DIR / "run.sh")], capture_output=True, text=True, env=env)
    if out.returncode != 0:
        pytest.skip(f"LAMMPS could not run: {out.stderr[-500:]}")
    line = next(line for line in out.stdout.splitlines() if line.startswith("MEDIAN"))
    return float(line.split("us/step")[1].split()[0])


def test_friction_cost(tmp_path):
    if not (LAMMPS_DIR / "run.sh").is_file():
        pytest.skip(f"{LAMMPS_DIR} not found")
    if not list((REF / "solver").glob("_core*.so")):
        pytest.skip(f"no built reference tree at {REF} (python setup.py build_ext --inplace there)")
    import gzip

    dump = tmp_path / "packed.dump"
    with gzip.open(DUMP_GZ, "rb") as packed, open(dump, "wb") as out:
        shutil.copyfileobj(packed, out)
    rates = {"lammps_mu0.5": [], "biaxdem_mu0.5": [], "biaxdem_mu0": [], "before_mu0": []}
    for _ in range(REPEATS):   # interleaved, so that machine noise hits all four
        rates["lammps_mu0.5"].append(lammps_frictional())
        rates["biaxdem_mu0.5"].append(biaxdem(ROOT, dump, 0.5))
        rates["biaxdem_mu0"].append(biaxdem(ROOT, dump))
        rates["before_mu0"].append(biaxdem(REF, dump))
    med = {k: statistics.median(v) for k, v in rates.items()}
    print()
    for k, v in rates.items():
        print(f"{k:14s}: {med[k]:.4g} particle-steps/s (runs {', '.join(f'{x:.3g}' for x in v)})")
    print(f"biaxdem mu=0.5 / LAMMPS mu=0.5      : {med['biaxdem_mu0.5'] / med['lammps_mu0.5']:.2f}x (target >= 5)")
    print(f"cost mu=0.5 / mu=0 (time per step)  : {med['biaxdem_mu0'] / med['biaxdem_mu0.5']:.3f} (target <= 1.5)")
    print(f"mu=0 now / before friction (time)   : {med['before_mu0'] / med['biaxdem_mu0']:.3f} (target <= 1.03)")
    print(f"median of {REPEATS}, core {CPU}, {STEPS} steps, reference tree {REF}")
