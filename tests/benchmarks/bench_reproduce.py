"""The whole experiment: ``biaxdem reproduce --validate all`` of this tree
against a reference build, one after the other on the same machine.

The default is the full default experiment (1000 disks, 10 isotropic and
100 pure-shear realizations, 10 per validation path, every model variant
identified and ranked): about a quarter of an hour per tree on an idle
2-core machine.  ``SCALE`` (default 1) divides every realization count
(rounded up, at least 1), so ``SCALE=10`` times a tenth of the ensemble
with the same per-realization work (same N, protocols, rates) and the
shear fit's plateau check loosened (a tenth of the ensemble is too noisy
for it; the identification costs the same); the wall time ratio of the
two trees is what the benchmark reports.

* ``BIAXDEM_REF``: the reference source tree, built in place (see
  harness.py); without it only this tree is timed;
* ``REPEATS`` (1 here unless set): rounds, interleaved, medians printed;
* ``WORKERS`` (default: one per core): ``reproduce --workers``.

    BIAXDEM_REF=DIR SCALE=10 python -m pytest -m benchmark -s tests/benchmarks/bench_reproduce.py
"""
import json
import math
import os
import statistics
import subprocess
import sys
import time

import pytest

from harness import ROOT, cpu_name, machine_load, reference_tree

pytestmark = pytest.mark.benchmark

SCALE = float(os.environ.get("SCALE", "1"))
REPEATS = int(os.environ.get("REPEATS", "1"))


def _config(path):
    from solver.config import VALIDATION_NAMES, experiment_config

    base = experiment_config(validate=VALIDATION_NAMES)
    fields = {name: max(1, math.ceil(getattr(base, name) / SCALE))
              for name in ("iso_realizations", "shear_realizations", "validation_realizations")}
    if SCALE > 1:
        # a fraction of the ensemble is too noisy for the default plateau check of the
        # shear fit (10 realizations: s varied by 9 % across the window); the cost of the
        # identification is the same either way
        fields["fit"] = base.fit.model_copy(update={"plateau_tolerance": 1.0})
    config = experiment_config(validate=VALIDATION_NAMES, **fields)
    path.write_text(config.model_dump_json())
    return fields


def _reproduce(tree, config, out) -> float:
    cmd = [sys.executable, "-m", "solver", "reproduce", "--config", str(config), "--out", str(out)]
    if os.environ.get("WORKERS"):
        cmd += ["--workers", os.environ["WORKERS"]]
    t = time.perf_counter()
    done = subprocess.run(cmd, cwd=tree, env=dict(os.environ, PYTHONPATH=str(tree)), capture_output=True, text=True)
    wall = time.perf_counter() - t
    if done.returncode != 0:
        pytest.fail(f"reproduce of {tree} failed ({done.returncode}): {done.stderr[-3000:]}")
    return wall


def test_reproduce_wall_time_against_reference(tmp_path):
    fields = _config(tmp_path / "config.json")
    ref = reference_tree()
    trees = {"biaxdem": ROOT} | ({"reference": ref} if ref else {})
    walls: dict[str, list[float]] = {name: [] for name in trees}
    loads = [machine_load()]
    for r in range(REPEATS):
        for name, tree in trees.items():
            out = tmp_path / f"{name}-{r}"
            walls[name].append(_reproduce(tree, tmp_path / "config.json", out))
            results = json.loads((out / "results.json").read_text())
            assert results["validation"], f"{name}: no validation paths in results.json"
        loads.append(machine_load())
    med = {name: statistics.median(v) for name, v in walls.items()}
    shown = {k: v for k, v in fields.items() if k != "fit"}
    print(f"\n{cpu_name()}; {os.cpu_count()} cores; reproduce --validate all with {shown} "
          f"(SCALE = {SCALE:g}); median of {REPEATS}")
    print("machine: " + "; ".join(loads))
    for name, v in walls.items():
        print(f"{name:10s}: {med[name]:.1f} s wall (runs {', '.join(f'{x:.1f}' for x in v)})")
    if ref:
        print(f"this tree / reference wall time: {med['biaxdem'] / med['reference']:.3f} (reference tree: {ref})")
