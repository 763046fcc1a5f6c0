"""One large packing on every core: N = 64,000 (8 x 8 tiles of the dense
1000-disk packing), pure shear, one thread against two, interleaved, for
the frictionless and the frictional (mu = 0.5) walk (``MU``: a comma
list, default "0,0.5").

The walk is split into a fixed number of particle ranges (depending on n
only), so both runs give bit-identical states; the benchmark checks that
and prints the rates and their ratio.  On a machine loaded by other jobs,
set ``OMP_WAIT_POLICY=passive`` (threads that wait sleep instead of
spinning on a core another job needs) and read the ratio with care: the
scheduler's share of a loaded machine, not the kernel, then sets it.

    python -m pytest -m benchmark -s tests/benchmarks/bench_threads.py
"""
import json
import os
import subprocess
import sys
import statistics

import numpy as np
import pytest

from harness import REPEATS, ROOT, cpu_name, machine_load

pytestmark = pytest.mark.benchmark

PARTICLES = int(os.environ.get("PARTICLES", "64000"))
STEPS = int(os.environ.get("NSTEPS", "1000"))
MUS = [float(m) for m in os.environ.get("MU", "0,0.5").split(",")]

RUN = """
import json, sys, time, numpy as np
from solver.bench import dense_packing
from solver.kernels import BoxControl, Kernel
from solver.config import Material
from solver.state import load_packing
packing = load_packing(sys.argv[1])
if float(sys.argv[4]) > 0:
    packing.material = Material(mu=float(sys.argv[4]))
st = packing.state
k = Kernel(st, packing.material, packing.numerics)
k.invalidate()
steps = int(sys.argv[2]); T = steps * k.dt; t0 = st.step * k.dt
c = BoxControl().strain(0, st.Lx, 0.0, 0.2 * T, t0, T, "linear").strain(1, st.Ly, 0.0, -0.2 * T, t0, T, "linear")
k.advance(1, c)
w = time.perf_counter(); k.advance(steps - 1, c); w = time.perf_counter() - w
np.save(sys.argv[3], np.concatenate([st.by_id(st.pos).ravel(), st.by_id(st.vel).ravel()]))
print(json.dumps({"rate": st.n * (steps - 1) / w}))
"""


def test_two_threads_against_one(tmp_path):
    from solver.bench import dense_packing

    path = dense_packing(PARTICLES).save(tmp_path / "packing.npz")
    rates = {(mu, t): [] for mu in MUS for t in (1, 2)}
    loads = [machine_load()]
    for r in range(REPEATS):
        for mu in MUS:
            for threads in (1, 2):
                env = dict(os.environ, OMP_NUM_THREADS=str(threads), PYTHONPATH=str(ROOT))
                out = subprocess.run([sys.executable, "-c", RUN, str(path), str(STEPS),
                                      str(tmp_path / f"{threads}.npy"), str(mu)],
                                     capture_output=True, text=True, check=True, env=env)
                rates[mu, threads].append(json.loads(out.stdout.strip().splitlines()[-1])["rate"])
            assert np.array_equal(np.load(tmp_path / "1.npy"), np.load(tmp_path / "2.npy")), f"mu = {mu}"
        loads.append(machine_load())
    med = {key: statistics.median(v) for key, v in rates.items()}
    print(f"\n{cpu_name()}; N = {PARTICLES}; {STEPS} steps; median of {REPEATS}; "
          f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')}")
    print("machine: " + "; ".join(loads))
    for (mu, t), v in rates.items():
        print(f"mu = {mu}, {t} thread(s): {med[mu, t]:.4g} particle-steps/s (runs {', '.join(f'{x:.3g}' for x in v)})")
    for mu in MUS:
        print(f"mu = {mu}: 2 threads / 1 thread: {med[mu, 2] / med[mu, 1]:.2f}x; states bit-identical: yes")
