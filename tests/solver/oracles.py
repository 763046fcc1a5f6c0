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


# ----------------------------------------------------------------------------- the model laws in Python
# The exponential midpoint scheme of solver.model.integrate as the package had it in
# Python before solver.model._laws: the C increments must give these bits.

def _phi(x: float) -> float:
    import math
    if abs(x) < 1e-8:
        return 1.0 - 0.5 * x
    return -math.expm1(-x) / x


def paper_increment_py(params, state, de, dg, substeps):
    """The paper's law, (sigma_v, sigma_dev, A) -> (new state, S), or None where sigma_v <= 0."""
    import math
    B, G, s_max = params.B, params.G, params.s_max
    A_max, beta_a = params.A_max, params.beta_a
    rate_is_S = params.anisotropy_rate_factor == "S"
    sv, sd, A = state
    sgn = math.copysign(1.0, dg) if dg != 0.0 else 0.0
    abs_dg = abs(dg)
    target = sgn * A_max
    for _ in range(substeps):
        S0 = 1.0 - sgn * sd / (s_max * sv)
        r0 = beta_a * abs_dg * (S0 if rate_is_S else 1.0)
        mean_A_half = target + (A - target) * _phi(0.5 * r0)
        sv_half = sv + 0.5 * (2.0 * B * de + dg * mean_A_half)
        lam0 = 2.0 * G * abs_dg / (s_max * sv)
        q0 = de * mean_A_half + 2.0 * G * dg
        sd_half = sd + 0.5 * (q0 - lam0 * sd) * _phi(0.5 * lam0)
        if sv_half <= 0.0:
            return None
        S_half = 1.0 - sgn * sd_half / (s_max * sv_half)
        r = beta_a * abs_dg * (S_half if rate_is_S else 1.0)
        mean_A = target + (A - target) * _phi(r)
        lam = 2.0 * G * abs_dg / (s_max * sv_half)
        q = de * mean_A + 2.0 * G * dg
        sd = sd + (q - lam * sd) * _phi(lam)
        sv = sv + 2.0 * B * de + dg * mean_A
        A = target + (A - target) * math.exp(-r)
        if sv <= 0.0:
            return None
    return (sv, sd, A), 1.0 - sgn * sd / (s_max * sv)


def variant_increment_py(params, memory, dilatancy, state, de, dg, substeps):
    """The variant law, (sigma_v, sigma_dev, A, s_r, last sign, eps_v, p_start) -> (new state, S),
    or None where sigma_v <= 0."""
    import math
    B, G, s_max = params.B, params.G, params.s_max
    A_max, beta_a = params.A_max, params.beta_a
    relax = 1.0 / params.gamma_cs if dilatancy else 0.0
    offset = params.D * params.gamma_cs if dilatancy else 0.0
    rate_is_S = params.anisotropy_rate_factor == "S"
    sv, sd, A, s_r, last, eps_v, p_start = state
    sgn = 0.0 if abs(dg) <= 1e-9 * abs(de) + 1e-15 else math.copysign(1.0, dg)
    if sgn != 0.0:
        if memory and last != 0.0 and sgn != last:
            s_r = sd / sv
        last = sgn
    span = max(s_max - sgn * s_r, 1e-3 * s_max)
    abs_dg = abs(dg)
    target = sgn * A_max
    lam_scale = 2.0 * G * abs_dg / span
    q_shear = 2.0 * G * dg * (s_max / span)
    inv_span = sgn / span
    for _ in range(substeps):
        S0 = 1.0 - inv_span * (sd / sv - s_r)
        Se0 = 0.0 if S0 < 0.0 else (1.0 if S0 > 1.0 else S0)
        r0 = beta_a * abs_dg * (S0 if rate_is_S else 1.0)
        mean_A_half = target + (A - target) * _phi(0.5 * r0)
        plastic0 = relax * (sv - p_start - offset - 2.0 * B * eps_v) * (1.0 - Se0) * abs_dg
        sv_half = sv + 0.5 * (2.0 * B * de + dg * mean_A_half * Se0 - plastic0)
        lam0 = lam_scale / sv
        q0 = de * mean_A_half + q_shear
        sd_half = sd + 0.5 * (q0 - lam0 * sd) * _phi(0.5 * lam0)
        if sv_half <= 0.0:
            return None
        S_half = 1.0 - inv_span * (sd_half / sv_half - s_r)
        Se = 0.0 if S_half < 0.0 else (1.0 if S_half > 1.0 else S_half)
        r = beta_a * abs_dg * (S_half if rate_is_S else 1.0)
        mean_A = target + (A - target) * _phi(r)
        lam = lam_scale / sv_half
        q = de * mean_A + q_shear
        sd = sd + (q - lam * sd) * _phi(lam)
        plastic = relax * (sv_half - p_start - offset - 2.0 * B * (eps_v + 0.5 * de)) * (1.0 - Se) * abs_dg
        sv = sv + 2.0 * B * de + dg * mean_A * Se - plastic
        eps_v = eps_v + de
        A = target + (A - target) * math.exp(-r)
        if sv <= 0.0:
            return None
    return (sv, sd, A, s_r, last, eps_v, p_start), 1.0 - inv_span * (sd / sv - s_r)
