"""Independent numpy oracles for the solver tests (test-only code).

Each recomputes, by brute force and without the compiled kernel, something
the kernel computes fast, so that a test can compare the two.
"""
import numpy as np


def brute_force_pairs(pos: np.ndarray, radius: np.ndarray, Lx: float, Ly: float, cutoff_extra: float):
    """All pairs i < j with minimum-image distance < r_i + r_j + cutoff_extra,
    O(n^2), for the neighbour search."""
    d = pos[:, None, :] - pos[None, :, :]
    d[..., 0] -= Lx * np.round(d[..., 0] / Lx)
    d[..., 1] -= Ly * np.round(d[..., 1] / Ly)
    dist2 = np.einsum("ijk,ijk->ij", d, d)
    rc = radius[:, None] + radius[None, :] + cutoff_extra
    i, j = np.nonzero(np.triu(dist2 < rc**2, k=1))
    return set(zip(i.tolist(), j.tolist()))
