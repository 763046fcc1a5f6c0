"""Measurements on a state: stress, fabric, stiffness, coordination, energies
(docs/physics.md section 6, eqs. (22)-(25)) and their volumetric/deviatoric
split (section 5, eqs. (12)-(13), and (15)-(17)).

Conventions
-----------
* Compression positive: sigma_ij = (1/V) sum_c f_i^c l_j^c with f^c the force
  on particle i of contact (i, j) and l^c = x_i - x_j, so a repulsive contact
  contributes positively.  Strains are logarithmic, eps_aa = -ln(L_a/L_a0).
* The stress is the contact (virial) stress, dashpot included, evaluated with
  the velocities at the measurement time; the kinetic (streaming) part is not
  included (it is below 1e-3 of p in quasi-static runs; ``kinetic_energy`` is
  recorded to check this).
* The stiffness length is the branch length |l^c| (the paper writes
  r_p + r_q, docs/physics.md eq. (24); the two differ by the overlap):
  C_ijkl = (k/V) sum_c |l^c|^2 n_i n_j n_k n_l.
* Fabric: F_ij = (1/V) sum_p V_p sum_{c in p} n_i n_j, V_p = pi r_p^2.
* Rattlers: particles that cannot carry load in equilibrium, removed
  iteratively (``rattler_min_contacts``): a frictionless disk needs at least
  d + 1 = 3 contacts (normal forces alone must balance), a frictional disk 2
  (two opposed forces along the line of its contacts balance with friction),
  the usual criterion for frictional packings (Silbert, Ertas, Grest, Halsey,
  Levine, Plimpton, Phys. Rev. E 65, 031304 (2002); Agnolin and Roux,
  Phys. Rev. E 76, 061302 (2007)).  With the frictionless rule a frictional
  packing, isostatic at z = 3, is peeled almost entirely.
  ``coordination_nonrattler`` = 2 C' / N' over the rest; with no particle
  left (N' = 0) it is NaN, not 0: an empty backbone has no coordination, and
  ensemble means skip it (``solver.ensemble.EnsembleCurves.mean``).

Friction (``Material.mu > 0``)
------------------------------
* The contact force is f^c = f_n n + f_t t, t = (-n_y, n_x); the stress
  sum_c f_i l_j is then not symmetric.  Its symmetric part is recorded
  (``sigma_xy`` = (s_xy + s_yx)/2) and the antisymmetric part
  ``sigma_skew`` = (s_xy - s_yx)/2 as a check: it equals minus the total
  contact torque over 2V (l x f = |l| f_t and tau_p = -a_p f_t), zero in
  equilibrium.
* Stiffness with the tangential springs of the sticking contacts: a contact
  of normal stiffness k and tangential k_t responds to the affine relative
  displacement du_i = -eps_kl l_l (compression positive) with
  df_i = (k n_i n_k + k_t t_i t_k) eps_kl l_l, so (particles not rotating
  under the affine assumption)
      C_ijkl = (1/V) sum_c |l|^2 (k n_i n_j n_k n_l + k_t t_i n_j t_k n_l),
  symmetrized over i <-> j and k <-> l (strain and stress are symmetric):
      k_t/4 (t_i n_j + t_j n_i)(t_k n_l + t_l n_k).
  Sliding contacts have no tangential stiffness (a further load slides).
  For the recorded diagonal components, t_x n_x = -n_x n_y and
  t_y n_y = n_x n_y give
      C1111 = (1/V) sum |l|^2 (k n_x^4 + k_t' n_x^2 n_y^2),
      C2222 = (1/V) sum |l|^2 (k n_y^4 + k_t' n_x^2 n_y^2),
      C1122 = (1/V) sum |l|^2 (k - k_t') n_x^2 n_y^2,
  with k_t' = k_t for sticking contacts and 0 otherwise.  B and A are
  unchanged by the tangential springs; G gains (k_t/V) sum |l|^2 n_x^2 n_y^2.
  With mu = 0 this is the frictionless tensor above.
* ``sliding_fraction``: contacts at the Coulomb limit / all contacts;
  ``mobilized_friction``: mean |f_t| / (mu f_n) over contacts with f_n > 0;
  ``rotational_kinetic_energy``: sum m r^2 omega^2 / 4;
  ``tangential_elastic_energy``: sum k_t xi^2 / 2.  All zero for mu = 0.
"""
from __future__ import annotations

import math

import numpy as np

from .config import Material
from ._core import (S_CONTACTS, S_ELASTIC, S_FAB_XX, S_FAB_XY, S_FAB_YY, S_FX_LX, S_FX_LY, S_FY_LX,
                    S_FY_LY, S_K_XXXX, S_K_XXYY, S_K_YYYY, S_KT_XXYY, S_LOADED, S_MAX_OVERLAP,
                    S_MOBILIZED, S_SLIDING, S_TANGENTIAL_ELASTIC)
from .kernels import contact_sums
from .state import State

__all__ = ["CURVE_NAMES", "measure", "measure_with_snapshot", "nonrattler_mask", "rattler_min_contacts",
           "stress_tensor"]

#: Recorded curves, in order (units: s, m, -, N/m, N/m, -, J, -).
CURVE_NAMES = (
    "time", "Lx", "Ly", "eps_xx", "eps_yy", "eps_v", "gamma",
    "sigma_xx", "sigma_yy", "sigma_xy", "sigma_v", "sigma_dev",
    "F_xx", "F_yy", "F_xy",
    "C1111", "C2222", "C1122", "B_c", "G_c", "A_c", "A_over_2B",
    "coordination", "coordination_nonrattler",
    "kinetic_energy", "elastic_energy", "packing_fraction", "max_overlap",
    "sigma_skew", "sliding_fraction", "mobilized_friction",
    "rotational_kinetic_energy", "tangential_elastic_energy",
)

CURVE_UNITS = {
    "time": "s", "Lx": "m", "Ly": "m", "eps_xx": "1", "eps_yy": "1", "eps_v": "1", "gamma": "1",
    "sigma_xx": "N/m", "sigma_yy": "N/m", "sigma_xy": "N/m", "sigma_v": "N/m", "sigma_dev": "N/m",
    "F_xx": "1", "F_yy": "1", "F_xy": "1", "C1111": "N/m", "C2222": "N/m", "C1122": "N/m",
    "B_c": "N/m", "G_c": "N/m", "A_c": "N/m", "A_over_2B": "1", "coordination": "1",
    "coordination_nonrattler": "1", "kinetic_energy": "J", "elastic_energy": "J",
    "packing_fraction": "1", "max_overlap": "1 (overlap / mean pair radius)",
    "sigma_skew": "N/m", "sliding_fraction": "1", "mobilized_friction": "1",
    "rotational_kinetic_energy": "J", "tangential_elastic_energy": "J",
}


#: contacts a disk needs to be in equilibrium (module docstring: rattlers)
FRICTIONLESS_MIN_CONTACTS = 3
FRICTIONAL_MIN_CONTACTS = 2


def rattler_min_contacts(material: Material) -> int:
    """Fewest contacts of a non-rattler under ``material``'s contact law:
    3 (d + 1) for frictionless disks, 2 with friction (``mu > 0``; the usual
    criterion for frictional packings, Silbert et al. 2002, Agnolin and Roux
    2007)."""
    return FRICTIONAL_MIN_CONTACTS if material.frictional else FRICTIONLESS_MIN_CONTACTS


def nonrattler_mask(n: int, contact_i: np.ndarray, contact_j: np.ndarray,
                    min_contacts: int = FRICTIONLESS_MIN_CONTACTS):
    """Particles left after iteratively removing those with < min_contacts
    (``rattler_min_contacts`` of the material).

    Returns
    -------
    mask : ndarray, shape (n,), bool
    n_contacts : int
        contacts among the remaining particles.
    """
    keep = np.ones(n, bool)
    ci, cj = contact_i, contact_j
    while True:
        alive = keep[ci] & keep[cj]
        ci, cj = ci[alive], cj[alive]
        deg = np.bincount(ci, minlength=n) + np.bincount(cj, minlength=n)
        drop = keep & (deg < min_contacts)
        if not drop.any():
            return keep, int(ci.size)
        keep &= ~drop


def measure(state: State, material: Material, L0: tuple[float, float], time: float) -> dict:
    """All recorded quantities of the current state (names: ``CURVE_NAMES``).

    Parameters
    ----------
    state : State
    material : Material
    L0 : (Lx0, Ly0) [m]
        box lengths at zero strain.
    time : float [s]
        time since the start of the test.
    """
    return measure_with_snapshot(state, material, L0, time, snapshot=False)[0]


def measure_with_snapshot(state: State, material: Material, L0, time: float, snapshot: bool = True):
    """``measure`` plus, if asked, a snapshot of the same configuration.

    The snapshot comes from the same contact pass as the recorded values, so
    its contacts sum exactly to the recorded stress.  Per-particle arrays are
    in the original particle order; contacts refer to original ids.

    Snapshot fields
    ---------------
    time [s], Lx, Ly [m], eps_v, gamma, sigma_xx, sigma_yy, sigma_xy [N/m];
    pos (n, 2) [m], wrapped into the box; radius (n,) [m];
    contacts_per_particle (n,); rattler (n,) bool (not in the non-rattler
    backbone); rattler_min_contacts, the rule used (``rattler_min_contacts``);
    pressure (n,) [N/m], the particle stress
    p_p = (1/(2 V_p)) sum_{c in p} f^c . (r_p n^c) with the contact point on
    the particle's surface (a share of the total by the branch fraction);
    contact_i, contact_j (m,) original ids; branch (m, 2) [m], l = x_i - x_j
    across the periodic image in contact; overlap (m,) [m]; force (m,) [N],
    the normal force (eq. 5, positive repulsive); force_t (m,) [N], the
    tangential force on i along t = (-n_y, n_x), n = l/|l| (0 without
    friction); force_total (m,) [N], |f_n n + f_t t|; sliding (m,) bool, at
    the Coulomb limit; omega (n,) [rad/s], angular velocities.
    """
    cs = contact_sums(state, material, with_contacts=True)
    s = cs.sums
    Lx, Ly = state.Lx, state.Ly
    V = Lx * Ly
    sxx, syy = s[S_FX_LX] / V, s[S_FY_LY] / V
    sxy = 0.5 * (s[S_FX_LY] + s[S_FY_LX]) / V  # frictionless: f parallel to l, the halves are equal
    k = material.k
    C1111, C2222, C1122 = k * s[S_K_XXXX] / V, k * s[S_K_YYYY] / V, k * s[S_K_XXYY] / V
    if material.frictional:
        kt_term = material.k_tangential * s[S_KT_XXYY] / V
        C1111, C2222, C1122 = C1111 + kt_term, C2222 + kt_term, C1122 - kt_term
    B_c = (C1111 + C2222 + 2 * C1122) / 4.0
    G_c = (C1111 + C2222 - 2 * C1122) / 4.0
    A_c = (C1111 - C2222) / 2.0
    eps_xx = -math.log(Lx / L0[0])
    eps_yy = -math.log(Ly / L0[1])
    n = state.n
    min_contacts = rattler_min_contacts(material)
    mask, nc_nr = nonrattler_mask(n, cs.contact_i, cs.contact_j, min_contacts)
    n_nr = int(mask.sum())
    mass = state.mass
    values = {
        "time": time, "Lx": Lx, "Ly": Ly,
        "eps_xx": eps_xx, "eps_yy": eps_yy,
        "eps_v": 0.5 * (eps_xx + eps_yy), "gamma": 0.5 * (eps_xx - eps_yy),
        "sigma_xx": sxx, "sigma_yy": syy, "sigma_xy": sxy,
        "sigma_v": 0.5 * (sxx + syy), "sigma_dev": 0.5 * (sxx - syy),
        "F_xx": s[S_FAB_XX] / V, "F_yy": s[S_FAB_YY] / V, "F_xy": s[S_FAB_XY] / V,
        "C1111": C1111, "C2222": C2222, "C1122": C1122,
        "B_c": B_c, "G_c": G_c, "A_c": A_c,
        "A_over_2B": A_c / (2.0 * B_c) if B_c > 0 else 0.0,
        "coordination": 2.0 * cs.n_contacts / n,
        # an empty backbone has no coordination (NaN, skipped by ensemble means)
        "coordination_nonrattler": 2.0 * nc_nr / n_nr if n_nr else math.nan,
        "kinetic_energy": 0.5 * float(np.sum(mass[:, None] * state.vel**2)),
        "elastic_energy": float(s[S_ELASTIC]),
        "packing_fraction": float(math.pi * np.sum(state.radius**2) / V),
        "max_overlap": float(s[S_MAX_OVERLAP]),
        "sigma_skew": 0.5 * (s[S_FX_LY] - s[S_FY_LX]) / V,
        "sliding_fraction": float(s[S_SLIDING] / s[S_CONTACTS]) if s[S_CONTACTS] else 0.0,
        "mobilized_friction": float(s[S_MOBILIZED] / s[S_LOADED]) if s[S_LOADED] else 0.0,
        "rotational_kinetic_energy": 0.25 * float(np.sum(mass * state.radius**2 * state.omega**2)),
        "tangential_elastic_energy": float(s[S_TANGENTIAL_ELASTIC]),
    }
    if not snapshot:
        return values, None
    ids = state.ids
    ci, cj = cs.contact_i, cs.contact_j
    branch = cs.contact_data[:, :2].copy()
    force = cs.contact_data[:, 3].copy()
    force_t = cs.contact_data[:, 4].copy()
    # particle stress trace: contact point at r_p along -n from particle p;
    # only the normal force has a component along n
    r = state.radius
    share_i = force * r[ci]       # f . (r_i n), n from j to i
    share_j = force * r[cj]
    trace = np.bincount(ci, share_i, minlength=n) + np.bincount(cj, share_j, minlength=n)
    pressure = trace / (2.0 * math.pi * r**2)
    snap = {
        "time": time, "Lx": Lx, "Ly": Ly,
        "eps_v": values["eps_v"], "gamma": values["gamma"],
        "sigma_xx": sxx, "sigma_yy": syy, "sigma_xy": sxy,
        "pos": state.by_id(state.wrapped_positions()),
        "radius": state.by_id(r),
        "contacts_per_particle": state.by_id(cs.contacts_per_particle.astype(np.int32)),
        "rattler": state.by_id(~mask),
        "rattler_min_contacts": min_contacts,
        "pressure": state.by_id(pressure),
        "contact_i": ids[ci].astype(np.int32),
        "contact_j": ids[cj].astype(np.int32),
        "branch": branch,
        "overlap": cs.contact_data[:, 2].copy(),
        "force": force,
        "force_t": force_t,
        "force_total": np.hypot(force, force_t),
        "sliding": cs.contact_data[:, 5] > 0.5,
        "omega": state.by_id(state.omega),
    }
    return values, snap


def stress_tensor(state: State, material: Material) -> np.ndarray:
    """Full contact stress tensor ``[[s_xx, s_xy], [s_yx, s_yy]]`` [N/m]."""
    s = contact_sums(state, material, with_contacts=False).sums
    V = state.Lx * state.Ly
    return np.array([[s[S_FX_LX], s[S_FX_LY]], [s[S_FY_LX], s[S_FY_LY]]]) / V
