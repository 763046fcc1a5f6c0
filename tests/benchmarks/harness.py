"""What the benchmarks share: the LAMMPS inputs next to this file, the
packed state both codes shear, pinned subprocess runs of ``biaxdem bench``
and of LAMMPS' ``run.sh``, and the CPU name for the printout.

Environment knobs (none has a machine-specific default):

* ``CPU`` (1): the core every timed run is pinned to with taskset;
* ``REPEATS`` (3): interleaved rounds, of which the median is printed;
* ``NSTEPS`` (50000): steps of the benchmark workload;
* ``BIAXDEM_REF``: a second source tree, built in place
  (``python setup.py build_ext --inplace``), timed beside this one
  (e.g. ``git archive <commit> | tar -x -C DIR``); unset: no reference column;
* ``VENV``, ``LMP_WORK``: LAMMPS' virtual environment and run directory
  (defaults: run.sh's own, a user cache and a fresh temporary directory).
"""
from __future__ import annotations

import gzip
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAMMPS_DIR = Path(__file__).resolve().parent / "lammps"
DUMP_GZ = ROOT / "tests" / "solver" / "golden" / "lammps_packed.dump.gz"
REPEATS = int(os.environ.get("REPEATS", "3"))
CPU = os.environ.get("CPU", "1")
STEPS = int(os.environ.get("NSTEPS", "50000"))


def reference_tree() -> Path | None:
    """The tree named by BIAXDEM_REF, or None; refuses one that is not built."""
    ref = os.environ.get("BIAXDEM_REF")
    if not ref:
        return None
    ref = Path(ref)
    if not list((ref / "solver").glob("_core*.so")):
        pytest.fail(f"BIAXDEM_REF={ref} has no built kernel (python setup.py build_ext --inplace there)")
    return ref


def cpu_name() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        return next(line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name"))
    except (OSError, StopIteration):
        return "unknown CPU"


def machine_load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg()) + f" on {os.cpu_count()} cores"


def pinned(cmd: list[str]) -> list[str]:
    return (["taskset", "-c", CPU] if shutil.which("taskset") else []) + cmd


def packed_dump(tmp_path: Path) -> Path:
    """The LAMMPS anchor's packed state (N = 1000, p0 = 100 N/m), unpacked."""
    dump = tmp_path / "packed.dump"
    with gzip.open(DUMP_GZ, "rb") as packed, open(dump, "wb") as out:
        shutil.copyfileobj(packed, out)
    return dump


def biaxdem(tree: Path, *args: str, threads: int = 1) -> dict:
    """``biaxdem bench ARGS --json`` of the source tree ``tree``, pinned."""
    cmd = [sys.executable, "-m", "solver", "bench", *args, "--json"]
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS=str(threads))
    out = subprocess.run(pinned(cmd) if threads == 1 else cmd, capture_output=True, text=True, check=True,
                         cwd=tree, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def lammps(mu: float = 0.0, steps: int = STEPS) -> float:
    """Particle-steps/s of one LAMMPS run of the workload (``run.sh``), its
    first ``steps`` steps."""
    env = dict(os.environ, MU=str(mu), USE_SAVED="1", REPEATS="1", CPU=CPU, NSTEPS=str(steps))
    if os.environ.get("LMP_WORK"):
        env["WORK"] = os.environ["LMP_WORK"]
    out = subprocess.run(["bash", str(LAMMPS_DIR / "run.sh")], capture_output=True, text=True, env=env)
    if out.returncode != 0:
        pytest.skip(f"LAMMPS could not run: {out.stderr[-500:]}")
    line = next(line for line in out.stdout.splitlines() if line.startswith("MEDIAN"))
    return float(line.split("us/step")[1].split()[0])


class PairedShear:
    """The benchmark workload of several runs (a tree and a friction
    coefficient each) in chunks, alternated on one core
    (``chunk_worker.py``: one persistent process per run, all pinned to
    ``CPU``).

    On a machine whose speed drifts (a shared host: this project's machine
    went between 2.8e7 and 6.9e7 particle-steps/s for the same kernel from
    one second to the next), a ratio of whole runs taken one after the
    other measures the drift as much as the code.  Here every round times
    one chunk of each run back to back (the order reversed every other
    round), so the chunks of a round share the machine's state; the ratio of
    two runs in a round is that of their chunks, and the median over the
    rounds is the figure.  The same tree against itself gives 1.00 (0.999
    and 1.003 in 150 rounds, measured).
    """

    def __init__(self, runs: dict[str, tuple[Path, float]], dump: Path, steps: int = STEPS, tiles: int = 1):
        self.names = list(runs)
        self.procs = {}
        for name, (tree, mu) in runs.items():
            env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1")
            cmd = pinned([sys.executable, str(Path(__file__).with_name("chunk_worker.py")), str(dump), str(mu),
                          str(steps), str(tiles)])
            proc = subprocess.Popen(cmd, cwd=tree, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                    text=True)
            self.procs[name] = proc
            line = proc.stdout.readline().split()
            if not line or line[0] != "ready":
                self.close()
                raise RuntimeError(f"the chunk worker of {tree} (mu = {mu}) did not start")
            self.n = int(line[1])

    def chunk(self, name: str, k: int) -> float:
        """Wall seconds of the next k steps of run ``name``."""
        proc = self.procs[name]
        proc.stdin.write(f"{k}\n")
        proc.stdin.flush()
        return float(proc.stdout.readline())

    def rounds(self, rounds: int, k: int) -> dict[str, list[float]]:
        """Wall seconds of ``rounds`` chunks of k steps per run, alternated."""
        walls: dict[str, list[float]] = {name: [] for name in self.names}
        for r in range(rounds):
            for name in (self.names if r % 2 == 0 else self.names[::-1]):
                walls[name].append(self.chunk(name, k))
        return walls

    def close(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.stdin.write("0\n")
                proc.stdin.close()
                proc.wait()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def paired_ratio(walls: dict[str, list[float]], a: str, b: str) -> tuple[float, float, float]:
    """Median, 10th and 90th percentile over the rounds of rate_a / rate_b
    (the wall of b's chunk over a's)."""
    import statistics
    ratios = sorted(wb / wa for wa, wb in zip(walls[a], walls[b]))
    dec = statistics.quantiles(ratios, n=10)
    return statistics.median(ratios), dec[0], dec[-1]


def rate(walls: list[float], n: int, k: int) -> float:
    """Particle-steps/s over all the chunks of one run."""
    return n * k * len(walls) / sum(walls)
