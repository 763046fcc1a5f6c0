"""Thin facade over the compiled kernel: coerce, call, check status.

This is where Python objects stop: callers pass a ``State``, a ``Material``
and plain numbers; the facade owns the scratch buffers, grows the neighbour
list when it overflows (resuming the half-done step exactly), and turns
status bits into exceptions (``solver.errors.raise_for_status``).
"""
from __future__ import annotations


import numpy as np

from . import _core
from ._core import (C_DAMP, C_DEPS, C_EPS0, C_LREF, C_MASS, C_MODE, C_NSIZE, C_PROFILE, C_RATE_MAX, C_T, C_T0,
                    C_TARGET, MODE_FIXED, MODE_STRAIN, MODE_STRESS, PROFILE_HALF_COSINE, PROFILE_LINEAR,
                    S_MAX_OVERLAP, S_NSIZE, STATUS_LIST_OVERFLOW, STATUS_OVERLAP)
from .config import Material, Numerics
from .errors import SimulationError, raise_for_status
from .state import B_LXDOT, B_LYDOT, I_FAIL_STEP, I_FORCES_READY, I_PENDING, State

__all__ = ["Kernel", "BoxControl", "ContactSums", "contact_sums"]


class BoxControl:
    """Per-axis box control rows for the kernel (a (2, 10) float64 array)."""

    def __init__(self):
        self.rows = np.zeros((2, C_NSIZE))
        self.rows[:, C_MODE] = MODE_FIXED
        self.rows[:, C_T] = 1.0
        self.rows[:, C_MASS] = 1.0

    def strain(self, axis: int, L_ref: float, eps0: float, deps: float, t0: float,
               duration: float, profile: str = "half_cosine") -> "BoxControl":
        """Axis follows eps(t) = eps0 + deps * shape((t - t0)/T), L = L_ref exp(-eps)."""
        row = self.rows[axis]
        row[:] = 0.0
        row[C_MODE] = MODE_STRAIN
        row[[C_LREF, C_EPS0, C_DEPS, C_T0, C_T]] = [L_ref, eps0, deps, t0, duration]
        row[C_PROFILE] = PROFILE_HALF_COSINE if profile == "half_cosine" else PROFILE_LINEAR
        row[C_MASS] = 1.0
        return self

    def stress(self, axis: int, target: float, box_mass: float, gamma_L: float,
               max_rate: float = 0.0) -> "BoxControl":
        """Axis obeys m_L L'' = -gamma_L L' + (sigma_aa - target) L_other (eqs. 7-8),
        with |L'|/L capped at ``max_rate`` [1/s] when it is > 0."""
        row = self.rows[axis]
        row[:] = 0.0
        row[C_MODE] = MODE_STRESS
        row[[C_TARGET, C_MASS, C_DAMP, C_RATE_MAX]] = [target, box_mass, gamma_L, max_rate]
        row[C_T] = 1.0
        return self

    def fixed(self, axis: int) -> "BoxControl":
        self.rows[axis, :] = 0.0
        self.rows[axis, C_MODE] = MODE_FIXED
        self.rows[axis, C_T] = 1.0
        self.rows[axis, C_MASS] = 1.0
        return self


class Kernel:
    """Owns the scratch buffers of one state and advances it.

    Parameters
    ----------
    state : State
    material : Material
    numerics : Numerics
    """

    def __init__(self, state: State, material: Material, numerics: Numerics):
        numerics.check(material)
        self.state = state
        self.material = material
        self.numerics = numerics
        self.dt = numerics.time_step(material)
        self.skin = numerics.skin * material.d_mean
        n = state.n
        self.force = np.zeros((n, 2))
        self.scratch = np.zeros((n, 2))
        ncell_cap = 2 * n + 16
        self.iscratch = np.zeros(max(n, ncell_cap), np.int64)
        self.cell_start = np.zeros(ncell_cap + 1, np.int32)
        self.order = np.zeros(n, np.int32)
        r_max = float(state.radius.max())
        if r_max > material.r_max * (1 + 1e-12):
            raise SimulationError(
                f"the packing holds a radius {r_max} m above material.r_max = {material.r_max} m")
        self.r_max = material.r_max
        self._needs_build = state.npairs == 0 and int(state.count[I_PENDING]) == 0
        # friction: torques, and the stash that carries the spring history over rebuilds
        self.friction = material.frictional
        self.k_t = material.k_tangential
        self.gamma_t = material.gamma_tangential
        self.gamma_r = material.gamma_rotational
        self.torque = np.zeros(n)
        self.inv_inertia = np.zeros(n)  # 1/I = 2/(m r^2), refreshed from the state at each call
        self.stash_start = np.zeros(n + 1, np.int32)
        self._alloc_stash(state.pair_i.shape[0])
        #: rebuild the neighbour list at every step (tests the history bookkeeping)
        self.rebuild_every_step = False
        #: False: the tangential velocity without the affine flow D l, the kinematics of
        #: LAMMPS' `fix deform remap x` (for the golden comparison only; not physics)
        self.tangential_affine = True
        if not self.friction:
            # frictionless contacts have no springs; the frictionless kernel does not keep
            # them aligned with the list, so none may survive into a later frictional run
            state.pair_xi[:] = 0.0
            state.pair_slip[:] = 0

    def _alloc_stash(self, capacity: int) -> None:
        new = (np.zeros(capacity, np.int64), np.zeros(capacity), np.zeros(capacity, np.int8))
        for arr, old in zip(new, getattr(self, "_stash", ())):
            arr[: old.shape[0]] = old  # a stash pending across a list overflow survives the growth
        self._stash = new
        self.stash_other, self.stash_xi, self.stash_slip = new

    def _grow(self) -> None:
        capacity = int(self.state.pair_i.shape[0] * 1.6) + 64
        self.state.grow_pairs(capacity)
        self._alloc_stash(capacity)

    def invalidate(self) -> None:
        """Rebuild the neighbour list and recompute the forces before the next
        step: call after changing positions, velocities or the box by hand."""
        self._needs_build = True
        self.state.count[I_FORCES_READY] = 0

    def advance(self, nsteps: int, control: BoxControl) -> None:
        """Advance ``nsteps`` steps under ``control``; raises SimulationError."""
        s = self.state
        m = self.material
        done_before = s.step
        target = done_before + int(nsteps)
        force_rebuild = 1 if self._needs_build else 0
        np.divide(2.0 * s.invm, s.radius * s.radius, out=self.inv_inertia)
        while s.step < target or force_rebuild or not s.count[I_FORCES_READY]:
            status = _core.advance(
                s.pos, s.vel, s.acc, s.ref, s.radius, s.invm, s.ids,
                s.pair_i, s.pair_j, s.pair_shift, s.pair_start, s.box, control.rows, s.count,
                self.force, self.scratch, self.iscratch, self.cell_start, self.order,
                self.dt, m.k, m.gamma_p, m.gamma_b, int(m.clip_attractive),
                self.skin, self.r_max, self.numerics.max_overlap,
                target - s.step, force_rebuild,
                s.omega, s.alpha, self.inv_inertia, self.torque, s.pair_xi, s.pair_slip,
                self.stash_start, self.stash_other, self.stash_xi, self.stash_slip,
                self.k_t, self.gamma_t, m.mu, self.gamma_r, int(self.rebuild_every_step),
                int(self.tangential_affine))
            force_rebuild = 0
            if status == STATUS_LIST_OVERFLOW:
                self._grow()
                # an overflow in the initial build leaves no half-done step
                force_rebuild = 0 if s.count[I_PENDING] else 1
                continue
            self._needs_build = False
            if status:
                detail = ""
                if status & STATUS_OVERLAP:
                    worst = contact_sums(s, m, with_contacts=False).sums[S_MAX_OVERLAP]
                    detail = f" (largest overlap {worst:.3g} of the mean pair radius)"
                raise_for_status(status, int(s.count[I_FAIL_STEP]), self.dt, detail)

    def ready(self) -> None:
        """Make the neighbour list and forces valid for the current state
        (a zero-step advance), e.g. before measuring a fresh state."""
        self.advance(0, BoxControl())

    def build(self) -> None:
        """Rebuild the neighbour list now (sorting particles by cell)."""
        s = self.state
        while True:
            status = _core.build_pairs(
                s.pos, s.vel, s.acc, s.ref, s.radius, s.invm, s.ids, s.pair_i, s.pair_j,
                s.pair_shift, s.pair_start, s.box, s.count, self.scratch, self.iscratch, self.cell_start,
                self.order, self.skin, self.r_max, s.omega, s.alpha, self.inv_inertia, s.pair_xi, s.pair_slip,
                int(self.friction), self.stash_start, self.stash_other, self.stash_xi, self.stash_slip)
            if status == STATUS_LIST_OVERFLOW:
                self._grow()
                continue
            raise_for_status(status, s.step, self.dt)
            self._needs_build = False
            return


class ContactSums:
    """Raw contact sums of one configuration (see ``_core.contact_sums``)."""

    __slots__ = ("sums", "contacts_per_particle", "contact_i", "contact_j", "contact_data", "n_contacts")

    def __init__(self, sums, cpp, ci, cj, cdata, nc):
        self.sums = sums
        self.contacts_per_particle = cpp
        self.contact_i = ci
        self.contact_j = cj
        self.contact_data = cdata
        self.n_contacts = nc


def contact_sums(state: State, material: Material, with_contacts: bool = True) -> ContactSums:
    """Stress, fabric, stiffness sums and the contact list of the current state.

    The list must be valid (true after any completed ``Kernel.advance``).
    ``contact_data`` columns: l_x, l_y [m], overlap [m], f_n [N], f_t [N]
    (along t = (-n_y, n_x), on particle i), sliding (0/1).
    """
    n = state.n
    cap = state.npairs if with_contacts else 0
    out = np.zeros(S_NSIZE)
    cpp = np.zeros(n, np.int32)
    ci = np.zeros(cap, np.int32)
    cj = np.zeros(cap, np.int32)
    cdata = np.zeros((cap, 6))
    nc = _core.contact_sums(
        state.pos, state.vel, state.radius, state.pair_i, state.pair_j, state.pair_shift,
        state.npairs, state.Lx, state.Ly, float(state.box[B_LXDOT]), float(state.box[B_LYDOT]),
        material.k, material.gamma_p, int(material.clip_attractive), out, cpp, ci, cj, cdata,
        state.omega, state.pair_xi, state.pair_slip, material.k_tangential,
        material.gamma_tangential, material.mu)
    if with_contacts:
        ci, cj, cdata = ci[:nc], cj[:nc], cdata[:nc]
    return ContactSums(out, cpp, ci, cj, cdata, nc)
