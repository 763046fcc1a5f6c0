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
from .state import B_LXDOT, B_LYDOT, I_FAIL_STEP, I_FORCES_READY, I_PENDING, I_REBUILDS, State

__all__ = ["Kernel", "BoxControl", "ContactSums", "contact_sums", "contact_law"]

#: packings from this size on are walked in parallel ranges (below it a step is too
#: short for a thread team to pay off, and the serial walk keeps its exact rounding)
PARALLEL_MIN_PARTICLES = 16384
#: number of ranges of a parallel walk: a fixed split (not the thread count), so that a
#: run gives the same bits on any number of threads; up to this many threads are used
PARALLEL_CHUNKS = 8


def _aligned_zeros(shape: tuple[int, int], alignment: int) -> np.ndarray:
    """A C-contiguous float64 array of zeros whose data starts on an
    ``alignment``-byte boundary (numpy guarantees less)."""
    count = shape[0] * shape[1]
    raw = np.zeros(count + alignment // 8)
    offset = (-raw.ctypes.data % alignment) // 8
    return raw[offset:offset + count].reshape(shape)


class BoxControl:
    """Per-axis box control rows for the kernel: ``rows``, a (2, C_NSIZE)
    float64 array whose columns are the kernel's ``C_*`` slots."""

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
        self.torque = np.zeros(n)
        # a large packing is walked as PARALLEL_CHUNKS particle ranges (OpenMP threads); the
        # split depends on n only, so the results do not depend on the number of threads
        chunks = PARALLEL_CHUNKS if n >= PARALLEL_MIN_PARTICLES else 1
        self.halo = np.zeros((chunks, 3 * n if chunks > 1 else 0))
        # (x, y, v_x, v_y) per particle for the vector walk, rows on 32-byte boundaries
        # (one aligned AVX load per record)
        self.packed = _aligned_zeros((n, 4), 32)
        self.torque_i = np.zeros(n)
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
        # r_i + r_j of every listed pair, which the vector walk reads with the list (the kernel
        # writes it at each build; _pair_radii fills it for a list built elsewhere)
        self.pair_rs = np.zeros(capacity)
        self._pair_rs_of = None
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

    def _particles(self) -> _core.Particles:
        s = self.state
        return _core.Particles(pos=s.pos, vel=s.vel, acc=s.acc, ref=s.ref, radius=s.radius, invm=s.invm,
                               omega=s.omega, alpha=s.alpha, ids=s.ids)

    def _pairs(self) -> _core.Pairs:
        s = self.state
        return _core.Pairs(pair_i=s.pair_i, pair_j=s.pair_j, pair_shift=s.pair_shift, pair_start=s.pair_start,
                           pair_xi=s.pair_xi, pair_slip=s.pair_slip)

    def _workspace(self) -> _core.Workspace:
        return _core.Workspace(force=self.force, torque=self.torque, scratch=self.scratch,
                               iscratch=self.iscratch, cell_start=self.cell_start, order=self.order,
                               stash_start=self.stash_start, stash_other=self.stash_other,
                               stash_xi=self.stash_xi, stash_slip=self.stash_slip, halo=self.halo,
                               packed=self.packed, torque_i=self.torque_i, pair_rs=self._pair_radii())

    def _pair_radii(self) -> np.ndarray:
        """``pair_rs`` made valid for the state's current list: the kernel writes
        it at every build; a list it did not build (a loaded state, another
        kernel on this state) is recognised by its build count, its length
        and its arrays, and filled here with the kernel's sums, bit for bit."""
        s = self.state
        if self._pair_rs_of != self._list_key():
            n = s.npairs
            np.add(s.radius[s.pair_i[:n]], s.radius[s.pair_j[:n]], out=self.pair_rs[:n])
            self._pair_rs_of = self._list_key()
        return self.pair_rs

    def _list_key(self) -> tuple:
        s = self.state
        return (int(s.count[I_REBUILDS]), s.npairs, id(s.pair_i), id(s.pair_j), id(s.radius))

    def _law(self) -> _core.ContactLaw:
        return contact_law(self.material, self.numerics, tangential_affine=self.tangential_affine)

    def _stepping(self) -> _core.Stepping:
        return _core.Stepping(dt=self.dt, skin=self.skin, r_max=self.r_max,
                              rebuild_every_step=self.rebuild_every_step)

    def advance(self, nsteps: int, control: BoxControl) -> None:
        """Advance ``nsteps`` steps under ``control``; raises SimulationError."""
        s = self.state
        m = self.material
        done_before = s.step
        target = done_before + int(nsteps)
        force_rebuild = self._needs_build
        # the argument objects are views of the state's arrays, made at each call:
        # a list growth replaces the pair arrays, and callers may replace any array
        particles, work = self._particles(), self._workspace()
        box, law, stepping = _core.Box(box=s.box, ctrl=control.rows), self._law(), self._stepping()
        pairs = self._pairs()
        while s.step < target or force_rebuild or not s.count[I_FORCES_READY]:
            status = _core.advance(particles, pairs, box, law, stepping, work, s.count,
                                   nsteps=target - s.step, force_rebuild=force_rebuild)
            self._pair_rs_of = self._list_key()  # its builds wrote pair_rs
            force_rebuild = False
            if status == STATUS_LIST_OVERFLOW:
                self._grow()
                pairs, work = self._pairs(), self._workspace()
                # an overflow in the initial build leaves no half-done step
                force_rebuild = not s.count[I_PENDING]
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
        particles, box, law, stepping = self._particles(), _core.Box(box=s.box, ctrl=BoxControl().rows), \
            self._law(), self._stepping()
        while True:
            status = _core.build_pairs(particles, self._pairs(), box, law, stepping, self._workspace(), s.count)
            self._pair_rs_of = self._list_key()
            if status == STATUS_LIST_OVERFLOW:
                self._grow()
                continue
            raise_for_status(status, s.step, self.dt)
            self._needs_build = False
            return


def contact_law(material: Material, numerics: Numerics | None = None,
                tangential_affine: bool = True) -> _core.ContactLaw:
    """The kernel's contact law of ``material``, every field by name.

    ``numerics`` gives the overlap limit of the dynamics (the measurements
    pass none: they never test it)."""
    return _core.ContactLaw(k=material.k, gamma_p=material.gamma_p, gamma_b=material.gamma_b,
                            clip=material.clip_attractive,
                            max_overlap=numerics.max_overlap if numerics is not None else float("inf"),
                            k_t=material.k_tangential, gamma_t=material.gamma_tangential, mu=material.mu,
                            gamma_r=material.gamma_rotational, tangential_affine=tangential_affine)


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
    s = state
    particles = _core.Particles(pos=s.pos, vel=s.vel, acc=s.acc, ref=s.ref, radius=s.radius, invm=s.invm,
                                omega=s.omega, alpha=s.alpha, ids=s.ids)
    pairs = _core.Pairs(pair_i=s.pair_i, pair_j=s.pair_j, pair_shift=s.pair_shift, pair_start=s.pair_start,
                        pair_xi=s.pair_xi, pair_slip=s.pair_slip)
    record = _core.ContactRecord(sums=out, contacts_per_particle=cpp, contact_i=ci, contact_j=cj, contact_data=cdata)
    nc = _core.contact_sums(particles, pairs, state.npairs, state.box, contact_law(material), record)
    if with_contacts:
        ci, cj, cdata = ci[:nc], cj[:nc], cdata[:nc]
    return ContactSums(out, cpp, ci, cj, cdata, nc)
