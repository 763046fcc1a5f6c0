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


# ----------------------------------------------------------------------------- from snapshot contacts
# Each takes a snapshot dict of ``solver.measure.measure_with_snapshot`` (branch
# l = x_i - x_j, force, contact_i/j as original ids, radius by id, Lx, Ly) and
# recomputes a recorded quantity from the contact list alone (docs/physics.md section 6).

def _normals(snap):
    branch = np.asarray(snap["branch"], dtype=float)
    length = np.hypot(branch[:, 0], branch[:, 1])
    return branch / length[:, None], length


def stiffness_from_contacts(snap, k: float) -> dict:
    """C_ijkl = (k/V) sum_c |l|^2 n_i n_j n_k n_l (docs/physics.md eq. (24)) as the full 2x2x2x2
    tensor, its components C1111, C2222, C1122 and eqs. (15)-(17) and (25):
    B_c = (C1111 + C2222 + 2 C1122)/4, G_c = (C1111 + C2222 - 2 C1122)/4,
    A_c = (C1111 - C2222)/2, A_over_2B = A_c/(2 B_c)."""
    n, length = _normals(snap)
    V = snap["Lx"] * snap["Ly"]
    C = k / V * np.einsum("c,ci,cj,ck,cl->ijkl", length**2, n, n, n, n)
    C1111, C2222, C1122 = C[0, 0, 0, 0], C[1, 1, 1, 1], C[0, 0, 1, 1]
    B = (C1111 + C2222 + 2.0 * C1122) / 4.0
    return {"tensor": C, "C1111": C1111, "C2222": C2222, "C1122": C1122, "B_c": B,
            "G_c": (C1111 + C2222 - 2.0 * C1122) / 4.0, "A_c": (C1111 - C2222) / 2.0,
            "A_over_2B": (C1111 - C2222) / 2.0 / (2.0 * B) if B > 0 else 0.0}


def fabric_from_contacts(snap) -> dict:
    """F_ij = (1/V) sum_p V_p sum_{c in p} n_i n_j (docs/physics.md eq. (23)), particle by
    particle: each contact counts once for each of its two particles, with
    that particle's area V_p = pi r_p^2."""
    n, _ = _normals(snap)
    radius = np.asarray(snap["radius"], dtype=float)
    per_particle = np.zeros((radius.size, 2, 2))
    nn = np.einsum("ci,cj->cij", n, n)
    for ends in (snap["contact_i"], snap["contact_j"]):
        np.add.at(per_particle, np.asarray(ends), nn)
    F = np.einsum("p,pij->ij", np.pi * radius**2, per_particle) / (snap["Lx"] * snap["Ly"])
    return {"F_xx": F[0, 0], "F_yy": F[1, 1], "F_xy": F[0, 1], "F_yx": F[1, 0]}


def rattlers_from_contacts(n: int, contact_i, contact_j, min_contacts: int = 3) -> np.ndarray:
    """Rattler mask, shape (n,), bool: the particles outside the
    ``min_contacts``-core of the contact graph, found by peeling one particle
    at a time from a queue (a particle with fewer than ``min_contacts``
    contacts among the remaining ones is removed, and its partners lose one)."""
    partners = [[] for _ in range(n)]
    for i, j in zip(np.asarray(contact_i).tolist(), np.asarray(contact_j).tolist()):
        partners[i].append(j)
        partners[j].append(i)
    degree = [len(p) for p in partners]
    removed = [False] * n
    queue = [p for p in range(n) if degree[p] < min_contacts]
    while queue:
        p = queue.pop()
        if removed[p]:
            continue
        removed[p] = True
        for q in partners[p]:
            degree[q] -= 1
            if not removed[q] and degree[q] < min_contacts:
                queue.append(q)
    return np.array(removed, dtype=bool)


def coordination_nonrattler_from_contacts(n: int, contact_i, contact_j, min_contacts: int = 3) -> float:
    """2 x (contacts between two non-rattlers) / (number of non-rattlers); NaN
    without any (an empty backbone has no coordination)."""
    rattler = rattlers_from_contacts(n, contact_i, contact_j, min_contacts)
    kept = ~rattler[np.asarray(contact_i)] & ~rattler[np.asarray(contact_j)]
    n_kept = int((~rattler).sum())
    return 2.0 * int(kept.sum()) / n_kept if n_kept else float("nan")
