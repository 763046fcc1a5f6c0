"""The benchmark workload (``solver.bench.pure_shear``) and the copy that the
benchmark workers build for reference trees older than it
(``tests/benchmarks/workload.py``): the same box control and the same bits, so
that a paired benchmark against such a tree times the same shear."""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from solver.bench import pure_shear
from solver.config import Material, PrepareConfig
from solver.protocols import prepare

WORKLOAD = Path(__file__).parents[1] / "benchmarks" / "workload.py"


def _workload_module():
    spec = importlib.util.spec_from_file_location("benchmark_workload", WORKLOAD)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("mu", [0.0, 0.5])
def test_workers_build_the_benchmark_workload_of_solver_bench(mu):
    workload = _workload_module()
    assert workload.pure_shear is pure_shear  # this tree has its own: the workers take it
    packing = prepare(PrepareConfig(n_particles=60, seed=2))
    packing.material = Material(mu=mu)
    runs = []
    for build in (pure_shear, workload.pure_shear_without_bench):
        p = packing.copy()
        kernel, control = build(p, 400, rate=0.3)
        kernel.advance(400, control)
        runs.append((control.rows.copy(), p.state))
    (rows_a, a), (rows_b, b) = runs
    assert np.array_equal(rows_a, rows_b)
    # the shear ran: x compressed by exp(-0.3 T) (compression positive), y extended, the area kept
    assert a.Lx / packing.state.Lx == pytest.approx(np.exp(-0.3 * 400 * kernel.dt), rel=1e-9)
    assert a.Lx * a.Ly == pytest.approx(packing.state.Lx * packing.state.Ly, rel=1e-9)
    for name in ("pos", "vel", "omega", "box"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
