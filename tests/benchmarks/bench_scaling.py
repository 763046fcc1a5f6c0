"""Cost and memory per particle against N: pure shear from 250 to 1,024,000
disks, and the preparation from the gas (steps and wall against N).

Above 1000 particles the sheared packing is a periodic tiling of a prepared
1000-disk packing (same pressure and structure).  Every size runs in its own
subprocess, pinned to core ``CPU`` (default 0) with one thread, so that its
peak resident memory (``VmHWM``) is its own: printed per particle next to
the cost.  The sizes run in order; ``REPEATS`` rounds (default 1) are
interleaved and the median printed.

    python -m pytest -m benchmark -s tests/benchmarks/bench_scaling.py
    SIZES=1000,1024000 REPEATS=3 python -m pytest -m benchmark -s tests/benchmarks/bench_scaling.py::test_cost_per_particle_step_is_flat
    [PREPARE_DT_DIVISOR=10] PREPARE_SIZES=1000,4000,16000,64000 python -m pytest -m benchmark -s \\
        tests/benchmarks/bench_scaling.py::test_preparation_steps_against_n
    [SEEDS=40 UNTIL=120000 RELAX_N=64000] python -m pytest -m benchmark -s \\
        tests/benchmarks/bench_scaling.py::test_preparation_relaxation_against_small_ensemble
    python -m pytest -m benchmark -s tests/benchmarks/bench_scaling.py::test_large_against_small_alternating

The last shears the 1,024,000-disk tiling (``LARGE``) and N = 1000 in one
process, in alternating timed chunks (``ROUNDS`` of 50 and 20,000 steps), and
prints the min and median cost of each and their ratio: machine noise (another
job's memory traffic) then hits both sizes alike, which separate runs minutes
apart do not.

For a change aimed at the large packing, this tree against another built
tree on the LARGE tiling of the benchmark packing, in paired chunks
(``harness.PairedShear``: PAIRED_ROUNDS rounds of LARGE_CHUNK steps):

    BIAXDEM_REF=DIR python -m pytest -m benchmark -s \
        tests/benchmarks/bench_scaling.py::test_large_against_reference_paired
"""
import json
import os
import statistics
import subprocess
import sys

import pytest

from harness import (CPU as PAIRED_CPU, REPEATS, ROOT, PairedShear, cpu_name, machine_load, packed_dump,
                     paired_ratio, rate, reference_tree)

pytestmark = pytest.mark.benchmark

LARGE = int(os.environ.get("LARGE", "1024000"))
ROUNDS = int(os.environ.get("ROUNDS", "10"))
SIZES = [int(n) for n in os.environ.get("SIZES", "250,1000,4000,16000,64000,256000,1024000").split(",")]
PREPARE_SIZES = [int(n) for n in os.environ.get("PREPARE_SIZES", "1000,4000,16000").split(",")]
CPU = os.environ.get("CPU", "0")
PAIRED_ROUNDS = int(os.environ.get("PAIRED_ROUNDS", "30"))
LARGE_CHUNK = int(os.environ.get("LARGE_CHUNK", "100"))
SEEDS = int(os.environ.get("SEEDS", "40"))
UNTIL = int(os.environ.get("UNTIL", "120000"))
RELAX_N = int(os.environ.get("RELAX_N", "64000"))
PREPARE_DT_DIVISOR = os.environ.get("PREPARE_DT_DIVISOR")  # PrepareConfig.dt_divisor of test_preparation_steps_against_n

SHEAR = """
import json, sys
from solver.bench import run_bench
n, steps = int(sys.argv[1]), int(sys.argv[2])
r = run_bench(n, steps, threads=1)
r["vm_hwm_bytes"] = next(int(line.split()[1]) * 1024 for line in open("/proc/self/status")
                         if line.startswith("VmHWM"))
print(json.dumps(r))
"""

PREPARE = """
import json, sys, time
from solver import _core
from solver.config import PrepareConfig
from solver.protocols import prepare
_core.set_num_threads(1)
n, seed = int(sys.argv[1]), int(sys.argv[2])
dt_divisor = float(sys.argv[3]) if sys.argv[3] != "-" else None
t = time.perf_counter()
d = prepare(PrepareConfig(n_particles=n, seed=seed, dt_divisor=dt_divisor)).provenance["diagnostics"]
d["total_seconds"] = time.perf_counter() - t
d["vm_hwm_bytes"] = next(int(line.split()[1]) * 1024 for line in open("/proc/self/status")
                         if line.startswith("VmHWM"))
print(json.dumps(d))
"""

RELAX = """
import json, sys
from solver import _core
from solver.config import PrepareConfig
from solver.errors import SimulationError
from solver.protocols import prepare
_core.set_num_threads(1)
n, seeds, until = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
runs = []
for seed in range(seeds):
    config = PrepareConfig(n_particles=n, seed=seed)
    rows = []
    if until:  # past the tolerances, to the step `until` (the preparation's failure at max_time ends it)
        dt = config.preparation_numerics().time_step(config.material)
        config = config.model_copy(update={"kinetic_rtol": 1e-300, "max_time": (until - 0.5) * dt})
    try:
        prepare(config, on_check=rows.append)
    except SimulationError:
        if not until:
            raise
    runs.append([[r["step"], r["pressure_error"], r["kinetic_ratio"]] for r in rows])
print(json.dumps(runs))
"""

ALTERNATING = """
import json, statistics, sys, time
from solver import _core
from solver.bench import dense_packing
from solver.kernels import BoxControl, Kernel
_core.set_num_threads(1)
runs = {}
for n, steps in ((int(sys.argv[1]), 50), (1000, 20000)):
    packing = dense_packing(n)
    st = packing.state
    k = Kernel(st, packing.material, packing.numerics)
    T = 10**6 * k.dt
    c = BoxControl().strain(0, st.Lx, 0.0, 0.2 * T, 0.0, T, "linear").strain(1, st.Ly, 0.0, -0.2 * T, 0.0, T, "linear")
    k.advance(1, c)  # the list build and first forces outside the timing
    runs[n] = (k, c, st, steps, [])
for _ in range(int(sys.argv[2])):
    for k, c, st, steps, ns in runs.values():
        t = time.perf_counter()
        k.advance(steps, c)
        ns.append(1e9 * (time.perf_counter() - t) / (st.n * steps))
print(json.dumps({n: [min(v[4]), statistics.median(v[4])] for n, v in runs.items()}))
"""


def _run(script: str, *args) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    out = subprocess.run(["taskset", "-c", CPU, sys.executable, "-c", script, *map(str, args)],
                         capture_output=True, text=True, check=True, env=env, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_cost_per_particle_step_is_flat():
    steps = {n: max(300, min(10000, int(2e8 / n))) for n in SIZES}  # 10k steps (rebuilds included) to 20,000 disks
    runs = {n: [] for n in SIZES}
    loads = [machine_load()]
    for _ in range(REPEATS):
        for n in SIZES:
            runs[n].append(_run(SHEAR, n, steps[n]))
        loads.append(machine_load())
    base = statistics.median(r["ns_per_particle_step"] for r in runs[1000]) if 1000 in runs else None
    print(f"\n{cpu_name()}; core {CPU}, one thread; median of {REPEATS}; {'; '.join(loads)}")
    print("       N   ns/particle-step   vs N=1000   rebuilds   steps   peak RSS [MB]   bytes/particle")
    for n in SIZES:
        ns = statistics.median(r["ns_per_particle_step"] for r in runs[n])
        hwm = max(r["vm_hwm_bytes"] for r in runs[n])
        ratio = f"{ns / base:9.2f}" if base else "        -"
        print(f"{n:8d}   {ns:16.2f}   {ratio}   {runs[n][0]['rebuilds']:8d}   {steps[n]:5d}   "
              f"{hwm / 2**20:13.0f}   {hwm / n:14.0f}")
    spread = [statistics.median(r["ns_per_particle_step"] for r in runs[n]) for n in SIZES]
    print(f"spread (max/min): {max(spread) / min(spread):.2f}")


def test_preparation_steps_against_n():
    """Steps and wall of ``prepare`` from the gas (seed 0, defaults but
    ``PREPARE_DT_DIVISOR``) against N.
    The step count varies from seed to seed (at N = 1000: 46,000-67,500 over
    seeds 0-3), so read a trend, not one row."""
    runs = {n: _run(PREPARE, n, 0, PREPARE_DT_DIVISOR or "-") for n in PREPARE_SIZES}
    print(f"\n{cpu_name()}; core {CPU}, one thread; prepare.dt_divisor {PREPARE_DT_DIVISOR or 'default'}; "
          f"{machine_load()}")
    print("       N    steps   vs first   prepare [s]   ns/particle-step   box mass [kg]   bytes/particle")
    base = runs[PREPARE_SIZES[0]]["steps"]
    for n, d in runs.items():
        print(f"{n:8d}   {d['steps']:6d}   {d['steps'] / base:8.2f}   {d['total_seconds']:11.1f}   "
              f"{1e9 * d['wall_seconds'] / (n * d['steps']):16.1f}   {d['box_mass']:13.3g}   "
              f"{d['vm_hwm_bytes'] / n:14.0f}")


def _stop(rows, config) -> int:
    """The step at which ``prepare`` with ``config``'s tolerances stops."""
    return next(step for step, pe, kr in rows if pe <= config.pressure_rtol and kr <= config.kinetic_rtol)


def test_preparation_relaxation_against_small_ensemble():
    """Is a large preparation's wait the sum of independent small regions?

    Kinetic / elastic energy at each check of the preparation: for ``SEEDS``
    1000-disk preparations, run on past their tolerances to ``UNTIL`` steps,
    their mean over the seeds; and for one ``RELAX_N``-disk preparation (seed
    0, defaults) to its end.  The ratio is an intensive average: were a large
    packing a sum of independent 1000-disk regions, its ratio would follow the
    small ensemble's mean, and it would stop where that mean crosses the
    tolerance.  A large packing far above the mean relaxes collectively, on
    scales a 1000-disk box does not hold (docs/performance.md, the
    preparation's step count)."""
    from solver.config import PrepareConfig

    config = PrepareConfig()
    small = _run(RELAX, 1000, SEEDS, UNTIL)
    large = _run(RELAX, RELAX_N, 1, 0)[0]
    stops = [_stop(rows, config) for rows in small]
    steps = [row[0] for row in small[0]]
    mean = [statistics.fmean(rows[k][2] for rows in small) for k in range(len(steps))]
    print(f"\n{cpu_name()}; core {CPU}, one thread; {machine_load()}")
    print(f"N = 1000, seeds 0-{SEEDS - 1}: stops at {min(stops)}-{max(stops)} steps "
          f"(mean {statistics.fmean(stops):.0f}, median {statistics.median(stops):.0f})")
    crossing = next((s for s, m in zip(steps, mean) if m <= config.kinetic_rtol), None)
    print(f"their mean kinetic / elastic energy crosses {config.kinetic_rtol:g} at step {crossing}")
    print(f"N = {RELAX_N}, seed 0: stops at {_stop(large, config)} steps")
    print("   step   mean over N = 1000   N = %d   ratio" % RELAX_N)
    large_at = {row[0]: row[2] for row in large}
    for k, step in enumerate(steps):
        if step % 10000 == 0 and step in large_at:
            print(f"{step:7d}   {mean[k]:18.3g}   {large_at[step]:9.3g}   {large_at[step] / mean[k]:8.3g}")


def test_large_against_small_alternating():
    r = _run(ALTERNATING, LARGE, ROUNDS)
    (large_min, large_med), (small_min, small_med) = r[str(LARGE)], r["1000"]
    print(f"\n{cpu_name()}; core {CPU}, one thread; {ROUNDS} alternating rounds; {machine_load()}")
    print(f"N = {LARGE}: {large_min:.2f} ns (min), {large_med:.2f} ns (median) per particle-step")
    print(f"N = 1000: {small_min:.2f} ns (min), {small_med:.2f} ns (median) per particle-step")
    print(f"ratio: {large_min / small_min:.2f} (min), {large_med / small_med:.2f} (median)")


def test_large_against_reference_paired(tmp_path):
    """This tree / BIAXDEM_REF on the LARGE tiling, frictionless (``MU`` sets
    the friction coefficient), one thread, paired chunks: the A/B of a change
    aimed at the large packing."""
    ref = reference_tree()
    if ref is None:
        pytest.skip("set BIAXDEM_REF to a built tree to compare against")
    tiles = round((LARGE / 1000) ** 0.5)
    mu = float(os.environ.get("MU", "0"))
    runs = {"this tree": (ROOT, mu), "reference": (ref, mu)}
    loads = [machine_load()]
    with PairedShear(runs, packed_dump(tmp_path), steps=10**6, tiles=tiles) as ps:
        ps.rounds(2, LARGE_CHUNK)  # warm-up
        walls = ps.rounds(PAIRED_ROUNDS, LARGE_CHUNK)
        n = ps.n
    loads.append(machine_load())
    print(f"\n{cpu_name()}; core {PAIRED_CPU}, one thread; N = {n} ({tiles} x {tiles} tiles of the benchmark "
          f"packing), mu = {mu}; {PAIRED_ROUNDS} paired rounds of {LARGE_CHUNK} steps; {'; '.join(loads)}")
    for name in runs:
        print(f"{name:10s}: {1e9 / rate(walls[name], n, LARGE_CHUNK):.2f} ns per particle-step over all its chunks")
    med, lo, hi = paired_ratio(walls, "this tree", "reference")
    print(f"this tree / reference (rate): {med:.3f} [{lo:.3f}, {hi:.3f}] (median of the rounds [10th, 90th "
          f"percentile]); reference tree: {ref}")
