"""The benchmark workload for whichever tree a worker runs: ``pure_shear``.

The workers (``chunk_worker.py``, ``fingerprint.py``) run with the tree to time
or to check on PYTHONPATH, and the paired benchmarks compare this tree with a
reference from before ``solver.bench.pure_shear`` existed (93be8bf), above all
f88763e, the kernel before the vector walks.  So a worker takes the tree's own
``solver.bench.pure_shear`` where it has one and otherwise builds the same
workload here from the interface every tree has (``Kernel``, ``BoxControl``);
``tests/solver/test_bench.py`` holds the two to the same control rows and bits.
"""
from solver.kernels import BoxControl, Kernel

try:
    from solver.bench import pure_shear as _tree_pure_shear
except ImportError:  # a tree from before 93be8bf
    _tree_pure_shear = None


def pure_shear_without_bench(packing, steps: int, rate: float = 0.2):
    """``solver.bench.pure_shear`` as built from ``Kernel`` and ``BoxControl``
    alone: the kernel (list invalidated) and the control of a pure shear at
    true strain rate ``rate`` [1/s] per axis over ``steps`` steps."""
    state = packing.state
    kernel = Kernel(state, packing.material, packing.numerics)
    kernel.invalidate()
    T = steps * kernel.dt
    t0 = state.step * kernel.dt
    control = BoxControl()
    control.strain(0, state.Lx, 0.0, rate * T, t0, T, "linear")
    control.strain(1, state.Ly, 0.0, -rate * T, t0, T, "linear")
    return kernel, control


pure_shear = _tree_pure_shear or pure_shear_without_bench
