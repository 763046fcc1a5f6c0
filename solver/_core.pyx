# cython: language_level=3
"""Hot loops of the periodic biaxial-box DEM: neighbour list, contact forces,
velocity-Verlet integration with box control, contact tensor sums.

The contract (status bits, slots and the typed argument classes) is declared
once in ``_core.pxd``.  Python (``solver.kernels``) validates and
preallocates; it builds the argument classes with keyword-only constructors,
which raise ``TypeError`` for a misnamed or missing field and ``ValueError``
(naming the field) for arrays of the wrong length or a frictional law
without a tangential spring.  Past the constructors nothing raises: the
loops run without the GIL on typed, C-contiguous memoryviews and return
status bits (``STATUS_*``) that ``solver.errors`` turns into exceptions with
an actionable message.

Conventions (the physics page of the documentation, sections 1-5)
-----------------------------------------------------------------
* Positions are real coordinates, unwrapped between neighbour-list builds.
  The box deforms affinely: every step, ``x <- lambda * x + v * dt`` with
  ``lambda = L(t+dt)/L(t)`` per axis, so ``v`` is the fluctuating (peculiar)
  velocity, relative to the affine flow ``x * Ldot/L``.
* A pair ``k`` of the half list stores its periodic image as integer shifts so
  that the branch vector is ``l = x_i - x_j + shift * L`` (minimum image at
  build time; valid until the next build by the displacement criterion).
* The contact normal force (eq. 5) is ``f = (k delta + gamma_p ddelta/dt) n``
  with ``ddelta/dt = -n . (v_i - v_j + D l)``, ``D = diag(Ldot/L)``: the affine
  relative velocity across periodic images is included.  ``normal_force`` is
  its one implementation, inlined into every loop.
* Friction (mu > 0, a separate force loop; mu = 0 runs the frictionless
  loop unchanged): each disk has an angular velocity ``omega`` (moment of
  inertia m r^2/2) and the contact a tangential spring ``xi`` along
  t = (-n_y, n_x), kept in ``pair_xi`` parallel to the half list and carried
  over by (min id, max id) at every rebuild (``build_list``).  See
  ``tangential_force`` for the Cundall-Strack law.
"""
from cython.parallel cimport prange
from libc.math cimport sqrt, cos, sin, exp, floor, isfinite, fabs, M_PI

cdef extern from *:
    """
    #ifndef BIAXDEM_MARCH
    #define BIAXDEM_MARCH "unknown"
    #endif
    #ifndef BIAXDEM_COMPILE_ARGS
    #define BIAXDEM_COMPILE_ARGS "unknown"
    #endif
    #ifdef __FMA__
    #define BIAXDEM_FMA 1
    #else
    #define BIAXDEM_FMA 0
    #endif
    #ifdef __AVX2__
    #define BIAXDEM_AVX2 1
    #else
    #define BIAXDEM_AVX2 0
    #endif
    #ifdef __AVX512F__
    #define BIAXDEM_AVX512F 1
    #else
    #define BIAXDEM_AVX512F 0
    #endif
    #ifndef BIAXDEM_OPENMP
    #define BIAXDEM_OPENMP 0
    #endif
    #ifndef BIAXDEM_PGO
    #define BIAXDEM_PGO 0
    #endif
    #ifdef __VERSION__
    #define BIAXDEM_COMPILER __VERSION__
    #else
    #define BIAXDEM_COMPILER "unknown"
    #endif
    """
    const char* BIAXDEM_MARCH
    const char* BIAXDEM_COMPILE_ARGS
    const char* BIAXDEM_COMPILER
    int BIAXDEM_FMA
    int BIAXDEM_AVX2
    int BIAXDEM_AVX512F
    int BIAXDEM_OPENMP
    int BIAXDEM_PGO

cdef extern from *:
    """
    #ifdef _OPENMP
    #include <omp.h>
    static void biaxdem_set_threads(int n) { omp_set_num_threads(n); }
    static int biaxdem_max_threads(void) { return omp_get_max_threads(); }
    #else
    static void biaxdem_set_threads(int n) { (void)n; }
    static int biaxdem_max_threads(void) { return 1; }
    #endif
    """
    void biaxdem_set_threads(int n) noexcept nogil
    int biaxdem_max_threads() noexcept nogil


cdef int _vector_walk_on = 1


def set_vector_walk(bint on):
    """Let the walks run four pairs per AVX2 vector (the default where the
    build has them, ``build_info()['vector_walk']``) or force the scalar
    walks.  Both round alike, so this changes the speed only; the switch
    exists so that the tests can hold the two to the same bits in one build."""
    global _vector_walk_on
    _vector_walk_on = on


def set_num_threads(int n):
    """Threads of the parallel walk of a large packing (OpenMP's
    omp_set_num_threads; the default is OMP_NUM_THREADS or the cores).  The
    results do not depend on it.  A no-op in a build without OpenMP."""
    if n < 1:
        raise ValueError(f"threads = {n}: must be >= 1")
    biaxdem_set_threads(n)


def max_threads():
    """Threads a parallel walk would use now (1 without OpenMP)."""
    return biaxdem_max_threads()


def build_info():
    """How this kernel was compiled: ``march`` (BIAXDEM_MARCH), the compile
    arguments, the compiler's version string and the instruction-set
    features the compiler targeted (FMA changes rounding: two builds agree
    bit for bit only with the same compiler and features), and whether the
    frictionless walk runs four pairs per AVX2 vector (``vector_walk``; it
    rounds as the scalar walk does), how many pairs the frictional law takes
    per vector (``friction_lanes``: 8 with AVX-512, 4 with AVX2, 1 scalar;
    the same bits in every case), the order of the stress sums
    (``stress_sums``) and whether the build was profile-guided (``pgo``:
    the same arithmetic, another layout of the machine code; see setup.py)."""
    return {"march": BIAXDEM_MARCH.decode(), "compile_args": BIAXDEM_COMPILE_ARGS.decode(),
            "compiler": BIAXDEM_COMPILER.decode(), "fma": bool(BIAXDEM_FMA), "avx2": bool(BIAXDEM_AVX2),
            "avx512f": bool(BIAXDEM_AVX512F), "openmp": bool(BIAXDEM_OPENMP),
            "vector_walk": bool(BX_HAVE_AVX2), "friction_lanes": (8 if BX_HAVE_AVX512 else 4) if BX_HAVE_AVX2 else 1,
            "stress_sums": STRESS_SUMS, "pgo": bool(BIAXDEM_PGO)}


#: the order in which the force walks add the contact stress: four interleaved partial
#: sums (pair index mod 4 within a range), added ((s0 + s1) + s2) + s3; kernels before
#: this order summed sequentially (their build_info has no such key)
STRESS_SUMS = "four interleaved partial sums"


def same_arithmetic(a, b):
    """True when two ``build_info()`` dicts round alike (compiler,
    instruction-set features and the kernel's stress-sum order equal; the
    spelling of -march may differ)."""
    keys = ("compiler", "fma", "avx2", "avx512f", "stress_sums")
    return all(a.get(k) == b.get(k) for k in keys)


# ----------------------------------------------------------------- the typed arguments

cdef inline void _need_length(str name, Py_ssize_t got, Py_ssize_t want) except *:
    if got != want:
        raise ValueError(f"{name} has length {got}, expected {want}")


cdef class ContactLaw:
    """IN: the contact law and damping (see ``contact_law_t`` in _core.pxd).

    Every field is keyword-only and required, so that two fields cannot be
    swapped unnoticed; ``mu > 0`` needs ``k_t > 0``.
    """

    def __init__(self, *, double k, double gamma_p, double gamma_b, bint clip, double max_overlap,
                 double k_t, double gamma_t, double mu, double gamma_r, bint tangential_affine=True):
        if mu > 0.0 and k_t <= 0.0:
            raise ValueError(f"k_t = {k_t} N/m: a frictional law (mu = {mu}) needs k_t > 0")
        self.c.k = k
        self.c.gamma_p = gamma_p
        self.c.gamma_b = gamma_b
        self.c.clip = clip
        self.c.max_overlap = max_overlap
        self.c.k_t = k_t
        self.c.gamma_t = gamma_t
        self.c.mu = mu
        self.c.gamma_r = gamma_r
        self.c.friction = mu > 0.0
        self.c.tangential_affine = tangential_affine

    def as_dict(self):
        """The fields as the kernel sees them (for messages and tests)."""
        return dict(k=self.c.k, gamma_p=self.c.gamma_p, gamma_b=self.c.gamma_b, clip=bool(self.c.clip),
                    max_overlap=self.c.max_overlap, k_t=self.c.k_t, gamma_t=self.c.gamma_t, mu=self.c.mu,
                    gamma_r=self.c.gamma_r, tangential_affine=bool(self.c.tangential_affine))


cdef class Stepping:
    """IN: time step [s], Verlet skin [m], the radius the cells are sized for
    [m], and the test switch that rebuilds the list at every step."""

    def __init__(self, *, double dt, double skin, double r_max, bint rebuild_every_step=False):
        if not dt > 0.0:
            raise ValueError(f"dt = {dt} s: the time step must be > 0")
        self.c.dt = dt
        self.c.skin = skin
        self.c.r_max = r_max
        self.c.rebuild_every_step = rebuild_every_step


cdef class Particles:
    """INOUT: the per-particle arrays of one state (see _core.pxd), all of
    length n; the kernel permutes them together at every list build."""

    def __init__(self, *, double[:, ::1] pos, double[:, ::1] vel, double[:, ::1] acc,
                 double[:, ::1] ref, double[::1] radius, double[::1] invm, double[::1] omega,
                 double[::1] alpha, long long[::1] ids):
        self.n = pos.shape[0]
        for name, got in (("vel", vel.shape[0]), ("acc", acc.shape[0]), ("ref", ref.shape[0]),
                          ("radius", radius.shape[0]), ("invm", invm.shape[0]), ("omega", omega.shape[0]),
                          ("alpha", alpha.shape[0]), ("ids", ids.shape[0])):
            _need_length(name, got, self.n)
        if pos.shape[1] != 2 or vel.shape[1] != 2 or acc.shape[1] != 2 or ref.shape[1] != 2:
            raise ValueError("pos, vel, acc and ref must have shape (n, 2)")
        if self.n == 0:
            raise ValueError("pos holds no particle")
        self.pos = pos
        self.vel = vel
        self.acc = acc
        self.ref = ref
        self.radius = radius
        self.invm = invm
        self.omega = omega
        self.alpha = alpha
        self.ids = ids


cdef class Pairs:
    """INOUT: the half Verlet list of n particles with room for ``capacity``
    pairs, and the spring history parallel to it."""

    def __init__(self, *, int[::1] pair_i, int[::1] pair_j, signed char[:, ::1] pair_shift,
                 int[::1] pair_start, double[::1] pair_xi, signed char[::1] pair_slip):
        self.capacity = pair_i.shape[0]
        for name, got in (("pair_j", pair_j.shape[0]), ("pair_shift", pair_shift.shape[0]),
                          ("pair_xi", pair_xi.shape[0]), ("pair_slip", pair_slip.shape[0])):
            _need_length(name, got, self.capacity)
        if pair_shift.shape[1] != 2:
            raise ValueError("pair_shift must have shape (capacity, 2)")
        self.pair_i = pair_i
        self.pair_j = pair_j
        self.pair_shift = pair_shift
        self.pair_start = pair_start
        self.pair_xi = pair_xi
        self.pair_slip = pair_slip


cdef class Box:
    """The box state vector (INOUT, ``B_*`` slots) and the per-axis control
    rows (IN, ``C_*`` slots)."""

    def __init__(self, *, double[::1] box, const double[:, ::1] ctrl):
        _need_length("box", box.shape[0], B_NSIZE)
        if ctrl.shape[0] != 2 or ctrl.shape[1] != C_NSIZE:
            raise ValueError(f"ctrl has shape ({ctrl.shape[0]}, {ctrl.shape[1]}), expected (2, {C_NSIZE})")
        self.box = box
        self.ctrl = ctrl


cdef class Workspace:
    """OUT: the kernel's scratch buffers for n particles, ``cells`` cells
    and a stash of ``capacity`` contacts (see _core.pxd)."""

    def __init__(self, *, double[:, ::1] force, double[::1] torque, double[:, ::1] scratch,
                 long long[::1] iscratch, int[::1] cell_start, int[::1] order, int[::1] stash_start,
                 long long[::1] stash_other, double[::1] stash_xi, signed char[::1] stash_slip,
                 double[:, ::1] halo, double[:, ::1] packed, double[::1] torque_i, double[::1] pair_rs):
        cdef Py_ssize_t n = force.shape[0]
        _need_length("torque_i", torque_i.shape[0], n)
        if packed.shape[0] != n or packed.shape[1] != 4:
            raise ValueError(f"packed has shape ({packed.shape[0]}, {packed.shape[1]}), expected ({n}, 4)")
        for name, got in (("torque", torque.shape[0]), ("scratch", scratch.shape[0]),
                          ("order", order.shape[0]), ("stash_start", stash_start.shape[0] - 1)):
            _need_length(name, got, n)
        if iscratch.shape[0] < n or iscratch.shape[0] < cell_start.shape[0] - 1:
            raise ValueError("iscratch must hold max(n, cells) entries")
        _need_length("stash_xi", stash_xi.shape[0], stash_other.shape[0])
        _need_length("stash_slip", stash_slip.shape[0], stash_other.shape[0])
        if not 1 <= halo.shape[0] <= MAX_CHUNKS or (halo.shape[0] > 1 and halo.shape[1] < 3 * n):
            raise ValueError(f"halo has shape ({halo.shape[0]}, {halo.shape[1]}): expected (1, any) or "
                             f"(chunks, >= 3 n) with 2 <= chunks <= {MAX_CHUNKS}")
        self.halo = halo
        self.packed = packed
        self.torque_i = torque_i
        self.pair_rs = pair_rs
        self.force = force
        self.torque = torque
        self.scratch = scratch
        self.iscratch = iscratch
        self.cell_start = cell_start
        self.order = order
        self.stash_start = stash_start
        self.stash_other = stash_other
        self.stash_xi = stash_xi
        self.stash_slip = stash_slip


cdef class ContactRecord:
    """OUT: the buffers ``contact_sums`` fills: ``sums`` (S_NSIZE),
    ``contacts_per_particle`` (n) and the contact list (``contact_i``,
    ``contact_j``, ``contact_data`` of one capacity; 0 for the sums only)."""

    def __init__(self, *, double[::1] sums, int[::1] contacts_per_particle, int[::1] contact_i,
                 int[::1] contact_j, double[:, ::1] contact_data):
        _need_length("sums", sums.shape[0], S_NSIZE)
        _need_length("contact_j", contact_j.shape[0], contact_i.shape[0])
        _need_length("contact_data", contact_data.shape[0], contact_i.shape[0])
        if contact_data.shape[1] != 6:
            raise ValueError("contact_data must have 6 columns")
        self.sums = sums
        self.contacts_per_particle = contacts_per_particle
        self.contact_i = contact_i
        self.contact_j = contact_j
        self.contact_data = contact_data


# ----------------------------------------------------------------- box control

cdef inline void strain_leg(const double[:, ::1] ctrl, int a, double t,
                            double* L, double* Ldot) noexcept nogil:
    """Box length and rate of a strain-controlled axis at time t.

    eps(t) = eps0 + deps * (1 - cos(pi tau))/2 (half cosine, docs/physics.md eq. (8b)) or
    eps0 + deps * tau (linear), tau = (t - t0)/T clipped to [0, 1];
    L = Lref * exp(-eps): logarithmic strain, compression positive.
    """
    cdef double T = ctrl[a, C_T]
    cdef double tau = (t - ctrl[a, C_T0]) / T
    cdef double eps, epsdot
    if tau <= 0.0:
        eps = ctrl[a, C_EPS0]
        epsdot = 0.0
    elif tau >= 1.0:
        eps = ctrl[a, C_EPS0] + ctrl[a, C_DEPS]
        epsdot = 0.0
    elif ctrl[a, C_PROFILE] == PROFILE_HALF_COSINE:
        eps = ctrl[a, C_EPS0] + ctrl[a, C_DEPS] * 0.5 * (1.0 - cos(M_PI * tau))
        epsdot = ctrl[a, C_DEPS] * 0.5 * M_PI / T * sin(M_PI * tau)
    else:
        eps = ctrl[a, C_EPS0] + ctrl[a, C_DEPS] * tau
        epsdot = ctrl[a, C_DEPS] / T
    L[0] = ctrl[a, C_LREF] * exp(-eps)
    Ldot[0] = -L[0] * epsdot




# ----------------------------------------------------------------- neighbour list

cdef inline int _row_rank(int cy, int ncy, int folded) noexcept nogil:
    """Memory rank of cell row ``cy``: cy itself, or, ``folded``, the rows
    of the periodic ring interleaved from both ends, 0, ncy-1, 1, ncy-2, ...
    (rank 2 cy below the middle, 2 (ncy-1-cy) + 1 above), so that the rows
    on either side of every row, the periodic seam included, are at most
    two ranks away."""
    if not folded:
        return cy
    return 2 * cy if 2 * cy < ncy else 2 * (ncy - 1 - cy) + 1


cdef inline int _rank_row(int rank, int ncy, int folded) noexcept nogil:
    """The cell row of memory rank ``rank`` (inverse of ``_row_rank``)."""
    if not folded:
        return rank
    return rank // 2 if rank % 2 == 0 else ncy - 1 - rank // 2


cdef int build_list(Particles P, Pairs L, Box B, Workspace W, const stepping_t* st,
                    long long[::1] count, int friction) noexcept nogil:
    """Sort particles by cell and rebuild the half Verlet list.

    Particles are wrapped into the box and reordered by cell (counting sort,
    stable) so that neighbours are close in memory; `ids` follows them.  A pair
    (i < j) is listed if |l| < r_i + r_j + skin.  The cell size is at least the
    list cutoff 2 r_max + skin; with fewer than three cells along an axis only
    the distinct neighbour cells are visited, so no pair is counted twice
    (the small-box rule of MDAnalysis' nsgrid).  Returns a status.

    Cell rows are stored in row order, except for a walk split into
    particle ranges (``W.halo`` with more than one row: n >=
    PARALLEL_MIN_PARTICLES), where they are folded (``_row_rank``): in row
    order the pairs across the periodic seam in y join the first cell row
    to the last, so the first range's halo spans nearly all n particles
    (zeroed and added in at every step: about 7 % of a step at 1e6
    disks); folded, every pair's j lies within a few cell rows of i.  The
    order changes the force sums' order (round-off), so packings walked in
    one range keep row order, bit for bit.

    With ``friction``, the tangential spring history belongs to the contact,
    not to the list slot: before the reorder, the pairs with a non-zero
    spring are stashed by (lo, hi) = (min id, max id), counting-sorted by lo
    (``stash_start`` is the CSR offset over lo); after the build each new
    pair looks its key up among the few entries of its lo (a new pair starts
    at zero).  ``count[I_STASHED]`` keeps the stash across a list overflow,
    so the retried build does not stash the half-written list.
    """
    cdef double[:, ::1] pos = P.pos
    cdef double[:, ::1] ref = P.ref
    cdef double[::1] radius = P.radius
    cdef long long[::1] ids = P.ids
    cdef double[::1] box = B.box
    cdef int[::1] cell_start = W.cell_start
    cdef int[::1] order = W.order
    cdef long long[::1] iscratch = W.iscratch
    cdef int[::1] pair_i = L.pair_i
    cdef int[::1] pair_j = L.pair_j
    cdef int[::1] pair_start = L.pair_start
    cdef signed char[:, ::1] pair_shift = L.pair_shift
    cdef double[::1] pair_xi = L.pair_xi
    cdef signed char[::1] pair_slip = L.pair_slip
    cdef double[::1] pair_rs = W.pair_rs
    cdef double skin = st.skin
    cdef Py_ssize_t n = P.n
    cdef double Lx = box[B_LX], Ly = box[B_LY]
    cdef double cut = 2.0 * st.r_max + skin
    cdef int ncx = <int>(Lx / cut), ncy = <int>(Ly / cut)
    cdef int ncell, c, cx, cy, ox, oy, nox, noy, c2, a, b, q, kk
    cdef int offx[3]
    cdef int offy[3]
    cdef Py_ssize_t i, j, ii, jj, npairs = 0, cap = pair_i.shape[0]
    cdef double dx, dy, rc, d2, x, y
    cdef signed char sx, sy
    cdef long long lo, hi, idi, idj
    # a walk split into ranges (frictionless or frictional) folds its rows; one range keeps row order
    cdef int folded = W.halo.shape[0] > 1, rank
    if Lx < 2.0 * cut or Ly < 2.0 * cut:
        return STATUS_BOX_TOO_SMALL
    if friction and count[I_STASHED] == 0:
        _stash_history(ids, L, count[I_NPAIRS], W)
        count[I_STASHED] = 1
    ncell = ncx * ncy
    if ncell + 1 > cell_start.shape[0]:
        # more cells than the buffer: use coarser cells (still >= cut)
        while ncx * ncy + 1 > cell_start.shape[0]:
            if ncx >= ncy:
                ncx = ncx // 2
            else:
                ncy = ncy // 2
        ncell = ncx * ncy
    # wrap into [0, L) and assign cells; `order` first holds the cell index
    for i in range(n):
        x = pos[i, 0] - Lx * floor(pos[i, 0] / Lx)
        y = pos[i, 1] - Ly * floor(pos[i, 1] / Ly)
        if x >= Lx:
            x = 0.0
        if y >= Ly:
            y = 0.0
        pos[i, 0] = x
        pos[i, 1] = y
        cx = <int>(x / Lx * ncx)
        cy = <int>(y / Ly * ncy)
        if cx >= ncx:
            cx = ncx - 1
        if cy >= ncy:
            cy = ncy - 1
        order[i] = _row_rank(cy, ncy, folded) * ncx + cx
    for c in range(ncell + 1):
        cell_start[c] = 0
    for i in range(n):
        cell_start[order[i] + 1] += 1
    for c in range(ncell):
        cell_start[c + 1] += cell_start[c]
    # destination index of each particle (stable counting sort); iscratch as cursor
    for c in range(ncell):
        iscratch[c] = cell_start[c]
    for i in range(n):
        c = order[i]
        order[i] = <int>iscratch[c]
        iscratch[c] += 1
    # permute the per-particle arrays: new[order[i]] = old[i]
    _permute2(pos, W.scratch, order)
    _permute2(P.vel, W.scratch, order)
    _permute2(P.acc, W.scratch, order)
    _permute1(radius, W.scratch, order)
    _permute1(P.invm, W.scratch, order)
    _permute1(P.omega, W.scratch, order)
    _permute1(P.alpha, W.scratch, order)
    for i in range(n):
        iscratch[order[i]] = ids[i]
    for i in range(n):
        ids[i] = iscratch[i]
    for i in range(n):
        ref[i, 0] = pos[i, 0]
        ref[i, 1] = pos[i, 1]
    # distinct neighbour offsets along each axis
    if ncx >= 3:
        nox = 3; offx[0] = -1; offx[1] = 0; offx[2] = 1
    elif ncx == 2:
        nox = 2; offx[0] = 0; offx[1] = 1
    else:
        nox = 1; offx[0] = 0
    if ncy >= 3:
        noy = 3; offy[0] = -1; offy[1] = 0; offy[2] = 1
    elif ncy == 2:
        noy = 2; offy[0] = 0; offy[1] = 1
    else:
        noy = 1; offy[0] = 0
    # particles are now sorted by cell, so visiting cells in order visits i in
    # increasing order: the list comes out grouped by i (CSR, pair_start)
    for rank in range(ncy):
        cy = _rank_row(rank, ncy, folded)
        for cx in range(ncx):
            c = rank * ncx + cx
            for i in range(cell_start[c], cell_start[c + 1]):
                pair_start[i] = <int>npairs
                for a in range(noy):
                    for b in range(nox):
                        c2 = (_row_rank((cy + offy[a] + ncy) % ncy, ncy, folded) * ncx
                              + (cx + offx[b] + ncx) % ncx)
                        for j in range(cell_start[c2], cell_start[c2 + 1]):
                            if j <= i:
                                continue
                            dx = pos[i, 0] - pos[j, 0]
                            dy = pos[i, 1] - pos[j, 1]
                            sx = 0
                            sy = 0
                            if dx > 0.5 * Lx:
                                dx -= Lx
                                sx = -1
                            elif dx < -0.5 * Lx:
                                dx += Lx
                                sx = 1
                            if dy > 0.5 * Ly:
                                dy -= Ly
                                sy = -1
                            elif dy < -0.5 * Ly:
                                dy += Ly
                                sy = 1
                            rc = radius[i] + radius[j] + skin
                            d2 = dx * dx + dy * dy
                            if d2 < rc * rc:
                                if npairs >= cap:
                                    count[I_NPAIRS] = npairs
                                    return STATUS_LIST_OVERFLOW
                                pair_i[npairs] = <int>i
                                pair_j[npairs] = <int>j
                                pair_shift[npairs, 0] = sx
                                pair_shift[npairs, 1] = sy
                                pair_rs[npairs] = radius[i] + radius[j]
                                npairs += 1
    pair_start[n] = <int>npairs
    count[I_NPAIRS] = npairs
    count[I_REBUILDS] += 1
    if friction:
        for kk in range(npairs):
            idi = ids[pair_i[kk]]
            idj = ids[pair_j[kk]]
            lo = idi if idi < idj else idj
            hi = idj if idi < idj else idi
            pair_xi[kk] = 0.0
            pair_slip[kk] = 0
            for q in range(W.stash_start[lo], W.stash_start[lo + 1]):
                if W.stash_other[q] == hi:
                    pair_xi[kk] = W.stash_xi[q]
                    pair_slip[kk] = W.stash_slip[q]
                    break
        count[I_STASHED] = 0
    box[B_LX_BUILD] = Lx
    box[B_LY_BUILD] = Ly
    return STATUS_OK




cdef void _stash_history(const long long[::1] ids, Pairs L, Py_ssize_t npairs,
                         Workspace W) noexcept nogil:
    """Counting sort of the pairs with a non-zero spring by lo = min id:
    entries of lo are stash_start[lo]:stash_start[lo+1], holding hi = max id,
    the spring and the sliding flag (``W.order`` serves as the cursor: the
    build overwrites it afterwards)."""
    cdef Py_ssize_t n = ids.shape[0]
    cdef const int[::1] pair_i = L.pair_i
    cdef const int[::1] pair_j = L.pair_j
    cdef const double[::1] pair_xi = L.pair_xi
    cdef const signed char[::1] pair_slip = L.pair_slip
    cdef int[::1] stash_start = W.stash_start
    cdef int[::1] cursor = W.order
    cdef long long[::1] stash_other = W.stash_other
    cdef double[::1] stash_xi = W.stash_xi
    cdef signed char[::1] stash_slip = W.stash_slip
    cdef Py_ssize_t p, c
    cdef long long a, b, lo
    cdef int q
    for c in range(n + 1):
        stash_start[c] = 0
    for p in range(npairs):
        if pair_xi[p] != 0.0:
            a = ids[pair_i[p]]
            b = ids[pair_j[p]]
            stash_start[(a if a < b else b) + 1] += 1
    for c in range(n):
        stash_start[c + 1] += stash_start[c]
    for c in range(n):
        cursor[c] = stash_start[c]
    for p in range(npairs):
        if pair_xi[p] != 0.0:
            a = ids[pair_i[p]]
            b = ids[pair_j[p]]
            lo = a if a < b else b
            q = cursor[lo]
            cursor[lo] += 1
            stash_other[q] = b if a < b else a
            stash_xi[q] = pair_xi[p]
            stash_slip[q] = pair_slip[p]



cdef inline void _permute2(double[:, ::1] arr, double[:, ::1] scratch,
                           const int[::1] order) noexcept nogil:
    cdef Py_ssize_t i, n = arr.shape[0]
    for i in range(n):
        scratch[order[i], 0] = arr[i, 0]
        scratch[order[i], 1] = arr[i, 1]
    for i in range(n):
        arr[i, 0] = scratch[i, 0]
        arr[i, 1] = scratch[i, 1]


cdef inline void _permute1(double[::1] arr, double[:, ::1] scratch,
                           const int[::1] order) noexcept nogil:
    cdef Py_ssize_t i, n = arr.shape[0]
    for i in range(n):
        scratch[order[i], 0] = arr[i]
    for i in range(n):
        arr[i] = scratch[i, 0]




# ----------------------------------------------------------------- contact forces

cdef inline double normal_force(double dx, double dy, double d2, double dvx, double dvy,
                                double rs, double k, double gamma_p, int clip,
                                double* nx, double* ny, double* delta) noexcept nogil:
    """Normal force of a pair in contact (eq. 5), positive when repulsive.

    (dx, dy) = l, the branch vector from j to i with d2 = |l|^2 < rs^2;
    (dvx, dvy) = v_i - v_j + D l, the relative velocity with its affine part.
    f_n = k delta + gamma_p d(delta)/dt with delta = rs - |l| and
    d(delta)/dt = -n . (dvx, dvy); clipped at zero if ``clip``.  Writes the
    unit normal n = l/|l| and the overlap.  The one place of the force law:
    both force loops and the measurements call it (inlined).
    """
    cdef double d = sqrt(d2)
    cdef double inv = 1.0 / d
    cdef double fn
    nx[0] = dx * inv
    ny[0] = dy * inv
    delta[0] = rs - d
    fn = k * delta[0] - gamma_p * (dvx * nx[0] + dvy * ny[0])
    if clip and fn < 0.0:
        fn = 0.0
    return fn


cdef enum:
    MAX_CHUNKS = 16     # largest number of particle ranges of a parallel force pass


cdef inline Py_ssize_t _chunk_start(Py_ssize_t n, Py_ssize_t nchunks, Py_ssize_t c) noexcept nogil:
    return (n * c) // nchunks


cdef Py_ssize_t _halo_extent(const int* pair_j, const int* pair_start, Py_ssize_t i0, Py_ssize_t i1) noexcept nogil:
    """Largest j of the pairs of particles i0 .. i1-1 (i1 - 1 if none):
    the other end of a pair can lie beyond the range, never before it."""
    cdef Py_ssize_t p, top = i1 - 1
    for p in range(pair_start[i0], pair_start[i1]):
        if pair_j[p] > top:
            top = pair_j[p]
    return top


cdef extern from *:
    """
    /* The frictionless walk, four pairs per AVX2 vector (built only where the
       compiler targets AVX2: -march=native on such a CPU; elsewhere
       BX_HAVE_AVX2 is 0 and the scalar walk runs).  The pairs of a range
       are taken in list order, four at a time, two groups per turn of the
       loop (no copy of the look-ahead between turns): the i and j records
       (x, y, v_x, v_y) are one 32-byte load each from ``packed`` and are
       transposed into lanes (bx_geom4_of); every lane evaluates the scalar force law with
       the same expressions and contractions, so it rounds as the scalar walk
       does; then, lane by lane in list order, +f goes to ``fi`` at i and -f
       to ``fj`` at j (or the halo past the range); f . l goes to four
       interleaved partial stress sums (pair index mod 4 within the range, one
       vector fused multiply-add per four pairs; a single sequential chain of
       them bound the walk by its latency), which the scalar walk keeps in the
       same order.  With fi added to fj at the end that is the scalar walk's
       sum order exactly (see _normal_forces_range), so both give the same
       bits. */
    #if defined(__AVX2__) && defined(__FMA__)
    #include <immintrin.h>
    #define BX_HAVE_AVX2 1
    typedef double bx_v4d __attribute__((vector_size(32)));

    /* The first stage of the walks, for four listed pairs p .. p+3: their
       i and j records, four 32-byte loads each, transposed into lanes; the
       branch vectors (x_i - x_j + shift L, y ...), their squared lengths,
       lengths and inverse lengths, and the velocity differences v_i - v_j,
       with the scalar law's expressions.  The walks compute it one group
       ahead, so that the latency of the loads, the square root and the
       division is hidden behind the previous group's force law; indices are
       widened to 64 bits once, where they are loaded (an int index took two
       more instructions at each of its three uses: the walks are bound by
       their instruction count, measured). */
    typedef struct { bx_v4d dx, dy, d2, d, inv, rvx, rvy; } bx_geom4;

    /* the four (x, y, v_x, v_y) records idx[0..3] as lanes */
    static inline __attribute__((always_inline)) void bx_records4(const double* restrict packed,
                                                                 const int* restrict idx, bx_v4d* x, bx_v4d* y,
                                                                 bx_v4d* vx, bx_v4d* vy)
    {
        const ptrdiff_t a = idx[0], b = idx[1], c = idx[2], e = idx[3];
        __m256d r0 = _mm256_loadu_pd(packed + 4 * a), r1 = _mm256_loadu_pd(packed + 4 * b);
        __m256d r2 = _mm256_loadu_pd(packed + 4 * c), r3 = _mm256_loadu_pd(packed + 4 * e);
        /* (x0, x1, u0, u1), (y0, y1, v0, v1), then the same of records 2 and 3 */
        __m256d t0 = _mm256_unpacklo_pd(r0, r1), t1 = _mm256_unpackhi_pd(r0, r1);
        __m256d t2 = _mm256_unpacklo_pd(r2, r3), t3 = _mm256_unpackhi_pd(r2, r3);
        *x = (bx_v4d)_mm256_permute2f128_pd(t0, t2, 0x20);
        *vx = (bx_v4d)_mm256_permute2f128_pd(t0, t2, 0x31);
        *y = (bx_v4d)_mm256_permute2f128_pd(t1, t3, 0x20);
        *vy = (bx_v4d)_mm256_permute2f128_pd(t1, t3, 0x31);
    }

    static inline __attribute__((always_inline)) bx_geom4 bx_geom4_of(
        const double* restrict packed, const int* restrict pair_i, const int* restrict pair_j,
        const signed char* restrict shift, ptrdiff_t p, double Lx, double Ly)
    {
        static const unsigned char lanes_[16] = {0, 2, 4, 6, 1, 3, 5, 7, 8, 9, 10, 11, 12, 13, 14, 15};
        bx_geom4 g;
        bx_v4d xi, yi, xj, yj, vxi, vyi, vxj, vyj;
        bx_records4(packed, pair_i + p, &xi, &yi, &vxi, &vyi);
        bx_records4(packed, pair_j + p, &xj, &yj, &vxj, &vyj);
        long long sh;
        __builtin_memcpy(&sh, shift + 2 * p, 8);
        __m128i s8 = _mm_shuffle_epi8(_mm_cvtsi64_si128(sh), _mm_loadu_si128((const __m128i*)lanes_));
        bx_v4d sx = (bx_v4d)_mm256_cvtepi32_pd(_mm_cvtepi8_epi32(s8));   /* x shifts, then y shifts */
        bx_v4d sy = (bx_v4d)_mm256_cvtepi32_pd(_mm_cvtepi8_epi32(_mm_srli_si128(s8, 4)));
        g.dx = xi - xj + sx * Lx;
        g.dy = yi - yj + sy * Ly;
        g.d2 = g.dx * g.dx + g.dy * g.dy;
        g.d = (bx_v4d)_mm256_sqrt_pd((__m256d)g.d2);
        g.inv = 1.0 / g.d;
        g.rvx = vxi - vxj;
        g.rvy = vyi - vyj;
        return g;
    }

    /* +f to the accumulator at i, -f to j (or the halo past the range) */
    static inline __attribute__((always_inline)) void bx_lane_forces(double* restrict fi, double* restrict fj,
                                                                     double* restrict halo, int with_halo,
                                                                     ptrdiff_t i1, ptrdiff_t i, ptrdiff_t j, __m128d f)
    {
        double* t = (!with_halo || j < i1) ? fj + 2 * j : halo + 2 * (j - i1);
        _mm_storeu_pd(fi + 2 * i, _mm_add_pd(_mm_loadu_pd(fi + 2 * i), f));
        _mm_storeu_pd(t, _mm_sub_pd(_mm_loadu_pd(t), f));
    }

    /* the second stage: the force law of one group of four pairs from its
       geometry, the forces added lane by lane in list order, the stress sums;
       returns the mask of the lanes in contact beyond the overlap limit */
    static inline __attribute__((always_inline)) int bx_group_forces(
        const int with_halo, const bx_geom4* g, const double* restrict pair_rs, const int* restrict pair_i,
        const int* restrict pair_j, ptrdiff_t p, ptrdiff_t i1, double Dx, double Dy, double k, double gamma_p,
        int clip, double overlap_limit, double* restrict fi, double* restrict fj, double* restrict halo,
        __m256d* vsx, __m256d* vsy)
    {
        /* the scalar force law, lane-wise (normal_force); r_i + r_j from the list */
        const bx_v4d dx = g->dx, dy = g->dy, d2 = g->d2, d = g->d, inv = g->inv;
        const bx_v4d rs = (bx_v4d)_mm256_loadu_pd(pair_rs + p);
        bx_v4d dvx = g->rvx + Dx * dx;
        bx_v4d dvy = g->rvy + Dy * dy;
        bx_v4d nx = dx * inv;
        bx_v4d ny = dy * inv;
        bx_v4d delta = rs - d;
        bx_v4d fn = k * delta - gamma_p * (dvx * nx + dvy * ny);
        __m256d fnv = (__m256d)fn;
        if (clip)
            fnv = _mm256_blendv_pd(fnv, _mm256_setzero_pd(), _mm256_cmp_pd(fnv, _mm256_setzero_pd(), _CMP_LT_OQ));
        __m256d touching = _mm256_cmp_pd((__m256d)d2, (__m256d)(rs * rs), _CMP_NGE_UQ);  /* !(d2 >= rs^2) */
        fn = (bx_v4d)_mm256_and_pd(fnv, touching);   /* a listed pair out of contact adds +0 */
        bx_v4d fx = fn * nx;
        bx_v4d fy = fn * ny;
        __m256d l0 = _mm256_unpacklo_pd((__m256d)fx, (__m256d)fy);   /* (fx0, fy0, fx2, fy2) */
        __m256d l1 = _mm256_unpackhi_pd((__m256d)fx, (__m256d)fy);   /* (fx1, fy1, fx3, fy3) */
        const ptrdiff_t a0 = pair_i[p], a1 = pair_i[p + 1], a2 = pair_i[p + 2], a3 = pair_i[p + 3];
        const ptrdiff_t b0 = pair_j[p], b1 = pair_j[p + 1], b2 = pair_j[p + 2], b3 = pair_j[p + 3];
        bx_lane_forces(fi, fj, halo, with_halo, i1, a0, b0, _mm256_castpd256_pd128(l0));
        bx_lane_forces(fi, fj, halo, with_halo, i1, a1, b1, _mm256_castpd256_pd128(l1));
        bx_lane_forces(fi, fj, halo, with_halo, i1, a2, b2, _mm256_extractf128_pd(l0, 1));
        bx_lane_forces(fi, fj, halo, with_halo, i1, a3, b3, _mm256_extractf128_pd(l1, 1));
        *vsx = _mm256_fmadd_pd((__m256d)fx, (__m256d)dx, *vsx);   /* the stress sums in four lanes */
        *vsy = _mm256_fmadd_pd((__m256d)fy, (__m256d)dy, *vsy);
        return _mm256_movemask_pd(_mm256_and_pd(touching, _mm256_cmp_pd((__m256d)delta,
                                                (__m256d)(overlap_limit * rs), _CMP_GT_OQ)));
    }

    static inline __attribute__((always_inline)) int bx_walk_avx2_impl(
        const int with_halo, const double* restrict packed, const double* restrict pos,
        const double* restrict vel, const double* restrict radius, const double* restrict pair_rs,
        const int* restrict pair_i, const int* restrict pair_j, const signed char* restrict shift,
        ptrdiff_t p0, ptrdiff_t p1,
        ptrdiff_t i1, double Lx, double Ly, double Dx, double Dy, double k, double gamma_p, int clip,
        double overlap_limit, double* restrict fi, double* restrict fj, double* restrict halo,
        double* sums, ptrdiff_t* worst)
    {
        __m256d vsx = _mm256_setzero_pd(), vsy = _mm256_setzero_pd();
        double sx4[4], sy4[4];
        int status = 0;
        ptrdiff_t p = p0;
        bx_geom4 ga, gb;
        if (p + 4 <= p1)
            ga = bx_geom4_of(packed, pair_i, pair_j, shift, p, Lx, Ly);
        /* two groups per turn, each one's geometry a group ahead of its forces */
        for (; p + 12 <= p1; p += 8) {
            gb = bx_geom4_of(packed, pair_i, pair_j, shift, p + 4, Lx, Ly);
            int oa = bx_group_forces(with_halo, &ga, pair_rs, pair_i, pair_j, p, i1, Dx, Dy, k, gamma_p, clip,
                                     overlap_limit, fi, fj, halo, &vsx, &vsy);
            ga = bx_geom4_of(packed, pair_i, pair_j, shift, p + 8, Lx, Ly);
            int ob = bx_group_forces(with_halo, &gb, pair_rs, pair_i, pair_j, p + 4, i1, Dx, Dy, k, gamma_p, clip,
                                     overlap_limit, fi, fj, halo, &vsx, &vsy);
            if (__builtin_expect((oa | ob) != 0, 0)) {
                status = 2;
                *worst = ob ? p + 4 + 31 - __builtin_clz((unsigned)ob) : p + 31 - __builtin_clz((unsigned)oa);
            }
        }
        for (; p + 4 <= p1; p += 4) {   /* the last one or two groups */
            if (p + 8 <= p1)
                gb = bx_geom4_of(packed, pair_i, pair_j, shift, p + 4, Lx, Ly);
            int oa = bx_group_forces(with_halo, &ga, pair_rs, pair_i, pair_j, p, i1, Dx, Dy, k, gamma_p, clip,
                                     overlap_limit, fi, fj, halo, &vsx, &vsy);
            if (__builtin_expect(oa != 0, 0)) {
                status = 2;
                *worst = p + 31 - __builtin_clz((unsigned)oa);
            }
            ga = gb;
        }
        _mm256_storeu_pd(sx4, vsx);
        _mm256_storeu_pd(sy4, vsy);
        for (; p < p1; p++) {   /* the last pairs, one at a time, with the same expressions */
            const int i = pair_i[p], j = pair_j[p];   /* from the records, the state in a run of walks */
            double dx = packed[4 * i] - packed[4 * j] + shift[2 * p] * Lx;
            double dy = packed[4 * i + 1] - packed[4 * j + 1] + shift[2 * p + 1] * Ly;
            double rs = radius[i] + radius[j];
            double d2 = dx * dx + dy * dy;
            if (d2 >= rs * rs)
                continue;
            double dvx = packed[4 * i + 2] - packed[4 * j + 2] + Dx * dx;
            double dvy = packed[4 * i + 3] - packed[4 * j + 3] + Dy * dy;
            double d = __builtin_sqrt(d2);
            double inv = 1.0 / d;
            double nx = dx * inv;
            double ny = dy * inv;
            double delta = rs - d;
            double fn = k * delta - gamma_p * (dvx * nx + dvy * ny);
            if (clip && fn < 0.0)
                fn = 0.0;
            double fx = fn * nx;
            double fy = fn * ny;
            bx_lane_forces(fi, fj, halo, with_halo, i1, i, j, _mm_setr_pd(fx, fy));
            sx4[(p - p0) & 3] = __builtin_fma(fx, dx, sx4[(p - p0) & 3]);
            sy4[(p - p0) & 3] = __builtin_fma(fy, dy, sy4[(p - p0) & 3]);
            if (delta > overlap_limit * rs) {
                status = 2;
                *worst = p;
            }
        }
        sums[0] = ((sx4[0] + sx4[1]) + sx4[2]) + sx4[3];
        sums[1] = ((sy4[0] + sy4[1]) + sy4[2]) + sy4[3];
        return status;
    }

    static int bx_walk_avx2(const double* packed, const double* pos, const double* vel, const double* radius,
                            const double* pair_rs, const int* pair_i, const int* pair_j, const signed char* shift, ptrdiff_t p0,
                            ptrdiff_t p1, ptrdiff_t i1, double Lx, double Ly, double Dx, double Dy, double k,
                            double gamma_p, int clip, double overlap_limit, double* fi, double* fj,
                            double* halo, double* sums, ptrdiff_t* worst)
    {
        if (halo == NULL)
            return bx_walk_avx2_impl(0, packed, pos, vel, radius, pair_rs, pair_i, pair_j, shift, p0, p1, i1, Lx, Ly,
                                     Dx, Dy, k, gamma_p, clip, overlap_limit, fi, fj, halo, sums, worst);
        return bx_walk_avx2_impl(1, packed, pos, vel, radius, pair_rs, pair_i, pair_j, shift, p0, p1, i1, Lx, Ly,
                                 Dx, Dy, k, gamma_p, clip, overlap_limit, fi, fj, halo, sums, worst);
    }
    #else
    #define BX_HAVE_AVX2 0
    static int bx_walk_avx2(const double* packed, const double* pos, const double* vel, const double* radius,
                            const double* pair_rs, const int* pair_i, const int* pair_j, const signed char* shift, ptrdiff_t p0,
                            ptrdiff_t p1, ptrdiff_t i1, double Lx, double Ly, double Dx, double Dy, double k,
                            double gamma_p, int clip, double overlap_limit, double* fi, double* fj,
                            double* halo, double* sums, ptrdiff_t* worst)
    {
        return -1;  /* never called: BX_HAVE_AVX2 selects the scalar walk */
    }
    #endif
    """
    int BX_HAVE_AVX2
    int bx_walk_avx2(const double* packed, const double* pos, const double* vel, const double* radius,
                     const double* pair_rs, const int* pair_i, const int* pair_j, const signed char* shift, Py_ssize_t p0,
                     Py_ssize_t p1, Py_ssize_t i1, double Lx, double Ly, double Dx, double Dy, double k,
                     double gamma_p, int clip, double overlap_limit, double* fi, double* fj, double* halo,
                     double* sums, Py_ssize_t* worst) noexcept nogil


cdef inline int _normal_forces_range(const double* pos, const double* vel, const double* packed,
                                     double* force, double* fi, double* halo, const double* radius,
                                     const double* pair_rs,
                                     const int* pair_i, const int* pair_j, const int* pair_start,
                                     const signed char* pair_shift, Py_ssize_t i0, Py_ssize_t i1,
                                     double Lx, double Ly, double Dx, double Dy, const contact_law_t* law,
                                     double* sums, Py_ssize_t* worst, Py_ssize_t* halo_top,
                                     int prepared, int defer) noexcept nogil:
    """The frictionless force walk over particles i0 .. i1-1 of the CSR half
    list: their own pairs add to them, -f goes to j > i: into ``force`` when
    j is in the range, else into ``halo`` at (j - i1) (stride 2), which the
    caller adds in afterwards.  The range's own force rows and the used part
    of its halo (up to ``halo_top``, the largest j reached) are zeroed here.
    Writes sum f_x l_x, sum f_y l_y to sums[0:2], each as four interleaved
    partial sums by pair index mod 4 within the range (``STRESS_SUMS``).
    With AVX2 the walk runs four pairs per vector (``bx_walk_avx2``), with
    the same bits.  For the vector walk inside a run of steps (``advance``):
    ``prepared``, the range's rows of ``force`` and ``fi`` arrive zeroed (by
    the previous sweep); ``defer``, ``fi`` is left for the next sweep to add
    (``finish_and_start``) or for ``_merge_own_sums`` (in a split walk the
    caller adds it first where a halo reaches, see ``contact_forces``).
    """
    cdef double k = law.k, gamma_p = law.gamma_p
    cdef int clip = law.clip
    cdef Py_ssize_t p, i, j, pend, top
    cdef double xi, yi, vxi, vyi, ri, rj, fxi, fyi
    cdef double dx, dy, d2, rs, nx, ny, delta, fn, fx, fy
    cdef double* fj
    cdef double sx4[4]
    cdef double sy4[4]
    cdef Py_ssize_t q, p_first = pair_start[i0]
    cdef double overlap_limit = 0.5 * law.max_overlap  # times r_i + r_j
    cdef int status = STATUS_OK
    for q in range(4):
        sx4[q] = 0.0
        sy4[q] = 0.0
    if not prepared:
        for i in range(2 * i0, 2 * i1):
            force[i] = 0.0
    if halo != NULL:
        top = _halo_extent(pair_j, pair_start, i0, i1)
        halo_top[0] = top
        for i in range(2 * (top + 1 - i1)):
            halo[i] = 0.0
    if BX_HAVE_AVX2 and _vector_walk_on:
        if not prepared:
            for i in range(2 * i0, 2 * i1):
                fi[i] = 0.0
        status = bx_walk_avx2(packed, pos, vel, radius, pair_rs, pair_i, pair_j, pair_shift, pair_start[i0],
                              pair_start[i1], i1, Lx, Ly, Dx, Dy, k, gamma_p, clip, overlap_limit, fi, force,
                              halo, sums, worst)
        if not defer:
            for i in range(2 * i0, 2 * i1):
                force[i] += fi[i]
        return status
    for i in range(i0, i1):
        xi = pos[2 * i]
        yi = pos[2 * i + 1]
        vxi = vel[2 * i]
        vyi = vel[2 * i + 1]
        ri = radius[i]
        fxi = 0.0
        fyi = 0.0
        pend = pair_start[i + 1]
        for p in range(pair_start[i], pend):
            j = pair_j[p]
            dx = xi - pos[2 * j] + pair_shift[2 * p] * Lx
            dy = yi - pos[2 * j + 1] + pair_shift[2 * p + 1] * Ly
            rj = radius[j]
            rs = ri + rj
            d2 = dx * dx + dy * dy
            if d2 >= rs * rs:
                continue
            fn = normal_force(dx, dy, d2, vxi - vel[2 * j] + Dx * dx, vyi - vel[2 * j + 1] + Dy * dy,
                              rs, k, gamma_p, clip, &nx, &ny, &delta)
            fx = fn * nx
            fy = fn * ny
            fxi += fx
            fyi += fy
            # halo is NULL (a constant at the serial call site, where this is inlined):
            # the serial walk keeps its plain stores
            fj = &force[2 * j] if (halo == NULL or j < i1) else &halo[2 * (j - i1)]
            fj[0] -= fx
            fj[1] -= fy
            q = (p - p_first) & 3  # the stress sums in four interleaved partial sums (pair index mod 4)
            sx4[q] = BX_FMA(fx, dx, sx4[q])
            sy4[q] = BX_FMA(fy, dy, sy4[q])
            if delta > overlap_limit * rs:
                status = STATUS_OVERLAP
                worst[0] = p
        force[2 * i] += fxi
        force[2 * i + 1] += fyi
    sums[0] = ((sx4[0] + sx4[1]) + sx4[2]) + sx4[3]
    sums[1] = ((sy4[0] + sy4[1]) + sy4[2]) + sy4[3]
    return status


cdef void _pack_range(const double* pos, const double* vel, double* packed, Py_ssize_t i0,
                      Py_ssize_t i1) noexcept nogil:
    """The (x, y, v_x, v_y) record of particles i0 .. i1-1, one 32-byte row
    each, for the vector walk, from the state arrays (within a run of walks in
    ``advance`` the sweep keeps the records and they are the state until
    ``_unpack_records`` writes the arrays back)."""
    cdef Py_ssize_t i
    for i in range(i0, i1):
        packed[4 * i] = pos[2 * i]
        packed[4 * i + 1] = pos[2 * i + 1]
        packed[4 * i + 2] = vel[2 * i]
        packed[4 * i + 3] = vel[2 * i + 1]


cdef void _unpack_records(const double* packed, double* pos, double* vel, Py_ssize_t n) noexcept nogil:
    """Positions and velocities back from the records: within a run of vector
    walks (``advance``) the sweep writes only the records, the state's truth
    until a list build, the end of the call or a failure reads the arrays."""
    cdef Py_ssize_t i
    for i in range(n):
        pos[2 * i] = packed[4 * i]
        pos[2 * i + 1] = packed[4 * i + 1]
        vel[2 * i] = packed[4 * i + 2]
        vel[2 * i + 1] = packed[4 * i + 3]


cdef int contact_forces(Particles P, Pairs L, Workspace W, double Lx, double Ly, double Dx, double Dy,
                        const contact_law_t* law, double* sxx, double* syy,
                        Py_ssize_t* worst, int prepared, int defer) noexcept nogil:
    """Normal spring-dashpot forces (eq. 5) into ``W.force``; returns a status.

    The arrays are taken as raw pointers to their C-contiguous buffers, so
    that the compiler sees plain address arithmetic.  Walks the CSR half
    list so that particle i's position, velocity and force stay in
    registers.  Accumulates the contact stress sums sum f_x l_x and
    sum f_y l_y (the caller divides by the area).  An overlap beyond
    max_overlap of the pair's mean radius (r_i + r_j)/2 sets STATUS_OVERLAP
    (pair in `worst`).

    A large packing (``W.halo`` with more than one row) is split into that
    many contiguous particle ranges, walked in parallel (OpenMP); the
    contributions a range makes beyond its end go to its halo row, added
    in range order afterwards, and the stress sums are added in range order
    too.  The split depends on n only, never on the number of threads, so
    the results are the same for any thread count; with one range (every
    packing below ``PARALLEL_MIN_PARTICLES``) the walk is the serial loop,
    bit for bit.  The vector walk only (``advance``): ``prepared``, the
    records and the zeroed accumulators come from the previous sweep;
    ``defer``, the walk's own sums stay in ``W.scratch`` for the next sweep
    (``finish_and_start``) or ``_merge_own_sums``; in a split walk the halos
    are added after the walks, so where a halo reaches (the first particles
    of the next range) the own sums are added just before it, in the order
    of the closing pass they replace ((f + f_own) + halo), and zeroed: the
    sweep's f + 0 is f then (no accumulator is ever -0, since each starts
    at +0 and a sum of terms from +0 never rounds to -0), so the bits are
    those of a closing pass over every range, without its pass over memory.
    """
    cdef const double* pos = &P.pos[0, 0]
    cdef const double* vel = &P.vel[0, 0]
    cdef const double* radius = &P.radius[0]
    cdef const double* pair_rs = &W.pair_rs[0]
    cdef double* force = &W.force[0, 0]
    cdef double* fi = &W.scratch[0, 0]
    cdef double* packed = &W.packed[0, 0]
    cdef const int* pair_i = &L.pair_i[0]
    cdef const int* pair_j = &L.pair_j[0]
    cdef const int* pair_start = &L.pair_start[0]
    cdef const signed char* pair_shift = &L.pair_shift[0, 0]
    cdef Py_ssize_t n = P.n, nchunks = W.halo.shape[0], c, i0, i1, j, top, hs = W.halo.shape[1]
    cdef double sums[2 * MAX_CHUNKS]
    cdef int status_c[MAX_CHUNKS]
    cdef Py_ssize_t worst_c[MAX_CHUNKS]
    cdef Py_ssize_t top_c[MAX_CHUNKS]
    cdef double* halo
    cdef int status = STATUS_OK
    if nchunks <= 1:
        if BX_HAVE_AVX2 and not prepared:
            _pack_range(pos, vel, packed, 0, n)
        status = _normal_forces_range(pos, vel, packed, force, fi, NULL, radius, pair_rs, pair_i, pair_j, pair_start,
                                      pair_shift, 0, n, Lx, Ly, Dx, Dy, law, sums, worst, &top, prepared, defer)
        sxx[0] = sums[0]
        syy[0] = sums[1]
        return status
    halo = &W.halo[0, 0]
    if BX_HAVE_AVX2 and not prepared:  # every record first: a range reads the records of its j beyond its end
        for c in prange(nchunks, schedule="static"):
            _pack_range(pos, vel, packed, _chunk_start(n, nchunks, c), _chunk_start(n, nchunks, c + 1))
    for c in prange(nchunks, schedule="static"):
        worst_c[c] = -1
        status_c[c] = _normal_forces_range(pos, vel, packed, force, fi, halo + c * hs, radius, pair_rs, pair_i, pair_j,
                                           pair_start, pair_shift, _chunk_start(n, nchunks, c),
                                           _chunk_start(n, nchunks, c + 1), Lx, Ly, Dx, Dy, law,
                                           &sums[2 * c], &worst_c[c], &top_c[c], prepared, defer)
    sxx[0] = 0.0
    syy[0] = 0.0
    for c in range(nchunks):
        i1 = _chunk_start(n, nchunks, c + 1)
        if c + 1 < nchunks:
            for j in range(i1, top_c[c] + 1):
                if defer:  # the own sums first where a halo adds in: (f + f_own) + halo, as the closing pass
                    force[2 * j] += fi[2 * j]
                    force[2 * j + 1] += fi[2 * j + 1]
                    fi[2 * j] = 0.0
                    fi[2 * j + 1] = 0.0
                force[2 * j] += halo[c * hs + 2 * (j - i1)]
                force[2 * j + 1] += halo[c * hs + 2 * (j - i1) + 1]
        sxx[0] += sums[2 * c]
        syy[0] += sums[2 * c + 1]
        if status_c[c] != STATUS_OK:
            status = status_c[c]
            worst[0] = worst_c[c]
    return status


cdef inline double tangential_force(double xi, double vt, double fn, double k_t, double inv_k_t,
                                    double gamma_t, double mu, double dt,
                                    double* xi_new, int* sliding) noexcept nogil:
    """Cundall-Strack tangential force of a contact in 2D, on particle i along t.

    The spring is a scalar along the tangent t = (-n_y, n_x):
    xi' = xi + v_t dt (v_t at the half step: the midpoint rule of velocity
    Verlet; dt = 0 evaluates the force without advancing the spring), trial
    force f_t = -k_t xi' - gamma_t v_t, Coulomb limit mu max(f_n, 0) (an
    attractive contact, possible only through the dashpot, carries no
    friction).  Beyond the limit the contact slides: f_t = +-mu f_n and the
    spring is reset so that spring plus dashpot carry exactly that force,
    xi' = -(f_t + gamma_t v_t)/k_t (Luding's and LAMMPS' linear_history
    convention; with gamma_t = 0 the spring alone carries the Coulomb
    force).  Writes xi' and the sliding flag; returns f_t [N].  (A
    branch-free blend of the two cases measured slower than this branch.)
    """
    cdef double s = xi + vt * dt
    cdef double ft = -k_t * s - gamma_t * vt
    cdef double lim = mu * fn if fn > 0.0 else 0.0
    if fabs(ft) > lim:
        ft = lim if ft > 0.0 else -lim
        s = -(ft + gamma_t * vt) * inv_k_t
        sliding[0] = 1
    else:
        sliding[0] = 0
    xi_new[0] = s
    return ft




cdef extern from *:
    """
    /* The frictional walk, four pairs per AVX2 vector (eight per AVX-512 vector where the
       compiler targets AVX-512F: bx_friction_group8): the frictionless walk's
       layout (bx_walk_avx2) plus the spring of each pair (four contiguous
       pair_xi), both rotations and the Cundall-Strack law with the Coulomb
       limit as lane blends; each lane evaluates the scalar law of
       _friction_forces_range with the same expressions, and forces, torques
       and stress sums are added lane by lane in list order (+f, tau_i to the
       fi and ti accumulators at i; -f, tau_j to j or the halo), so the walk
       rounds as the scalar one does. */
    #if defined(__AVX2__) && defined(__FMA__)
    /* the block buffer of the frictional walk (blocks of up to 64 pairs), one array per quantity so
       that pair l of the block is at a scaled index: (fx, fy) interleaved, then ft, -ai, -aj */
    #define BX_FB_F 0
    #define BX_FB_T 128
    #define BX_FB_AI 192
    #define BX_FB_AJ 256
    #define BX_FB_SIZE 320
    /* bit l of a 4-bit lane mask -> byte l = 1 of a little-endian word (x86) */
    static const unsigned bx_byte_ones[16] = {
        0x00000000u, 0x00000001u, 0x00000100u, 0x00000101u, 0x00010000u, 0x00010001u, 0x00010100u, 0x00010101u,
        0x01000000u, 0x01000001u, 0x01000100u, 0x01000101u, 0x01010000u, 0x01010001u, 0x01010100u, 0x01010101u};

    static inline __attribute__((always_inline)) int bx_friction_group(
        const bx_geom4* g, const double* restrict omega, const double* restrict radius,
        const int* restrict pair_i, const int* restrict pair_j, double* restrict pair_xi,
        signed char* restrict pair_slip, ptrdiff_t p, double Dx, double Dy, double k, double gamma_p, int clip,
        double k_t, double inv_k_t, double gamma_t, double mu, double dt, int affine_t, double overlap_limit,
        __m256d* vsx, __m256d* vsy, double* restrict buf, ptrdiff_t pb)
    {
        /* one group of four pairs from its geometry (bx_geom4_of); returns the lanes in contact
           beyond the overlap limit */
        const __m256d zero = _mm256_setzero_pd();
        const ptrdiff_t ii[4] = {pair_i[p], pair_i[p + 1], pair_i[p + 2], pair_i[p + 3]};
        const ptrdiff_t jj[4] = {pair_j[p], pair_j[p + 1], pair_j[p + 2], pair_j[p + 3]};
        bx_v4d ri = (bx_v4d)_mm256_setr_pd(radius[ii[0]], radius[ii[1]], radius[ii[2]], radius[ii[3]]);
        bx_v4d rj = (bx_v4d)_mm256_setr_pd(radius[jj[0]], radius[jj[1]], radius[jj[2]], radius[jj[3]]);
        bx_v4d wi = (bx_v4d)_mm256_setr_pd(omega[ii[0]], omega[ii[1]], omega[ii[2]], omega[ii[3]]);
        bx_v4d wj = (bx_v4d)_mm256_setr_pd(omega[jj[0]], omega[jj[1]], omega[jj[2]], omega[jj[3]]);
        bx_v4d xi_old = (bx_v4d)_mm256_loadu_pd(pair_xi + p);
        const bx_v4d dx = g->dx, dy = g->dy, d2 = g->d2, d = g->d, inv = g->inv;
        bx_v4d rs = ri + rj;
        __m256d touching = _mm256_cmp_pd((__m256d)d2, (__m256d)(rs * rs), _CMP_NGE_UQ);
        const bx_v4d rvx = g->rvx, rvy = g->rvy;
        bx_v4d dvx = rvx + Dx * dx;
        bx_v4d dvy = rvy + Dy * dy;
        bx_v4d nx = dx * inv;
        bx_v4d ny = dy * inv;
        bx_v4d delta = rs - d;
        bx_v4d fn = k * delta - gamma_p * (dvx * nx + dvy * ny);
        if (clip)
            fn = (bx_v4d)_mm256_blendv_pd((__m256d)fn, zero, _mm256_cmp_pd((__m256d)fn, zero, _CMP_LT_OQ));
        bx_v4d ai = ri - 0.5 * delta;
        bx_v4d aj = rj - 0.5 * delta;
        bx_v4d vt;
        if (affine_t)
            vt = -ny * dvx + nx * dvy - (ai * wi + aj * wj);
        else
            vt = -ny * rvx + nx * rvy - (ai * wi + aj * wj);
        /* tangential_force, lane-wise */
        bx_v4d s = xi_old + vt * dt;
        bx_v4d ft = -k_t * s - gamma_t * vt;
        bx_v4d lim = (bx_v4d)_mm256_and_pd((__m256d)(mu * fn), _mm256_cmp_pd((__m256d)fn, zero, _CMP_GT_OQ));
        __m256d absft = _mm256_andnot_pd(_mm256_set1_pd(-0.0), (__m256d)ft);
        __m256d slide = _mm256_cmp_pd(absft, (__m256d)lim, _CMP_GT_OQ);
        bx_v4d ft_lim = (bx_v4d)_mm256_blendv_pd((__m256d)(-lim), (__m256d)lim,
                                                 _mm256_cmp_pd((__m256d)ft, zero, _CMP_GT_OQ));
        bx_v4d s_lim = -(ft_lim + gamma_t * vt) * inv_k_t;
        ft = (bx_v4d)_mm256_blendv_pd((__m256d)ft, (__m256d)ft_lim, slide);
        s = (bx_v4d)_mm256_blendv_pd((__m256d)s, (__m256d)s_lim, slide);
        /* out of contact: no force; the spring goes (a zero spring stays as it is) */
        fn = (bx_v4d)_mm256_and_pd((__m256d)fn, touching);
        ft = (bx_v4d)_mm256_and_pd((__m256d)ft, touching);
        __m256d xi_zero = _mm256_cmp_pd((__m256d)xi_old, zero, _CMP_EQ_OQ);
        __m256d opened = _mm256_and_pd((__m256d)xi_old, xi_zero);   /* xi if xi == 0, else +0 */
        _mm256_storeu_pd(pair_xi + p, _mm256_blendv_pd(opened, (__m256d)s, touching));
        /* the sliding flags, without a branch per lane (contact is unpredictable):
           in contact -> the Coulomb test; opened -> 0; a zero spring keeps its flag */
        const unsigned tmask = (unsigned)_mm256_movemask_pd(touching);
        const unsigned smask = (unsigned)_mm256_movemask_pd(slide);
        const unsigned keep = (unsigned)_mm256_movemask_pd(xi_zero) & ~tmask;
        unsigned flags;
        __builtin_memcpy(&flags, pair_slip + p, 4);
        flags = (flags & bx_byte_ones[keep] * 0xffu) | bx_byte_ones[smask & tmask];
        __builtin_memcpy(pair_slip + p, &flags, 4);
        bx_v4d fx = fn * nx - ft * ny;
        bx_v4d fy = fn * ny + ft * nx;
        __m256d l0 = _mm256_unpacklo_pd((__m256d)fx, (__m256d)fy);   /* (fx0, fy0, fx2, fy2) */
        __m256d l1 = _mm256_unpackhi_pd((__m256d)fx, (__m256d)fy);   /* (fx1, fy1, fx3, fy3) */
        {
            /* pair o of the block: (fx, fy) at BX_FB_F + 2 o, ft, -ai, -aj at BX_FB_T, _AI, _AJ + o */
            const ptrdiff_t o = p - pb;
            _mm256_storeu_pd(buf + BX_FB_F + 2 * o, _mm256_permute2f128_pd(l0, l1, 0x20));
            _mm256_storeu_pd(buf + BX_FB_F + 2 * o + 4, _mm256_permute2f128_pd(l0, l1, 0x31));
            _mm256_storeu_pd(buf + BX_FB_T + o, (__m256d)ft);
            _mm256_storeu_pd(buf + BX_FB_AI + o, (__m256d)(-ai));
            _mm256_storeu_pd(buf + BX_FB_AJ + o, (__m256d)(-aj));
        }
        *vsx = _mm256_fmadd_pd((__m256d)fx, (__m256d)dx, *vsx);   /* the stress sums in four lanes */
        *vsy = _mm256_fmadd_pd((__m256d)fy, (__m256d)dy, *vsy);
        return _mm256_movemask_pd(_mm256_and_pd(touching, _mm256_cmp_pd((__m256d)delta,
                                                (__m256d)(overlap_limit * rs), _CMP_GT_OQ)));
    }

    #if defined(__AVX512F__)
    /* With AVX-512 (-march=native on such a CPU, e.g. Zen 4/5) the frictional law runs eight pairs per
       512-bit vector: the same expressions as the four-lane group, lane for lane (the masks of
       AVX-512 in place of the blends and ands, which select the same values), so the same bits;
       the stress sums stay in four lanes (pair index mod 4), the low half of a group first. */
    #define BX_HAVE_AVX512 1
    typedef double bx_v8d __attribute__((vector_size(64)));
    typedef struct { bx_v8d dx, dy, d2, d, inv, rvx, rvy; } bx_geom8;

    /* the eight (x, y, v_x, v_y) records idx[0..7] as lanes: records l and l + 4 share a
       512-bit register, then the transposes of bx_records4 in each half */
    static inline __attribute__((always_inline)) void bx_records8(const double* restrict packed,
                                                                 const int* restrict idx, bx_v8d* x, bx_v8d* y,
                                                                 bx_v8d* vx, bx_v8d* vy)
    {
        const ptrdiff_t a0 = idx[0], a1 = idx[1], a2 = idx[2], a3 = idx[3];
        const ptrdiff_t a4 = idx[4], a5 = idx[5], a6 = idx[6], a7 = idx[7];
        __m512d rA = _mm512_insertf64x4(_mm512_castpd256_pd512(_mm256_loadu_pd(packed + 4 * a0)),
                                        _mm256_loadu_pd(packed + 4 * a4), 1);
        __m512d rB = _mm512_insertf64x4(_mm512_castpd256_pd512(_mm256_loadu_pd(packed + 4 * a1)),
                                        _mm256_loadu_pd(packed + 4 * a5), 1);
        __m512d rC = _mm512_insertf64x4(_mm512_castpd256_pd512(_mm256_loadu_pd(packed + 4 * a2)),
                                        _mm256_loadu_pd(packed + 4 * a6), 1);
        __m512d rD = _mm512_insertf64x4(_mm512_castpd256_pd512(_mm256_loadu_pd(packed + 4 * a3)),
                                        _mm256_loadu_pd(packed + 4 * a7), 1);
        /* (x0, x1, u0, u1, x4, x5, u4, u5), (y0, y1, v0, v1, y4, ...), then records 2, 3, 6, 7 */
        __m512d t0 = _mm512_unpacklo_pd(rA, rB), t1 = _mm512_unpackhi_pd(rA, rB);
        __m512d t2 = _mm512_unpacklo_pd(rC, rD), t3 = _mm512_unpackhi_pd(rC, rD);
        const __m512i lo = _mm512_setr_epi64(0, 1, 8, 9, 4, 5, 12, 13);
        const __m512i hi = _mm512_setr_epi64(2, 3, 10, 11, 6, 7, 14, 15);
        *x = (bx_v8d)_mm512_permutex2var_pd(t0, lo, t2);
        *vx = (bx_v8d)_mm512_permutex2var_pd(t0, hi, t2);
        *y = (bx_v8d)_mm512_permutex2var_pd(t1, lo, t3);
        *vy = (bx_v8d)_mm512_permutex2var_pd(t1, hi, t3);
    }

    /* bx_geom4_of for eight pairs p .. p+7 */
    static inline __attribute__((always_inline)) bx_geom8 bx_geom8_of(
        const double* restrict packed, const int* restrict pair_i, const int* restrict pair_j,
        const signed char* restrict shift, ptrdiff_t p, double Lx, double Ly)
    {
        static const unsigned char lanes_[16] = {0, 2, 4, 6, 8, 10, 12, 14, 1, 3, 5, 7, 9, 11, 13, 15};
        bx_geom8 g;
        bx_v8d xi, yi, xj, yj, vxi, vyi, vxj, vyj;
        bx_records8(packed, pair_i + p, &xi, &yi, &vxi, &vyi);
        bx_records8(packed, pair_j + p, &xj, &yj, &vxj, &vyj);
        __m128i s8 = _mm_shuffle_epi8(_mm_loadu_si128((const __m128i*)(shift + 2 * p)),
                                      _mm_loadu_si128((const __m128i*)lanes_));
        bx_v8d sx = (bx_v8d)_mm512_cvtepi32_pd(_mm256_cvtepi8_epi32(s8));   /* x shifts, then y shifts */
        bx_v8d sy = (bx_v8d)_mm512_cvtepi32_pd(_mm256_cvtepi8_epi32(_mm_srli_si128(s8, 8)));
        g.dx = xi - xj + sx * Lx;
        g.dy = yi - yj + sy * Ly;
        g.d2 = g.dx * g.dx + g.dy * g.dy;
        g.d = (bx_v8d)_mm512_sqrt_pd((__m512d)g.d2);
        g.inv = 1.0 / g.d;
        g.rvx = vxi - vxj;
        g.rvy = vyi - vyj;
        return g;
    }

    /* bx_friction_group for eight pairs p .. p+7 (p - pb a multiple of 8) */
    static inline __attribute__((always_inline)) int bx_friction_group8(
        const bx_geom8* g, const double* restrict omega, const double* restrict radius,
        const int* restrict pair_i, const int* restrict pair_j, double* restrict pair_xi,
        signed char* restrict pair_slip, ptrdiff_t p, double Dx, double Dy, double k, double gamma_p, int clip,
        double k_t, double inv_k_t, double gamma_t, double mu, double dt, int affine_t, double overlap_limit,
        __m256d* vsx, __m256d* vsy, double* restrict buf, ptrdiff_t pb)
    {
        const __m512d zero = _mm512_setzero_pd();
        const __m256i ii = _mm256_loadu_si256((const __m256i*)(pair_i + p));
        const __m256i jj = _mm256_loadu_si256((const __m256i*)(pair_j + p));
        bx_v8d ri = (bx_v8d)_mm512_i32gather_pd(ii, radius, 8);
        bx_v8d rj = (bx_v8d)_mm512_i32gather_pd(jj, radius, 8);
        bx_v8d wi = (bx_v8d)_mm512_i32gather_pd(ii, omega, 8);
        bx_v8d wj = (bx_v8d)_mm512_i32gather_pd(jj, omega, 8);
        bx_v8d xi_old = (bx_v8d)_mm512_loadu_pd(pair_xi + p);
        const bx_v8d dx = g->dx, dy = g->dy, d2 = g->d2, d = g->d, inv = g->inv;
        bx_v8d rs = ri + rj;
        const __mmask8 touching = _mm512_cmp_pd_mask((__m512d)d2, (__m512d)(rs * rs), _CMP_NGE_UQ);
        const bx_v8d rvx = g->rvx, rvy = g->rvy;
        bx_v8d dvx = rvx + Dx * dx;
        bx_v8d dvy = rvy + Dy * dy;
        bx_v8d nx = dx * inv;
        bx_v8d ny = dy * inv;
        bx_v8d delta = rs - d;
        bx_v8d fn = k * delta - gamma_p * (dvx * nx + dvy * ny);
        if (clip)
            fn = (bx_v8d)_mm512_mask_mov_pd((__m512d)fn, _mm512_cmp_pd_mask((__m512d)fn, zero, _CMP_LT_OQ), zero);
        bx_v8d ai = ri - 0.5 * delta;
        bx_v8d aj = rj - 0.5 * delta;
        bx_v8d vt;
        if (affine_t)
            vt = -ny * dvx + nx * dvy - (ai * wi + aj * wj);
        else
            vt = -ny * rvx + nx * rvy - (ai * wi + aj * wj);
        bx_v8d s = xi_old + vt * dt;
        bx_v8d ft = -k_t * s - gamma_t * vt;
        bx_v8d lim = (bx_v8d)_mm512_maskz_mov_pd(_mm512_cmp_pd_mask((__m512d)fn, zero, _CMP_GT_OQ),
                                                 (__m512d)(mu * fn));
        const __mmask8 slide = _mm512_cmp_pd_mask(_mm512_abs_pd((__m512d)ft), (__m512d)lim, _CMP_GT_OQ);
        bx_v8d ft_lim = (bx_v8d)_mm512_mask_blend_pd(_mm512_cmp_pd_mask((__m512d)ft, zero, _CMP_GT_OQ),
                                                     (__m512d)(-lim), (__m512d)lim);
        bx_v8d s_lim = -(ft_lim + gamma_t * vt) * inv_k_t;
        ft = (bx_v8d)_mm512_mask_blend_pd(slide, (__m512d)ft, (__m512d)ft_lim);
        s = (bx_v8d)_mm512_mask_blend_pd(slide, (__m512d)s, (__m512d)s_lim);
        fn = (bx_v8d)_mm512_maskz_mov_pd(touching, (__m512d)fn);
        ft = (bx_v8d)_mm512_maskz_mov_pd(touching, (__m512d)ft);
        const __mmask8 xi_zero = _mm512_cmp_pd_mask((__m512d)xi_old, zero, _CMP_EQ_OQ);
        const __m512d opened = _mm512_maskz_mov_pd(xi_zero, (__m512d)xi_old);   /* xi if xi == 0, else +0 */
        _mm512_storeu_pd(pair_xi + p, _mm512_mask_blend_pd(touching, opened, (__m512d)s));
        const unsigned tmask = (unsigned)touching, smask = (unsigned)slide;
        const unsigned keep = (unsigned)xi_zero & ~tmask, set = smask & tmask;
        unsigned long long flags;
        __builtin_memcpy(&flags, pair_slip + p, 8);
        const unsigned long long keep_bytes = (bx_byte_ones[keep & 15] | (unsigned long long)bx_byte_ones[keep >> 4] << 32) * 0xffu;
        flags = (flags & keep_bytes) | bx_byte_ones[set & 15] | (unsigned long long)bx_byte_ones[set >> 4] << 32;
        __builtin_memcpy(pair_slip + p, &flags, 8);
        bx_v8d fx = fn * nx - ft * ny;
        bx_v8d fy = fn * ny + ft * nx;
        {
            const ptrdiff_t o = p - pb;   /* the layout of bx_friction_group's block buffer */
            _mm512_storeu_pd(buf + BX_FB_F + 2 * o,
                             _mm512_permutex2var_pd((__m512d)fx, _mm512_setr_epi64(0, 8, 1, 9, 2, 10, 3, 11),
                                                    (__m512d)fy));
            _mm512_storeu_pd(buf + BX_FB_F + 2 * o + 8,
                             _mm512_permutex2var_pd((__m512d)fx, _mm512_setr_epi64(4, 12, 5, 13, 6, 14, 7, 15),
                                                    (__m512d)fy));
            _mm512_storeu_pd(buf + BX_FB_T + o, (__m512d)ft);
            _mm512_storeu_pd(buf + BX_FB_AI + o, (__m512d)(-ai));
            _mm512_storeu_pd(buf + BX_FB_AJ + o, (__m512d)(-aj));
        }
        *vsx = _mm256_fmadd_pd(_mm512_castpd512_pd256((__m512d)fx), _mm512_castpd512_pd256((__m512d)dx), *vsx);
        *vsy = _mm256_fmadd_pd(_mm512_castpd512_pd256((__m512d)fy), _mm512_castpd512_pd256((__m512d)dy), *vsy);
        *vsx = _mm256_fmadd_pd(_mm512_extractf64x4_pd((__m512d)fx, 1), _mm512_extractf64x4_pd((__m512d)dx, 1), *vsx);
        *vsy = _mm256_fmadd_pd(_mm512_extractf64x4_pd((__m512d)fy, 1), _mm512_extractf64x4_pd((__m512d)dy, 1), *vsy);
        return (int)_mm512_mask_cmp_pd_mask(touching, (__m512d)delta, (__m512d)(overlap_limit * rs), _CMP_GT_OQ);
    }
    #else
    #define BX_HAVE_AVX512 0
    #endif

    static inline __attribute__((always_inline)) void bx_friction_scatter(
        const int with_halo, const double* restrict buf, const int* restrict pair_i, const int* restrict pair_j,
        ptrdiff_t q0, ptrdiff_t q1, ptrdiff_t i1, double* restrict fi, double* restrict ti, double* restrict force,
        double* restrict torque, double* restrict halo)
    {
        /* row by row (the list is ordered by i): the sums at i stay in registers over a run of
           equal i, added in list order as the read-modify-writes they replace (no store-to-load
           forwarding chain through the accumulator at i) */
        ptrdiff_t q = q0;
        while (q < q1) {
            const ptrdiff_t i = pair_i[q];
            __m128d fa = _mm_loadu_pd(fi + 2 * i);
            double ta = ti[i];
            do {
                const ptrdiff_t j = pair_j[q];
                const ptrdiff_t l = q - q0;
                const __m128d f = _mm_loadu_pd(buf + BX_FB_F + 2 * l);
                const double ft = buf[BX_FB_T + l];
                double* fjp;
                double* tjp;
                if (!with_halo || j < i1) {
                    fjp = force + 2 * j;
                    tjp = torque + j;
                } else {
                    fjp = halo + 3 * (j - i1);
                    tjp = fjp + 2;
                }
                fa = _mm_add_pd(fa, f);
                _mm_storeu_pd(fjp, _mm_sub_pd(_mm_loadu_pd(fjp), f));
                ta = __builtin_fma(buf[BX_FB_AI + l], ft, ta);
                tjp[0] = __builtin_fma(buf[BX_FB_AJ + l], ft, tjp[0]);
                q++;
            } while (q < q1 && pair_i[q] == i);
            _mm_storeu_pd(fi + 2 * i, fa);
            ti[i] = ta;
        }
    }

    static inline __attribute__((always_inline)) int bx_friction_avx2_impl(
        const int with_halo, const double* restrict packed, const double* restrict pos,
        const double* restrict vel, const double* restrict omega, const double* restrict radius,
        const int* restrict pair_i, const int* restrict pair_j, const signed char* restrict shift,
        double* restrict pair_xi, signed char* restrict pair_slip, ptrdiff_t p0, ptrdiff_t p1, ptrdiff_t i1,
        double Lx, double Ly, double Dx, double Dy, double k, double gamma_p, int clip, double k_t,
        double inv_k_t, double gamma_t, double mu, double dt, int affine_t, double overlap_limit,
        double* restrict fi, double* restrict ti, double* restrict force, double* restrict torque,
        double* restrict halo, double* sums, ptrdiff_t* worst)
    {
        __m256d vsx = _mm256_setzero_pd(), vsy = _mm256_setzero_pd();
        double sx4[4], sy4[4];
        int status = 0;
        ptrdiff_t p = p0;
        double buf[BX_FB_SIZE];
        bx_geom4 ga, gb;
    #if BX_HAVE_AVX512
        /* eight pairs per group, the next group's geometry one group ahead; blocks of 64 pairs */
        bx_geom8 g8a, g8b;
        if (p + 8 <= p1)
            g8a = bx_geom8_of(packed, pair_i, pair_j, shift, p, Lx, Ly);
        while (p + 8 <= p1) {
            const ptrdiff_t pb = p;
            ptrdiff_t pe = p + 64;
            if (pe > p1) pe = p1;
            for (; p + 8 <= pe; p += 8) {
                if (p + 16 <= p1)
                    g8b = bx_geom8_of(packed, pair_i, pair_j, shift, p + 8, Lx, Ly);
                int oa = bx_friction_group8(&g8a, omega, radius, pair_i, pair_j, pair_xi, pair_slip, p, Dx, Dy, k,
                                            gamma_p, clip, k_t, inv_k_t, gamma_t, mu, dt, affine_t, overlap_limit,
                                            &vsx, &vsy, buf, pb);
                if (__builtin_expect(oa != 0, 0)) {
                    status = 2;
                    *worst = p + 31 - __builtin_clz((unsigned)oa);
                }
                g8a = g8b;
            }
            bx_friction_scatter(with_halo, buf, pair_i, pair_j, pb, p, i1, fi, ti, force, torque, halo);
        }
    #endif
        if (p + 4 <= p1)
            ga = bx_geom4_of(packed, pair_i, pair_j, shift, p, Lx, Ly);
        /* in blocks of up to 64 pairs: the force law of the block's groups writes each pair's force,
           tangential force and lever arms to buf, then bx_friction_scatter adds them in list order
           (the same order of additions as the scalar walk's; fewer registers live in each loop) */
        while (p + 4 <= p1) {
            const ptrdiff_t pb = p;
            ptrdiff_t pe = p + 64;
            if (pe > p1) pe = p1;
            for (; p + 12 <= pe || (p + 12 <= p1 && p + 8 <= pe); p += 8) {
                gb = bx_geom4_of(packed, pair_i, pair_j, shift, p + 4, Lx, Ly);
                int oa = bx_friction_group(&ga, omega, radius, pair_i, pair_j, pair_xi, pair_slip, p, Dx,
                                           Dy, k, gamma_p, clip, k_t, inv_k_t, gamma_t, mu, dt, affine_t, overlap_limit,
                                           &vsx, &vsy, buf, pb);
                ga = bx_geom4_of(packed, pair_i, pair_j, shift, p + 8, Lx, Ly);
                int ob = bx_friction_group(&gb, omega, radius, pair_i, pair_j, pair_xi, pair_slip, p + 4, Dx,
                                           Dy, k, gamma_p, clip, k_t, inv_k_t, gamma_t, mu, dt, affine_t, overlap_limit,
                                           &vsx, &vsy, buf, pb);
                if (__builtin_expect((oa | ob) != 0, 0)) {
                    status = 2;
                    *worst = ob ? p + 4 + 31 - __builtin_clz((unsigned)ob) : p + 31 - __builtin_clz((unsigned)oa);
                }
            }
            if (p == pb) {   /* the last one or two groups */
                for (; p + 4 <= p1; p += 4) {
                    if (p + 8 <= p1)
                        gb = bx_geom4_of(packed, pair_i, pair_j, shift, p + 4, Lx, Ly);
                    int oa = bx_friction_group(&ga, omega, radius, pair_i, pair_j, pair_xi, pair_slip, p, Dx,
                                               Dy, k, gamma_p, clip, k_t, inv_k_t, gamma_t, mu, dt, affine_t, overlap_limit,
                                               &vsx, &vsy, buf, pb);
                    if (__builtin_expect(oa != 0, 0)) {
                        status = 2;
                        *worst = p + 31 - __builtin_clz((unsigned)oa);
                    }
                    ga = gb;
                }
            }
            bx_friction_scatter(with_halo, buf, pair_i, pair_j, pb, p, i1, fi, ti, force, torque, halo);
        }
        _mm256_storeu_pd(sx4, vsx);
        _mm256_storeu_pd(sy4, vsy);
        for (; p < p1; p++) {   /* the last pairs, one at a time, with the same expressions */
            const int i = pair_i[p], j = pair_j[p];   /* from the records, the state in a run of walks */
            double dx = packed[4 * i] - packed[4 * j] + shift[2 * p] * Lx;
            double dy = packed[4 * i + 1] - packed[4 * j + 1] + shift[2 * p + 1] * Ly;
            double rj = radius[j], ri = radius[i];
            double rs = ri + rj;
            double d2 = dx * dx + dy * dy;
            if (d2 >= rs * rs) {
                if (pair_xi[p] != 0.0) {
                    pair_xi[p] = 0.0;
                    pair_slip[p] = 0;
                }
                continue;
            }
            double rvx = packed[4 * i + 2] - packed[4 * j + 2];
            double rvy = packed[4 * i + 3] - packed[4 * j + 3];
            double dvx = rvx + Dx * dx;
            double dvy = rvy + Dy * dy;
            double d = __builtin_sqrt(d2);
            double inv = 1.0 / d;
            double nx = dx * inv;
            double ny = dy * inv;
            double delta = rs - d;
            double fn = k * delta - gamma_p * (dvx * nx + dvy * ny);
            if (clip && fn < 0.0)
                fn = 0.0;
            double ai = ri - 0.5 * delta;
            double aj = rj - 0.5 * delta;
            double vt = affine_t ? -ny * dvx + nx * dvy - (ai * omega[i] + aj * omega[j])
                                 : -ny * rvx + nx * rvy - (ai * omega[i] + aj * omega[j]);
            double s = pair_xi[p] + vt * dt;
            double ft = -k_t * s - gamma_t * vt;
            double lim = fn > 0.0 ? mu * fn : 0.0;
            int sliding = 0;
            if (__builtin_fabs(ft) > lim) {
                ft = ft > 0.0 ? lim : -lim;
                s = -(ft + gamma_t * vt) * inv_k_t;
                sliding = 1;
            }
            pair_xi[p] = s;
            pair_slip[p] = (signed char)sliding;
            double fx = fn * nx - ft * ny;
            double fy = fn * ny + ft * nx;
            double* fjp;
            double* tjp;
            if (!with_halo || j < i1) {
                fjp = force + 2 * j;
                tjp = torque + j;
            } else {
                fjp = halo + 3 * (j - i1);
                tjp = fjp + 2;
            }
            fi[2 * i] += fx;
            fi[2 * i + 1] += fy;
            ti[i] = __builtin_fma(-ai, ft, ti[i]);
            fjp[0] -= fx;
            fjp[1] -= fy;
            tjp[0] = __builtin_fma(-aj, ft, tjp[0]);
            sx4[(p - p0) & 3] = __builtin_fma(fx, dx, sx4[(p - p0) & 3]);
            sy4[(p - p0) & 3] = __builtin_fma(fy, dy, sy4[(p - p0) & 3]);
            if (delta > overlap_limit * rs) {
                status = 2;
                *worst = p;
            }
        }
        sums[0] = ((sx4[0] + sx4[1]) + sx4[2]) + sx4[3];
        sums[1] = ((sy4[0] + sy4[1]) + sy4[2]) + sy4[3];
        return status;
    }

    static int bx_friction_avx2(const double* packed, const double* pos, const double* vel, const double* omega,
                                const double* radius, const int* pair_i, const int* pair_j,
                                const signed char* shift, double* pair_xi, signed char* pair_slip, ptrdiff_t p0,
                                ptrdiff_t p1, ptrdiff_t i1, double Lx, double Ly, double Dx, double Dy, double k,
                                double gamma_p, int clip, double k_t, double inv_k_t, double gamma_t, double mu,
                                double dt, int affine_t, double overlap_limit, double* fi, double* ti,
                                double* force, double* torque, double* halo, double* sums, ptrdiff_t* worst)
    {
        if (halo == NULL)
            return bx_friction_avx2_impl(0, packed, pos, vel, omega, radius, pair_i, pair_j, shift, pair_xi,
                                         pair_slip, p0, p1, i1, Lx, Ly, Dx, Dy, k, gamma_p, clip, k_t, inv_k_t,
                                         gamma_t, mu, dt, affine_t, overlap_limit, fi, ti, force, torque, halo,
                                         sums, worst);
        return bx_friction_avx2_impl(1, packed, pos, vel, omega, radius, pair_i, pair_j, shift, pair_xi,
                                     pair_slip, p0, p1, i1, Lx, Ly, Dx, Dy, k, gamma_p, clip, k_t, inv_k_t,
                                     gamma_t, mu, dt, affine_t, overlap_limit, fi, ti, force, torque, halo,
                                     sums, worst);
    }
    #else
    #define BX_HAVE_AVX512 0
    static int bx_friction_avx2(const double* packed, const double* pos, const double* vel, const double* omega,
                                const double* radius, const int* pair_i, const int* pair_j,
                                const signed char* shift, double* pair_xi, signed char* pair_slip, ptrdiff_t p0,
                                ptrdiff_t p1, ptrdiff_t i1, double Lx, double Ly, double Dx, double Dy, double k,
                                double gamma_p, int clip, double k_t, double inv_k_t, double gamma_t, double mu,
                                double dt, int affine_t, double overlap_limit, double* fi, double* ti,
                                double* force, double* torque, double* halo, double* sums, ptrdiff_t* worst)
    {
        return -1;  /* never called: BX_HAVE_AVX2 selects the scalar walk */
    }
    #endif
    """
    int bx_friction_avx2(const double* packed, const double* pos, const double* vel, const double* omega,
                         const double* radius, const int* pair_i, const int* pair_j, const signed char* shift,
                         double* pair_xi, signed char* pair_slip, Py_ssize_t p0, Py_ssize_t p1, Py_ssize_t i1,
                         double Lx, double Ly, double Dx, double Dy, double k, double gamma_p, int clip,
                         double k_t, double inv_k_t, double gamma_t, double mu, double dt, int affine_t,
                         double overlap_limit, double* fi, double* ti, double* force, double* torque,
                         double* halo, double* sums, Py_ssize_t* worst) noexcept nogil
    int BX_HAVE_AVX512


cdef inline int _friction_forces_range(const double* pos, const double* vel, const double* omega,
                                       const double* radius, const double* packed, double* force,
                                       double* torque, double* fi, double* tacc, double* halo, const int* pair_i,
                                       const int* pair_j, const int* pair_start, const signed char* pair_shift,
                                       double* pair_xi, signed char* pair_slip, Py_ssize_t i0, Py_ssize_t i1,
                                       double Lx, double Ly, double Dx, double Dy, const contact_law_t* law,
                                       double dt, double* sums, Py_ssize_t* worst,
                                       Py_ssize_t* halo_top, int prepared, int defer) noexcept nogil:
    """The frictional force walk over particles i0 .. i1-1 (see
    ``contact_forces_friction``): +f and the torque of i stay with i, -f
    and the torque of j > i go into ``force`` and ``torque`` when j is in
    the range, else into ``halo`` at (j - i1) (stride 3: f_x, f_y, tau),
    which the caller adds in afterwards.  The springs of the range's pairs
    belong to the range alone.  Zeroes the range's own rows and the used
    part of its halo (up to ``halo_top``).  Writes sum f_x l_x, sum f_y l_y
    to sums[0:2].  ``prepared``, ``defer``: as in ``_normal_forces_range``,
    with the torques (``tacc`` beside ``fi``)."""
    cdef double k = law.k, gamma_p = law.gamma_p, k_t = law.k_t, gamma_t = law.gamma_t, mu = law.mu
    cdef int clip = law.clip, affine_t = law.tangential_affine
    cdef Py_ssize_t p, i, j, pend, top
    cdef double xi_, yi, vxi, vyi, wi, ri, rj, fxi, fyi, ti
    cdef double dx, dy, d2, rs, nx, ny, delta, fn, ft, fx, fy, dvx, dvy, ai, aj, vt, s
    cdef double rvx, rvy
    cdef double* fj
    cdef double* tj
    cdef double sx4[4]
    cdef double sy4[4]
    cdef Py_ssize_t q, p_first = pair_start[i0]
    cdef double overlap_limit = 0.5 * law.max_overlap
    cdef double inv_k_t = 1.0 / k_t
    cdef int status = STATUS_OK, sliding
    for q in range(4):
        sx4[q] = 0.0
        sy4[q] = 0.0
    if not prepared:
        for i in range(2 * i0, 2 * i1):
            force[i] = 0.0
        for i in range(i0, i1):
            torque[i] = 0.0
    if halo != NULL:
        top = _halo_extent(pair_j, pair_start, i0, i1)
        halo_top[0] = top
        for i in range(3 * (top + 1 - i1)):
            halo[i] = 0.0
    if BX_HAVE_AVX2 and _vector_walk_on:
        if not prepared:
            for i in range(2 * i0, 2 * i1):
                fi[i] = 0.0
            for i in range(i0, i1):
                tacc[i] = 0.0
        status = bx_friction_avx2(packed, pos, vel, omega, radius, pair_i, pair_j, pair_shift, pair_xi, pair_slip,
                                  pair_start[i0], pair_start[i1], i1, Lx, Ly, Dx, Dy, k, gamma_p, clip, k_t,
                                  inv_k_t, gamma_t, mu, dt, affine_t, overlap_limit, fi, tacc, force, torque,
                                  halo, sums, worst)
        if not defer:
            for i in range(2 * i0, 2 * i1):
                force[i] += fi[i]
            for i in range(i0, i1):
                torque[i] += tacc[i]
        return status
    for i in range(i0, i1):
        xi_ = pos[2 * i]
        yi = pos[2 * i + 1]
        vxi = vel[2 * i]
        vyi = vel[2 * i + 1]
        wi = omega[i]
        ri = radius[i]
        fxi = 0.0
        fyi = 0.0
        ti = 0.0
        pend = pair_start[i + 1]
        for p in range(pair_start[i], pend):
            j = pair_j[p]
            dx = xi_ - pos[2 * j] + pair_shift[2 * p] * Lx
            dy = yi - pos[2 * j + 1] + pair_shift[2 * p + 1] * Ly
            rj = radius[j]
            rs = ri + rj
            d2 = dx * dx + dy * dy
            if d2 >= rs * rs:
                if pair_xi[p] != 0.0:  # the contact opened: its spring goes
                    pair_xi[p] = 0.0
                    pair_slip[p] = 0
                continue
            rvx = vxi - vel[2 * j]
            rvy = vyi - vel[2 * j + 1]
            dvx = rvx + Dx * dx
            dvy = rvy + Dy * dy
            fn = normal_force(dx, dy, d2, dvx, dvy, rs, k, gamma_p, clip, &nx, &ny, &delta)
            ai = ri - 0.5 * delta
            aj = rj - 0.5 * delta
            if affine_t:
                vt = -ny * dvx + nx * dvy - (ai * wi + aj * omega[j])
            else:
                vt = -ny * rvx + nx * rvy - (ai * wi + aj * omega[j])
            ft = tangential_force(pair_xi[p], vt, fn, k_t, inv_k_t, gamma_t, mu, dt, &s, &sliding)
            pair_xi[p] = s
            pair_slip[p] = <signed char>sliding
            fx = fn * nx - ft * ny
            fy = fn * ny + ft * nx
            fxi += fx
            fyi += fy
            ti -= ai * ft
            # halo is NULL (a constant at the serial call site, where this is inlined):
            # the serial walk keeps its plain stores
            if halo == NULL or j < i1:
                fj = &force[2 * j]
                tj = &torque[j]
            else:
                fj = &halo[3 * (j - i1)]
                tj = fj + 2
            fj[0] -= fx
            fj[1] -= fy
            tj[0] -= aj * ft
            q = (p - p_first) & 3  # the stress sums in four interleaved partial sums (pair index mod 4)
            sx4[q] = BX_FMA(fx, dx, sx4[q])
            sy4[q] = BX_FMA(fy, dy, sy4[q])
            if delta > overlap_limit * rs:
                status = STATUS_OVERLAP
                worst[0] = p
        force[2 * i] += fxi
        force[2 * i + 1] += fyi
        torque[i] += ti
    sums[0] = ((sx4[0] + sx4[1]) + sx4[2]) + sx4[3]
    sums[1] = ((sy4[0] + sy4[1]) + sy4[2]) + sy4[3]
    return status


cdef int contact_forces_friction(Particles P, Pairs L, Workspace W, double Lx, double Ly,
                                 double Dx, double Dy, const contact_law_t* law, double dt,
                                 double* sxx, double* syy, Py_ssize_t* worst, int prepared,
                                 int defer) noexcept nogil:
    """Normal (``normal_force``) plus tangential (``tangential_force``)
    contact forces and torques into ``W.force``, ``W.torque``; the
    frictional twin of ``contact_forces``, same walk and the same parallel
    split of a large packing into particle ranges (``_friction_forces_range``;
    the halo carries the torque too).  The springs advance by v_t dt
    (dt = 0: evaluated, not advanced).

    Contact point at distance a_i = r_i - delta/2 from the centre of i along
    -n (and a_j = r_j - delta/2 from j along +n, so a_i + a_j = |l|).  Its
    relative tangential velocity, the rate of the spring:
    v_t = t . (v_i - v_j + D l) - (a_i omega_i + a_j omega_j),
    peculiar velocities plus the affine flow across the periodic image, and
    both rotations.  Force on i: f_n n + f_t t (on j the opposite); torques
    tau_i = -a_i f_t and tau_j = -a_j f_t (the same lever arms as in v_t, so
    the work of the contact forces is exactly minus the rate of the spring
    energies).  A pair out of contact drops its spring (xi = 0).

    ``law.tangential_affine = 0`` leaves the affine term D l out of v_t: the
    contact kinematics of LAMMPS' ``fix deform ... remap x`` (whose velocities
    are peculiar and whose pair styles never add the affine flow), used only
    by the golden comparison with LAMMPS; the physics is 1.
    """
    cdef const double* pos = &P.pos[0, 0]
    cdef const double* vel = &P.vel[0, 0]
    cdef const double* omega = &P.omega[0]
    cdef const double* radius = &P.radius[0]
    cdef double* force = &W.force[0, 0]
    cdef double* torque = &W.torque[0]
    cdef const int* pair_j = &L.pair_j[0]
    cdef const int* pair_start = &L.pair_start[0]
    cdef const signed char* pair_shift = &L.pair_shift[0, 0]
    cdef double* pair_xi = &L.pair_xi[0]
    cdef signed char* pair_slip = &L.pair_slip[0]
    cdef const int* pair_i = &L.pair_i[0]
    cdef double* packed = &W.packed[0, 0]
    cdef double* fi = &W.scratch[0, 0]
    cdef double* ti = &W.torque_i[0]
    cdef Py_ssize_t n = P.n, nchunks = W.halo.shape[0], c, i1, j, top, hs = W.halo.shape[1]
    cdef double sums[2 * MAX_CHUNKS]
    cdef int status_c[MAX_CHUNKS]
    cdef Py_ssize_t worst_c[MAX_CHUNKS]
    cdef Py_ssize_t top_c[MAX_CHUNKS]
    cdef double* halo
    cdef int status = STATUS_OK
    if nchunks <= 1:
        if BX_HAVE_AVX2 and not prepared:
            _pack_range(pos, vel, packed, 0, n)
        status = _friction_forces_range(pos, vel, omega, radius, packed, force, torque, fi, ti, NULL, pair_i,
                                        pair_j, pair_start, pair_shift, pair_xi, pair_slip, 0, n, Lx, Ly, Dx, Dy,
                                        law, dt, sums, worst, &top, prepared, defer)
        sxx[0] = sums[0]
        syy[0] = sums[1]
        return status
    halo = &W.halo[0, 0]
    if BX_HAVE_AVX2 and not prepared:  # every record first: a range reads the records of its j beyond its end
        for c in prange(nchunks, schedule="static"):
            _pack_range(pos, vel, packed, _chunk_start(n, nchunks, c), _chunk_start(n, nchunks, c + 1))
    for c in prange(nchunks, schedule="static"):
        worst_c[c] = -1
        status_c[c] = _friction_forces_range(pos, vel, omega, radius, packed, force, torque, fi, ti,
                                             halo + c * hs, pair_i, pair_j, pair_start, pair_shift, pair_xi,
                                             pair_slip,
                                             _chunk_start(n, nchunks, c), _chunk_start(n, nchunks, c + 1),
                                             Lx, Ly, Dx, Dy, law, dt, &sums[2 * c], &worst_c[c], &top_c[c], prepared,
                                             defer)
    sxx[0] = 0.0
    syy[0] = 0.0
    for c in range(nchunks):
        i1 = _chunk_start(n, nchunks, c + 1)
        if c + 1 < nchunks:
            for j in range(i1, top_c[c] + 1):
                if defer:  # the own sums first where a halo adds in, as the closing pass adds them
                    force[2 * j] += fi[2 * j]
                    force[2 * j + 1] += fi[2 * j + 1]
                    torque[j] += ti[j]
                    fi[2 * j] = 0.0
                    fi[2 * j + 1] = 0.0
                    ti[j] = 0.0
                force[2 * j] += halo[c * hs + 3 * (j - i1)]
                force[2 * j + 1] += halo[c * hs + 3 * (j - i1) + 1]
                torque[j] += halo[c * hs + 3 * (j - i1) + 2]
        sxx[0] += sums[2 * c]
        syy[0] += sums[2 * c + 1]
        if status_c[c] != STATUS_OK:
            status = status_c[c]
            worst[0] = worst_c[c]
    return status


cdef inline double box_half_kick(const double[::1] box, const double[:, ::1] ctrl, int a,
                                 double L_other, double half) noexcept nogil:
    """Ldot of a stress-controlled axis a after a half kick (eqs. 7-8):
    m_L Ldot' = m_L Ldot + dt/2 ((sigma_aa - target) L_other - gamma_L Ldot),
    with the contact stress of the last force evaluation; then capped at
    |Ldot'| <= C_RATE_MAX * L_a when that slot is > 0 (a gas compressed by a
    high target pressure would otherwise collapse onto itself faster than its
    contacts can push back)."""
    cdef double Ldot = box[B_LXDOT + a] + half * ((box[B_SXX + a] - ctrl[a, C_TARGET]) * L_other
                                                  - ctrl[a, C_DAMP] * box[B_LXDOT + a]) / ctrl[a, C_MASS]
    cdef double cap = ctrl[a, C_RATE_MAX] * box[B_LX + a]
    if cap > 0.0:
        if Ldot > cap:
            return cap
        if Ldot < -cap:
            return -cap
    return Ldot




cdef void _kick_range(double* vel, const double* acc, double* omega, const double* alpha, int friction,
                      double half, Py_ssize_t i0, Py_ssize_t i1) noexcept nogil:
    """Half kick v += a dt/2 (and omega with friction) of particles i0 .. i1-1."""
    cdef Py_ssize_t i
    for i in range(i0, i1):
        vel[2 * i] += half * acc[2 * i]
        vel[2 * i + 1] += half * acc[2 * i + 1]
    if friction:
        for i in range(i0, i1):
            omega[i] += half * alpha[i]


cdef double _drift_range(double* pos, const double* vel, double* ref, double lam0, double lam1, double dt,
                         Py_ssize_t i0, Py_ssize_t i1) noexcept nogil:
    """Drift with the affine remap of particles i0 .. i1-1; returns their
    largest squared displacement since the last build."""
    cdef Py_ssize_t i
    cdef double x, y, dx, dy, md2 = 0.0
    for i in range(i0, i1):
        x = lam0 * pos[2 * i] + dt * vel[2 * i]
        y = lam1 * pos[2 * i + 1] + dt * vel[2 * i + 1]
        pos[2 * i] = x
        pos[2 * i + 1] = y
        ref[2 * i] *= lam0
        ref[2 * i + 1] *= lam1
        dx = x - ref[2 * i]
        dy = y - ref[2 * i + 1]
        if dx * dx + dy * dy > md2:
            md2 = dx * dx + dy * dy
    return md2


cdef void _accelerate_range(const double* force, double* vel, double* acc, const double* invm, double gamma_b,
                            double half, int in_step, Py_ssize_t i0, Py_ssize_t i1) noexcept nogil:
    """a = (f - gamma_b v)/m and, ``in_step``, the half kick, of particles
    i0 .. i1-1 (frictionless)."""
    cdef Py_ssize_t i
    cdef double ax, ay
    for i in range(i0, i1):
        ax = (force[2 * i] - gamma_b * vel[2 * i]) * invm[i]
        ay = (force[2 * i + 1] - gamma_b * vel[2 * i + 1]) * invm[i]
        acc[2 * i] = ax
        acc[2 * i + 1] = ay
        if in_step:
            vel[2 * i] += half * ax
            vel[2 * i + 1] += half * ay


cdef extern from *:
    """
    /* The fused sweep below spells out every multiply-add that the separate
       loops it replaces had contracted (read off their machine code): GCC's
       FMA-chain heuristic for Zen (-mtune=znver*) declines some contractions
       when the loops are merged, which would round differently.  Without
       FMA hardware BX_FMA is a plain multiply and add, as those loops were. */
    #ifdef __FMA__
    #define BX_FMA(a, b, c) __builtin_fma((a), (b), (c))
    #else
    #define BX_FMA(a, b, c) ((a) * (b) + (c))
    #endif
    """
    double BX_FMA(double a, double b, double c) noexcept nogil


cdef extern from *:
    """
    /* _finish_and_start_range for two particles per AVX2 vector, (x_i, y_i,
       x_i+1, y_i+1): the same operations lane by lane, so the same bits.  The
       squared displacement dx^2 + dy^2 is fma(dx, dx, dy*dy) as the scalar
       sweep rounds it (lane 0 and 2 of fma(d, d, swap(d)^2)), and the largest
       one a running lane maximum (exact in any order).  Returns -1 where the
       build has no AVX2 (never called then). */
    #if defined(__AVX2__) && defined(__FMA__)
    /* the walk's (x, y, v_x, v_y) records of two particles, from x = (x, y, x', y')
       and v = (v_x, v_y, v_x', v_y'): what _pack_range copies, written by the sweep */
    static inline __attribute__((always_inline)) void bx_store_records2(double* rec, __m256d x, __m256d v)
    {
        _mm256_storeu_pd(rec, _mm256_permute2f128_pd(x, v, 0x20));
        _mm256_storeu_pd(rec + 4, _mm256_permute2f128_pd(x, v, 0x31));
    }

    /* the state of two particles, x = (x, y, x', y') and v = (v_x, v_y, v_x', v_y'): within a run of
       vector walks (prep) the records are its truth (advance writes pos and vel back from them before
       anything else reads those), else the state arrays */
    static inline __attribute__((always_inline)) void bx_load_state2(const int prep, const double* rec,
                                                                    const double* pos, const double* vel,
                                                                    __m256d* x, __m256d* v)
    {
        if (prep) {
            const __m256d r0 = _mm256_loadu_pd(rec), r1 = _mm256_loadu_pd(rec + 4);
            *x = _mm256_permute2f128_pd(r0, r1, 0x20);
            *v = _mm256_permute2f128_pd(r0, r1, 0x31);
        } else {
            *x = _mm256_loadu_pd(pos);
            *v = _mm256_loadu_pd(vel);
        }
    }

    static inline __attribute__((always_inline)) void bx_store_state2(const int prep, double* rec, double* pos,
                                                                     double* vel, __m256d x, __m256d v)
    {
        if (prep) {
            bx_store_records2(rec, x, v);
        } else {
            _mm256_storeu_pd(pos, x);
            _mm256_storeu_pd(vel, v);
        }
    }

    static inline __attribute__((always_inline)) double bx_sweep_avx2_impl(
        const int prep, const int add_own, double* restrict pos, double* restrict vel,
        double* restrict ref, double* restrict force, double* restrict fi, double* restrict packed,
        const double* restrict invm, double gamma_b, double half, double lam0, double lam1, double dt, ptrdiff_t i0, ptrdiff_t i1,
        ptrdiff_t* done)
    {
        const __m256d ngb = _mm256_set1_pd(-gamma_b), h = _mm256_set1_pd(half), vdt = _mm256_set1_pd(dt);
        const __m256d lam = _mm256_setr_pd(lam0, lam1, lam0, lam1);
        __m256d md2 = _mm256_setzero_pd();
        ptrdiff_t i = i0;
        for (; i + 2 <= i1; i += 2) {
            __m256d v, x0;
            bx_load_state2(prep, packed + 4 * i, pos + 2 * i, vel + 2 * i, &x0, &v);
            __m256d m = _mm256_setr_pd(invm[i], invm[i], invm[i + 1], invm[i + 1]);
            __m256d f = _mm256_loadu_pd(force + 2 * i);
            if (add_own)   /* the walk's own sums, added as its closing pass adds them */
                f = _mm256_add_pd(f, _mm256_loadu_pd(fi + 2 * i));
            if (prep) {    /* both accumulators zeroed for the next walk */
                _mm256_storeu_pd(force + 2 * i, _mm256_setzero_pd());
                _mm256_storeu_pd(fi + 2 * i, _mm256_setzero_pd());
            }
            __m256d a = _mm256_mul_pd(_mm256_fmadd_pd(ngb, v, f), m);
            v = _mm256_fmadd_pd(h, a, _mm256_fmadd_pd(h, a, v));
            __m256d x = _mm256_fmadd_pd(lam, x0, _mm256_mul_pd(vdt, v));
            bx_store_state2(prep, packed + 4 * i, pos + 2 * i, vel + 2 * i, x, v);
            __m256d r = _mm256_mul_pd(_mm256_loadu_pd(ref + 2 * i), lam);
            _mm256_storeu_pd(ref + 2 * i, r);
            __m256d d = _mm256_sub_pd(x, r);
            __m256d sw = _mm256_permute_pd(d, 0x5);   /* (dy, dx, dy', dx') */
            __m256d d2 = _mm256_fmadd_pd(d, d, _mm256_mul_pd(sw, sw));
            md2 = _mm256_max_pd(d2, md2);          /* d2 > md2 ? d2 : md2, per lane */
        }
        *done = i;
        double lanes[4];
        _mm256_storeu_pd(lanes, md2);
        return lanes[0] > lanes[2] ? lanes[0] : lanes[2];
    }

    static double bx_sweep_avx2(double* pos, double* vel, double* ref, double* force, double* fi,
                                double* packed, int add_own, const double* invm, double gamma_b, double half,
                                double lam0, double lam1, double dt, ptrdiff_t i0, ptrdiff_t i1, ptrdiff_t* done)
    {
        if (fi == NULL)
            return bx_sweep_avx2_impl(0, 0, pos, vel, ref, force, fi, packed, invm, gamma_b, half, lam0, lam1,
                                      dt, i0, i1, done);
        if (!add_own)
            return bx_sweep_avx2_impl(1, 0, pos, vel, ref, force, fi, packed, invm, gamma_b, half, lam0, lam1,
                                      dt, i0, i1, done);
        return bx_sweep_avx2_impl(1, 1, pos, vel, ref, force, fi, packed, invm, gamma_b, half, lam0, lam1, dt,
                                  i0, i1, done);
    }

    /* the same with the rotation (_finish_and_start_friction): omega, alpha,
       torque, radius and 1/m of the two particles as 128-bit vectors */
    static inline __attribute__((always_inline)) double bx_sweep_friction_avx2_impl(
        const int prep, const int add_own, double* restrict pos, double* restrict vel,
        double* restrict ref, double* restrict force, double* restrict fi, double* restrict packed,
        const double* restrict invm, double* restrict omega, double* restrict torque, double* restrict ti,
        const double* restrict radius, double gamma_b, double gamma_r, double half, double lam0, double lam1,
        double dt, ptrdiff_t i0, ptrdiff_t i1, ptrdiff_t* done)
    {
        const __m256d ngb = _mm256_set1_pd(-gamma_b), h = _mm256_set1_pd(half), vdt = _mm256_set1_pd(dt);
        const __m256d lam = _mm256_setr_pd(lam0, lam1, lam0, lam1);
        const __m128d two = _mm_set1_pd(2.0), gr2 = _mm_set1_pd(2.0 * gamma_r), h2 = _mm_set1_pd(half);
        __m256d md2 = _mm256_setzero_pd();
        ptrdiff_t i = i0;
        for (; i + 2 <= i1; i += 2) {
            __m256d v, x0;
            bx_load_state2(prep, packed + 4 * i, pos + 2 * i, vel + 2 * i, &x0, &v);
            __m128d m2 = _mm_loadu_pd(invm + i);                       /* (1/m_i, 1/m_i+1) */
            __m256d m = _mm256_permute4x64_pd(_mm256_castpd128_pd256(m2), 0x50);   /* (a, a, b, b) */
            __m256d f = _mm256_loadu_pd(force + 2 * i);
            __m128d tau = _mm_loadu_pd(torque + i);
            if (add_own) {   /* the walk's own sums, added as its closing pass adds them */
                f = _mm256_add_pd(f, _mm256_loadu_pd(fi + 2 * i));
                tau = _mm_add_pd(tau, _mm_loadu_pd(ti + i));
            }
            if (prep) {      /* the four accumulators zeroed for the next walk */
                _mm256_storeu_pd(force + 2 * i, _mm256_setzero_pd());
                _mm256_storeu_pd(fi + 2 * i, _mm256_setzero_pd());
                _mm_storeu_pd(torque + i, _mm_setzero_pd());
                _mm_storeu_pd(ti + i, _mm_setzero_pd());
            }
            __m256d a = _mm256_mul_pd(_mm256_fmadd_pd(ngb, v, f), m);
            __m128d r2 = _mm_loadu_pd(radius + i);
            __m128d inv_inertia = _mm_div_pd(_mm_mul_pd(two, m2), _mm_mul_pd(r2, r2));
            __m128d w = _mm_loadu_pd(omega + i);
            __m128d al = _mm_fmsub_pd(tau, inv_inertia, _mm_mul_pd(_mm_mul_pd(gr2, m2), w));
            v = _mm256_fmadd_pd(h, a, _mm256_fmadd_pd(h, a, v));
            _mm_storeu_pd(omega + i, _mm_fmadd_pd(h2, al, _mm_fmadd_pd(h2, al, w)));
            __m256d x = _mm256_fmadd_pd(lam, x0, _mm256_mul_pd(vdt, v));
            bx_store_state2(prep, packed + 4 * i, pos + 2 * i, vel + 2 * i, x, v);
            __m256d r = _mm256_mul_pd(_mm256_loadu_pd(ref + 2 * i), lam);
            _mm256_storeu_pd(ref + 2 * i, r);
            __m256d d = _mm256_sub_pd(x, r);
            __m256d sw = _mm256_permute_pd(d, 0x5);
            __m256d d2 = _mm256_fmadd_pd(d, d, _mm256_mul_pd(sw, sw));
            md2 = _mm256_max_pd(d2, md2);
        }
        *done = i;
        double lanes[4];
        _mm256_storeu_pd(lanes, md2);
        return lanes[0] > lanes[2] ? lanes[0] : lanes[2];
    }

    static double bx_sweep_friction_avx2(double* pos, double* vel, double* ref, double* force,
                                         double* fi, double* packed, int add_own, const double* invm,
                                         double* omega, double* torque, double* ti,
                                         const double* radius, double gamma_b, double gamma_r, double half,
                                         double lam0, double lam1, double dt, ptrdiff_t i0, ptrdiff_t i1,
                                         ptrdiff_t* done)
    {
        if (fi == NULL)
            return bx_sweep_friction_avx2_impl(0, 0, pos, vel, ref, force, fi, packed, invm, omega,
                                               torque, ti, radius, gamma_b, gamma_r, half, lam0, lam1, dt, i0, i1,
                                               done);
        if (!add_own)
            return bx_sweep_friction_avx2_impl(1, 0, pos, vel, ref, force, fi, packed, invm, omega,
                                               torque, ti, radius, gamma_b, gamma_r, half, lam0, lam1, dt, i0, i1,
                                               done);
        return bx_sweep_friction_avx2_impl(1, 1, pos, vel, ref, force, fi, packed, invm, omega, torque,
                                           ti, radius, gamma_b, gamma_r, half, lam0, lam1, dt, i0, i1, done);
    }
    #else
    static double bx_sweep_avx2(double* pos, double* vel, double* ref, double* force, double* fi,
                                double* packed, int add_own, const double* invm, double gamma_b, double half,
                                double lam0, double lam1, double dt, ptrdiff_t i0, ptrdiff_t i1, ptrdiff_t* done)
    {
        *done = i0;
        return -1.0;
    }
    static double bx_sweep_friction_avx2(double* pos, double* vel, double* ref, double* force,
                                         double* fi, double* packed, int add_own, const double* invm,
                                         double* omega, double* torque, double* ti,
                                         const double* radius, double gamma_b, double gamma_r, double half,
                                         double lam0, double lam1, double dt, ptrdiff_t i0, ptrdiff_t i1,
                                         ptrdiff_t* done)
    {
        *done = i0;
        return -1.0;
    }
    #endif
    """
    double bx_sweep_friction_avx2(double* pos, double* vel, double* ref, double* force, double* fi,
                                  double* packed, int add_own, const double* invm, double* omega,
                                  double* torque, double* ti, const double* radius, double gamma_b, double gamma_r,
                                  double half, double lam0, double lam1, double dt, Py_ssize_t i0, Py_ssize_t i1,
                                  Py_ssize_t* done) noexcept nogil
    double bx_sweep_avx2(double* pos, double* vel, double* ref, double* force, double* fi,
                         double* packed, int add_own, const double* invm, double gamma_b, double half, double lam0,
                         double lam1, double dt, Py_ssize_t i0, Py_ssize_t i1, Py_ssize_t* done) noexcept nogil


cdef inline void _load_state(int records, const double* packed, const double* pos, const double* vel,
                             Py_ssize_t i, double* x, double* y, double* vx, double* vy) noexcept nogil:
    """Particle i's position and velocity from its record (``records``: within
    a run of vector walks, where the records are the state) or from the arrays."""
    if records:
        x[0] = packed[4 * i]
        y[0] = packed[4 * i + 1]
        vx[0] = packed[4 * i + 2]
        vy[0] = packed[4 * i + 3]
    else:
        x[0] = pos[2 * i]
        y[0] = pos[2 * i + 1]
        vx[0] = vel[2 * i]
        vy[0] = vel[2 * i + 1]


cdef inline void _store_state(int records, double* packed, double* pos, double* vel, Py_ssize_t i,
                              double x, double y, double vx, double vy) noexcept nogil:
    """The counterpart of ``_load_state``: into the record or into the arrays."""
    if records:
        packed[4 * i] = x
        packed[4 * i + 1] = y
        packed[4 * i + 2] = vx
        packed[4 * i + 3] = vy
    else:
        pos[2 * i] = x
        pos[2 * i + 1] = y
        vel[2 * i] = vx
        vel[2 * i + 1] = vy


cdef double _finish_and_start_range(double* pos, double* vel, double* ref, double* force,
                                    double* fi, double* packed, int add_own, const double* invm, double gamma_b,
                                    double half, double lam0, double lam1, double dt, Py_ssize_t i0,
                                    Py_ssize_t i1) noexcept nogil:
    """One pass over particles i0 .. i1-1 that ends a step and starts the
    next (frictionless): a = (f - gamma_b v)/m, the closing half kick
    v += a dt/2, the opening half kick of the next step v += a dt/2 and its
    drift x <- lam x + v dt with the affine remap of ``ref``; returns the
    largest squared displacement since the last build.  The operations of
    ``_accelerate_range``, ``_kick_range`` and ``_drift_range`` one after
    the other, rounded as they round, in one sweep of the particle arrays
    instead of three.  The acceleration itself is not stored (see
    ``finish_and_start``).

    ``fi`` not NULL (the vector walk, see ``advance``): ``force`` and ``fi``
    are zeroed for the next walk, and the state is read from and written to
    the records in ``packed`` alone (``pos`` and ``vel`` are behind until
    ``advance`` writes them back); with ``add_own`` the force is
    ``force + fi``, the walk's reactions plus its own sums, added as the
    walk's closing pass adds them."""
    cdef Py_ssize_t i, start = i0
    cdef double ax, ay, vx, vy, x, y, x0, y0, rx, ry, dx, dy, d2, md2 = 0.0, fx, fy
    if BX_HAVE_AVX2 and _vector_walk_on:
        md2 = bx_sweep_avx2(pos, vel, ref, force, fi, packed, add_own, invm, gamma_b, half, lam0, lam1, dt, i0,
                            i1, &start)
    for i in range(start, i1):
        fx = force[2 * i]
        fy = force[2 * i + 1]
        if add_own:
            fx = fx + fi[2 * i]
            fy = fy + fi[2 * i + 1]
        if fi != NULL:
            force[2 * i] = 0.0
            force[2 * i + 1] = 0.0
            fi[2 * i] = 0.0
            fi[2 * i + 1] = 0.0
        # the records are the state within a run of vector walks (``fi`` not NULL, ``advance``)
        _load_state(fi != NULL, packed, pos, vel, i, &x0, &y0, &vx, &vy)
        ax = BX_FMA(-gamma_b, vx, fx) * invm[i]
        ay = BX_FMA(-gamma_b, vy, fy) * invm[i]
        vx = BX_FMA(half, ax, BX_FMA(half, ax, vx))
        vy = BX_FMA(half, ay, BX_FMA(half, ay, vy))
        x = BX_FMA(lam0, x0, dt * vx)
        y = BX_FMA(lam1, y0, dt * vy)
        _store_state(fi != NULL, packed, pos, vel, i, x, y, vx, vy)
        rx = ref[2 * i] * lam0
        ry = ref[2 * i + 1] * lam1
        ref[2 * i] = rx
        ref[2 * i + 1] = ry
        dx = x - rx
        dy = y - ry
        d2 = BX_FMA(dx, dx, dy * dy)
        if d2 > md2:
            md2 = d2
    return md2


cdef double _finish_and_start_friction(double* pos, double* vel, double* ref, double* force,
                                       double* fi, double* packed, int add_own, const double* invm, double* omega,
                                       double* torque, double* ti, const double* radius,
                                       double gamma_b, double gamma_r, double half, double lam0, double lam1,
                                       double dt, Py_ssize_t i0, Py_ssize_t i1) noexcept nogil:
    """``_finish_and_start_range`` with the rotation: alpha from the torque
    (as in ``accelerate``) and both half kicks of omega; with ``fi`` (and
    ``add_own``) the torques as the forces."""
    cdef Py_ssize_t i, start = i0
    cdef double ax, ay, al, vx, vy, inv_inertia, x, y, x0, y0, rx, ry, dx, dy, d2, md2 = 0.0, fx, fy, tau
    if BX_HAVE_AVX2 and _vector_walk_on:
        md2 = bx_sweep_friction_avx2(pos, vel, ref, force, fi, packed, add_own, invm, omega, torque, ti,
                                     radius, gamma_b, gamma_r, half, lam0, lam1, dt, i0, i1, &start)
    for i in range(start, i1):
        fx = force[2 * i]
        fy = force[2 * i + 1]
        tau = torque[i]
        if add_own:
            fx = fx + fi[2 * i]
            fy = fy + fi[2 * i + 1]
            tau = tau + ti[i]
        if fi != NULL:
            force[2 * i] = 0.0
            force[2 * i + 1] = 0.0
            fi[2 * i] = 0.0
            fi[2 * i + 1] = 0.0
            torque[i] = 0.0
            ti[i] = 0.0
        # the records are the state within a run of vector walks (``fi`` not NULL, ``advance``)
        _load_state(fi != NULL, packed, pos, vel, i, &x0, &y0, &vx, &vy)
        ax = BX_FMA(-gamma_b, vx, fx) * invm[i]
        ay = BX_FMA(-gamma_b, vy, fy) * invm[i]
        inv_inertia = (2.0 * invm[i]) / (radius[i] * radius[i])
        al = BX_FMA(tau, inv_inertia, -(2.0 * gamma_r * invm[i] * omega[i]))
        vx = BX_FMA(half, ax, BX_FMA(half, ax, vx))
        vy = BX_FMA(half, ay, BX_FMA(half, ay, vy))
        omega[i] = BX_FMA(half, al, BX_FMA(half, al, omega[i]))
        x = BX_FMA(lam0, x0, dt * vx)
        y = BX_FMA(lam1, y0, dt * vy)
        _store_state(fi != NULL, packed, pos, vel, i, x, y, vx, vy)
        rx = ref[2 * i] * lam0
        ry = ref[2 * i + 1] * lam1
        ref[2 * i] = rx
        ref[2 * i + 1] = ry
        dx = x - rx
        dy = y - ry
        d2 = BX_FMA(dx, dx, dy * dy)
        if d2 > md2:
            md2 = d2
    return md2


cdef inline int contact_stress(Particles P, Pairs L, Box B, Workspace W, const contact_law_t* law,
                               double dt_spring, Py_ssize_t* worst, int prepared, int defer) noexcept nogil:
    """Step 5 of ``advance``: contact forces (eq. 5) into ``W.force`` (and
    ``W.torque`` with friction) at the current positions and box rate, and
    the contact stress into box[B_SXX], box[B_SYY].  With friction the
    springs advance by v_t ``dt_spring`` (0: a force evaluation that is not
    a time step, e.g. the first one of a run, leaves them).  Returns the
    status of the force loop.  ``prepared``, ``defer``: see ``contact_forces``."""
    cdef double[::1] box = B.box
    cdef double sxx = 0.0, syy = 0.0, V
    cdef double Dx = box[B_LXDOT] / box[B_LX]
    cdef double Dy = box[B_LYDOT] / box[B_LY]
    cdef int status
    if law.friction:
        status = contact_forces_friction(P, L, W, box[B_LX], box[B_LY], Dx, Dy, law, dt_spring, &sxx, &syy,
                                         worst, prepared, defer)
    else:
        status = contact_forces(P, L, W, box[B_LX], box[B_LY], Dx, Dy, law, &sxx, &syy, worst, prepared, defer)
    V = box[B_LX] * box[B_LY]
    box[B_SXX] = sxx / V
    box[B_SYY] = syy / V
    return status


cdef void _merge_own_sums(Workspace W, Py_ssize_t n, int friction) noexcept nogil:
    """Add the own sums a deferred walk left in ``W.scratch`` (and
    ``W.torque_i``) to ``W.force`` (``W.torque``): the walk's closing pass,
    where no sweep follows (``advance``)."""
    cdef double* force = &W.force[0, 0]
    cdef const double* fi = &W.scratch[0, 0]
    cdef double* torque = &W.torque[0]
    cdef const double* ti = &W.torque_i[0]
    cdef Py_ssize_t i
    for i in range(2 * n):
        force[i] += fi[i]
    if friction:
        for i in range(n):
            torque[i] += ti[i]


cdef inline void accelerate(Particles P, Workspace W, const contact_law_t* law, double half,
                            int in_step) noexcept nogil:
    """Step 6 of ``advance`` on its own (the last step of a call, or after a
    failure): a = (f - gamma_b v) / m (eq. 2, background damping on the
    peculiar velocity) and, if ``in_step``, the half kick v += a dt/2.

    With friction the rotation gets alpha = (tau - gamma_r r^2 omega) / I
    with I = m r^2 / 2, so 1/I = 2 (1/m) / r^2 and gamma_r r^2 / I =
    2 gamma_r / m, and the half kick of omega, in the same pass as the
    translation."""
    cdef double[:, ::1] vel = P.vel
    cdef double[:, ::1] acc = P.acc
    cdef const double[::1] invm = P.invm
    cdef const double[:, ::1] force = W.force
    cdef Py_ssize_t i, n = P.n
    cdef double ax, ay, al, inv_inertia
    cdef Py_ssize_t c, nchunks
    cdef double gamma_b = law.gamma_b, gamma_r = law.gamma_r
    cdef double[::1] omega
    cdef double[::1] alpha
    cdef const double[::1] radius
    cdef const double[::1] torque
    if law.friction:
        omega = P.omega
        alpha = P.alpha
        radius = P.radius
        torque = W.torque
        for i in range(n):
            ax = (force[i, 0] - gamma_b * vel[i, 0]) * invm[i]
            ay = (force[i, 1] - gamma_b * vel[i, 1]) * invm[i]
            inv_inertia = (2.0 * invm[i]) / (radius[i] * radius[i])
            al = torque[i] * inv_inertia - 2.0 * gamma_r * invm[i] * omega[i]
            acc[i, 0] = ax
            acc[i, 1] = ay
            alpha[i] = al
            if in_step:
                vel[i, 0] += half * ax
                vel[i, 1] += half * ay
                omega[i] += half * al
        return
    if W.halo.shape[0] > 1:  # a large packing: its ranges in parallel, elementwise (no rounding change)
        nchunks = W.halo.shape[0]
        for c in prange(nchunks, schedule="static"):
            _accelerate_range(&force[0, 0], &vel[0, 0], &acc[0, 0], &invm[0], gamma_b, half, in_step,
                              _chunk_start(n, nchunks, c), _chunk_start(n, nchunks, c + 1))
        return
    for i in range(n):
        ax = (force[i, 0] - gamma_b * vel[i, 0]) * invm[i]
        ay = (force[i, 1] - gamma_b * vel[i, 1]) * invm[i]
        acc[i, 0] = ax
        acc[i, 1] = ay
        if in_step:
            vel[i, 0] += half * ax
            vel[i, 1] += half * ay


cdef double finish_and_start(Particles P, Workspace W, const contact_law_t* law, double half, double dt,
                             const double* lam, int prep, int add_own) noexcept nogil:
    """Step 6 of a step and steps 1 and 3 of the next in one sweep of the
    particle arrays (``_finish_and_start_range``, ``_finish_and_start_friction``):
    accelerations, both half kicks and the drift with the affine remap
    ``lam``; returns the largest squared displacement since the last build.
    A large packing sweeps its ranges in parallel (elementwise, and the
    largest displacement is exact in any order).

    ``prep`` (the vector walk, see ``advance``): the sweep zeroes the
    walk's accumulators for the next walk and writes its records;
    ``add_own``: the walk left its own sums in ``W.scratch`` (and
    ``W.torque_i``) and the sweep adds them (zero where a split walk's
    halo merge added them already).

    ``P.acc`` and ``P.alpha`` are not written: within a call nothing reads
    them (only the opening half kick of a step that no sweep started does,
    the first of a call), and every call that ends at a step boundary ends
    with ``accelerate``, which writes them from the last forces; storing
    them here cost 16 bytes per particle and step (24 with friction) that
    were overwritten unread."""
    cdef Py_ssize_t n = P.n, nchunks = W.halo.shape[0], c
    cdef double md2 = 0.0
    cdef double md2_c[MAX_CHUNKS]
    cdef double* pos = &P.pos[0, 0]
    cdef double* vel = &P.vel[0, 0]
    cdef double* ref = &P.ref[0, 0]
    cdef double* force = &W.force[0, 0]
    cdef const double* invm = &P.invm[0]
    cdef double* omega = &P.omega[0]
    cdef double* torque = &W.torque[0]
    cdef const double* radius = &P.radius[0]
    cdef double* fi = &W.scratch[0, 0] if prep else NULL
    cdef double* ti = &W.torque_i[0]
    cdef double* packed = &W.packed[0, 0]
    cdef double gamma_b = law.gamma_b, gamma_r = law.gamma_r, lam0 = lam[0], lam1 = lam[1]
    if nchunks <= 1:
        if law.friction:
            return _finish_and_start_friction(pos, vel, ref, force, fi, packed, add_own, invm, omega,
                                              torque, ti, radius, gamma_b, gamma_r, half, lam0, lam1, dt, 0, n)
        return _finish_and_start_range(pos, vel, ref, force, fi, packed, add_own, invm, gamma_b, half, lam0,
                                       lam1, dt, 0, n)
    for c in prange(nchunks, schedule="static"):
        if law.friction:
            md2_c[c] = _finish_and_start_friction(pos, vel, ref, force, fi, packed, add_own, invm, omega,
                                                  torque, ti, radius, gamma_b, gamma_r, half, lam0, lam1, dt,
                                                  _chunk_start(n, nchunks, c), _chunk_start(n, nchunks, c + 1))
        else:
            md2_c[c] = _finish_and_start_range(pos, vel, ref, force, fi, packed, add_own, invm, gamma_b, half, lam0,
                                               lam1, dt, _chunk_start(n, nchunks, c),
                                               _chunk_start(n, nchunks, c + 1))
    for c in range(nchunks):
        if md2_c[c] > md2:
            md2 = md2_c[c]
    return md2


cdef inline void box_advance(double[::1] bv, const double[:, ::1] ctrl, double t, double dt, double half,
                             double* lam) noexcept nogil:
    """Step 2 of ``advance``: strain-controlled axes take L(t) from their
    leg; stress-controlled axes do a half kick of Ldot (eqs. 7-8) and a
    drift; writes the per-axis stretch lam = L'/L."""
    cdef int a
    cdef double Lnew[2]
    cdef double Ldotnew[2]
    cdef double L[2]
    L[0] = bv[B_LX]
    L[1] = bv[B_LY]
    for a in range(2):
        if ctrl[a, C_MODE] == MODE_STRAIN:
            strain_leg(ctrl, a, t, &Lnew[a], &Ldotnew[a])
        elif ctrl[a, C_MODE] == MODE_STRESS:
            Ldotnew[a] = box_half_kick(bv, ctrl, a, L[1 - a], half)
            Lnew[a] = L[a] + dt * Ldotnew[a]
        else:
            Lnew[a] = L[a]
            Ldotnew[a] = 0.0
        lam[a] = Lnew[a] / L[a]
        bv[B_LX + a] = Lnew[a]
        bv[B_LXDOT + a] = Ldotnew[a]


# ----------------------------------------------------------------- the step loop

def advance(Particles particles not None,  # INOUT
            Pairs pairs not None,          # INOUT
            Box box not None,              # INOUT box vector, IN control rows
            ContactLaw law not None,       # IN
            Stepping stepping not None,    # IN
            Workspace work not None,       # OUT (INOUT: the stash across a list overflow)
            long long[::1] count,          # INOUT (I_NSIZE,) counters
            long long nsteps,              # IN
            bint force_rebuild):           # IN
    """Advance the system by `nsteps` velocity-Verlet steps without the GIL.

    One step (the order of hooks, as in LAMMPS' Developer_flow):

    1. half kick: v += a dt/2 (a from the previous step's forces);
    2. box: strain-controlled axes take L(t+dt) from their leg; stress-
       controlled axes do a half kick of Ldot with
       m_L Lx'' = -gamma_L Lx' + (sigma_xx - target) Ly (eqs. 7-8) and a drift;
    3. drift with the affine remap: x <- (L'/L) x + v dt;
    4. neighbour list rebuilt if any particle moved more than allowed by the
       skin (displacement relative to the affinely advected build positions,
       with the box's own shrinking of pair distances accounted for);
    5. forces: contacts (eq. 5) plus background damping -gamma_b v (eq. 2);
    6. half kick of v, and of Ldot for stress-controlled axes.

    ``force_rebuild`` rebuilds the list before the first step (positions
    changed by hand).  Returns the status bits; on any status the state is
    at a step boundary, except for STATUS_LIST_OVERFLOW, where
    count[I_PENDING] marks the step as half done so that a call with a
    larger list resumes it exactly.  At a step boundary ``particles.acc``
    (and ``alpha``) are the accelerations of the last forces; the sweeps
    within a call do not store them (``finish_and_start``), so a half-done
    step's are not.

    Friction (``law.mu > 0``): steps 1 and 6 kick omega as well, step 4
    carries the spring history over, step 5 runs
    ``contact_forces_friction``.  With mu = 0 none of that runs: the
    frictionless step is the code of before friction, bit for bit.
    ``stepping.rebuild_every_step`` rebuilds the list at every step (a test
    of the history bookkeeping).
    """
    _need_length("count", count.shape[0], I_NSIZE)
    _need_length("force", work.force.shape[0], particles.n)
    _need_length("pair_start", pairs.pair_start.shape[0], particles.n + 1)
    _need_length("pair_rs", work.pair_rs.shape[0], pairs.capacity)
    cdef double[:, ::1] pos = particles.pos
    cdef double[:, ::1] vel = particles.vel
    cdef double[:, ::1] acc = particles.acc
    cdef double[:, ::1] ref = particles.ref
    cdef double[::1] omega = particles.omega
    cdef double[::1] alpha = particles.alpha
    cdef double[::1] bv = box.box
    cdef const double[:, ::1] ctrl = box.ctrl
    cdef const contact_law_t* cl = &law.c
    cdef const stepping_t* st = &stepping.c
    cdef Py_ssize_t n = particles.n, i, worst = -1
    cdef long long s
    cdef int status = STATUS_OK, a, rebuild, started = 0
    cdef double dt = st.dt, skin = st.skin, r_max = st.r_max
    cdef double half = 0.5 * dt
    cdef double lam[2]
    cdef double t, x, y, dx, dy, md2 = 0.0, lam_min, allowed
    cdef int friction = cl.friction
    cdef Py_ssize_t c, nchunks = work.halo.shape[0]
    cdef double md2_c[MAX_CHUNKS]
    # the vector walk shares its bookkeeping with the sweep that follows it
    # (finish_and_start): the sweep zeroes the walk's accumulators and writes
    # its records (``ready``: they are, no rebuild since); the walk also leaves
    # its own sums for the sweep to add (``defer``; a split walk adds them itself
    # where a halo follows, see contact_forces); same operations in the same
    # order, same bits
    cdef int prep = BX_HAVE_AVX2 and _vector_walk_on
    cdef int defer = prep
    cdef int ready = 0
    cdef int stale = 0  # the records hold the state, pos and vel are behind (see _unpack_records)
    with nogil:
        if force_rebuild and count[I_PENDING] == 0:
            status = build_list(particles, pairs, box, work, st, count, friction)
        if status == STATUS_OK and count[I_FORCES_READY] == 0 and count[I_PENDING] == 0:
            # velocity Verlet needs the forces of the initial positions
            status = contact_stress(particles, pairs, box, work, cl, 0.0, &worst, 0, 0)
            accelerate(particles, work, cl, half, 0)
            count[I_FORCES_READY] = 1
            if status != STATUS_OK:
                count[I_FAIL_STEP] = count[I_STEP]
                if worst >= 0:
                    count[I_FAIL_INDEX] = worst
        s = 0
        while s < nsteps and status == STATUS_OK:
            if count[I_PENDING] == 0:
                if not started:  # (else the previous step's closing sweep did steps 1-3)
                    # 1. half kick
                    if nchunks > 1:
                        for c in prange(nchunks, schedule="static"):
                            _kick_range(&vel[0, 0], &acc[0, 0], &omega[0], &alpha[0], friction, half,
                                        _chunk_start(n, nchunks, c), _chunk_start(n, nchunks, c + 1))
                    elif friction:
                        for i in range(n):
                            vel[i, 0] += half * acc[i, 0]
                            vel[i, 1] += half * acc[i, 1]
                            omega[i] += half * alpha[i]
                    else:
                        for i in range(n):
                            vel[i, 0] += half * acc[i, 0]
                            vel[i, 1] += half * acc[i, 1]
                    # 2. box
                    box_advance(bv, ctrl, (count[I_STEP] + 1) * dt, dt, half, lam)
                    # 3. drift with affine remap; displacement since the last build
                    md2 = 0.0
                    if nchunks > 1:  # elementwise, and the largest displacement is exact in any order
                        for c in prange(nchunks, schedule="static"):
                            md2_c[c] = _drift_range(&pos[0, 0], &vel[0, 0], &ref[0, 0], lam[0], lam[1], dt,
                                                    _chunk_start(n, nchunks, c), _chunk_start(n, nchunks, c + 1))
                        for c in range(nchunks):
                            if md2_c[c] > md2:
                                md2 = md2_c[c]
                    for i in range(n if nchunks == 1 else 0):
                        x = lam[0] * pos[i, 0] + dt * vel[i, 0]
                        y = lam[1] * pos[i, 1] + dt * vel[i, 1]
                        pos[i, 0] = x
                        pos[i, 1] = y
                        ref[i, 0] *= lam[0]
                        ref[i, 1] *= lam[1]
                        dx = x - ref[i, 0]
                        dy = y - ref[i, 1]
                        if dx * dx + dy * dy > md2:
                            md2 = dx * dx + dy * dy
                started = 0
                # 4. list validity: a pair beyond r_i+r_j+skin at build time is at
                # least lam_min (r_i+r_j+skin) - 2 d_max apart now.
                lam_min = bv[B_LX] / bv[B_LX_BUILD]
                if bv[B_LY] / bv[B_LY_BUILD] < lam_min:
                    lam_min = bv[B_LY] / bv[B_LY_BUILD]
                if lam_min > 1.0:
                    lam_min = 1.0
                allowed = lam_min * skin - (1.0 - lam_min) * 2.0 * r_max
                rebuild = 2.0 * sqrt(md2) >= allowed or st.rebuild_every_step
                if not isfinite(md2):
                    status = STATUS_NONFINITE
                    count[I_FAIL_STEP] = count[I_STEP] + 1
                    break
            else:
                rebuild = 1
            count[I_PENDING] = 0
            if rebuild:
                ready = 0  # the reorder makes the records stale and uses the scratch rows
                if stale:
                    _unpack_records(&work.packed[0, 0], &pos[0, 0], &vel[0, 0], n)
                    stale = 0
                status = build_list(particles, pairs, box, work, st, count, friction)
                if status == STATUS_LIST_OVERFLOW:
                    count[I_PENDING] = 1
                    break
                if status != STATUS_OK:
                    count[I_FAIL_STEP] = count[I_STEP] + 1
                    break
            # 5. forces at t + dt; 6. half kick of Ldot (it needs the stress only), then of v
            status = contact_stress(particles, pairs, box, work, cl, dt, &worst, ready, defer)
            ready = 0
            for a in range(2):
                if ctrl[a, C_MODE] == MODE_STRESS:
                    bv[B_LXDOT + a] = box_half_kick(bv, ctrl, a, bv[B_LX + 1 - a], half)
            count[I_STEP] += 1
            s += 1
            if status == STATUS_OK and s < nsteps and isfinite(bv[B_SXX]) and isfinite(bv[B_SYY]) \
                    and isfinite(bv[B_LX]) and isfinite(bv[B_LY]):
                # the half kick of v, and steps 1-3 of the next step, in one sweep
                box_advance(bv, ctrl, (count[I_STEP] + 1) * dt, dt, half, lam)
                md2 = finish_and_start(particles, work, cl, half, dt, lam, prep, defer)
                ready = prep
                stale = prep
                started = 1
                continue
            if stale:
                _unpack_records(&work.packed[0, 0], &pos[0, 0], &vel[0, 0], n)
                stale = 0
            if defer:
                _merge_own_sums(work, n, friction)
            accelerate(particles, work, cl, half, 1)
            if status != STATUS_OK:
                count[I_FAIL_STEP] = count[I_STEP]
                if worst >= 0:
                    count[I_FAIL_INDEX] = worst
                break
            if not (isfinite(bv[B_SXX]) and isfinite(bv[B_SYY]) and isfinite(bv[B_LX])
                    and isfinite(bv[B_LY])):
                status = STATUS_NONFINITE
                count[I_FAIL_STEP] = count[I_STEP]
                break
        if stale:  # a break before the write-back (a non-finite displacement)
            _unpack_records(&work.packed[0, 0], &pos[0, 0], &vel[0, 0], n)
    return status


def build_pairs(Particles particles not None,  # INOUT (sorted by cell)
                Pairs pairs not None,          # OUT list, INOUT history
                Box box not None,              # INOUT (build lengths)
                ContactLaw law not None,       # IN (friction: carry the history over)
                Stepping stepping not None,    # IN
                Workspace work not None,       # OUT
                long long[::1] count):         # INOUT
    """Rebuild the neighbour list now (sorting particles by cell, carrying
    the spring history over with friction); returns a status."""
    _need_length("count", count.shape[0], I_NSIZE)
    _need_length("pair_start", pairs.pair_start.shape[0], particles.n + 1)
    _need_length("pair_rs", work.pair_rs.shape[0], pairs.capacity)
    cdef int status
    with nogil:
        status = build_list(particles, pairs, box, work, &stepping.c, count, law.c.friction)
    return status


# ----------------------------------------------------------------- measurements

cdef inline void _record_contact(double* s, int[::1] contacts_per_particle, int[::1] contact_i,
                                 int[::1] contact_j, double[:, ::1] contact_data, Py_ssize_t nc,
                                 Py_ssize_t i, Py_ssize_t j, double dx, double dy, double d2,
                                 double nx, double ny, double delta, double rs, double r_i, double r_j,
                                 double k, double fn, double fx, double fy, double ft,
                                 int sliding) noexcept nogil:
    """The sums every contact adds to ``s`` (stress of the full force
    (fx, fy), fabric, stiffness / k, count, elastic energy, largest overlap),
    its count at both particles, and its row of the contact list when the
    buffers hold it (l_x, l_y, delta, f_n, f_t, sliding)."""
    cdef double vi = M_PI * r_i * r_i
    cdef double vj = M_PI * r_j * r_j
    s[S_FX_LX] += fx * dx
    s[S_FY_LY] += fy * dy
    s[S_FX_LY] += fx * dy
    s[S_FY_LX] += fy * dx
    s[S_FAB_XX] += (vi + vj) * nx * nx
    s[S_FAB_YY] += (vi + vj) * ny * ny
    s[S_FAB_XY] += (vi + vj) * nx * ny
    s[S_K_XXXX] += d2 * nx * nx * nx * nx
    s[S_K_YYYY] += d2 * ny * ny * ny * ny
    s[S_K_XXYY] += d2 * nx * nx * ny * ny
    s[S_CONTACTS] += 1.0
    s[S_ELASTIC] += 0.5 * k * delta * delta
    if 2.0 * delta / rs > s[S_MAX_OVERLAP]:
        s[S_MAX_OVERLAP] = 2.0 * delta / rs
    contacts_per_particle[i] += 1
    contacts_per_particle[j] += 1
    if nc < contact_i.shape[0]:
        contact_i[nc] = <int>i
        contact_j[nc] = <int>j
        contact_data[nc, 0] = dx
        contact_data[nc, 1] = dy
        contact_data[nc, 2] = delta
        contact_data[nc, 3] = fn
        contact_data[nc, 4] = ft
        contact_data[nc, 5] = sliding


cdef Py_ssize_t _contact_sums_friction(const double[:, ::1] pos, const double[:, ::1] vel,
                                       const double[::1] radius, const int[::1] pair_i,
                                       const int[::1] pair_j, const signed char[:, ::1] pair_shift,
                                       Py_ssize_t npairs, double Lx, double Ly, double Dx, double Dy,
                                       double k, double gamma_p, int clip, double* s,
                                       int[::1] contacts_per_particle, int[::1] contact_i,
                                       int[::1] contact_j, double[:, ::1] contact_data,
                                       const double[::1] omega, const double[::1] pair_xi,
                                       const signed char[::1] pair_slip, double k_t,
                                       double gamma_t, double mu) noexcept nogil:
    """The loop of ``contact_sums`` with friction (mu > 0): the full contact
    force and the frictional sums; returns the number of contacts."""
    cdef Py_ssize_t p, i, j, nc = 0
    cdef double dx, dy, d2, rs, nx, ny, delta, fn, ft, fx, fy, dvx, dvy, vt, xi_kept
    cdef int sliding
    for p in range(npairs):
        i = pair_i[p]
        j = pair_j[p]
        dx = pos[i, 0] - pos[j, 0] + pair_shift[p, 0] * Lx
        dy = pos[i, 1] - pos[j, 1] + pair_shift[p, 1] * Ly
        rs = radius[i] + radius[j]
        d2 = dx * dx + dy * dy
        if d2 >= rs * rs:
            continue
        dvx = vel[i, 0] - vel[j, 0] + Dx * dx
        dvy = vel[i, 1] - vel[j, 1] + Dy * dy
        fn = normal_force(dx, dy, d2, dvx, dvy, rs, k, gamma_p, clip, &nx, &ny, &delta)
        vt = -ny * dvx + nx * dvy - ((radius[i] - 0.5 * delta) * omega[i]
                                     + (radius[j] - 0.5 * delta) * omega[j])
        ft = tangential_force(pair_xi[p], vt, fn, k_t, 1.0 / k_t, gamma_t, mu, 0.0, &xi_kept, &sliding)
        if pair_slip[p] and not sliding:
            ft = mu * fn if ft > 0.0 else -mu * fn
            sliding = 1
        fx = fn * nx - ft * ny
        fy = fn * ny + ft * nx
        s[S_SLIDING] += sliding
        if fn > 0.0:
            s[S_LOADED] += 1.0
            s[S_MOBILIZED] += (ft if ft > 0.0 else -ft) / (mu * fn)
        s[S_TANGENTIAL_ELASTIC] += 0.5 * k_t * pair_xi[p] * pair_xi[p]
        if not sliding:
            s[S_KT_XXYY] += d2 * nx * nx * ny * ny
        _record_contact(s, contacts_per_particle, contact_i, contact_j, contact_data, nc, i, j, dx, dy, d2,
                        nx, ny, delta, rs, radius[i], radius[j], k, fn, fx, fy, ft, sliding)
        nc += 1
    return nc


def contact_sums(Particles particles not None,  # IN
                 Pairs pairs not None,          # IN
                 Py_ssize_t npairs,             # IN: listed pairs
                 const double[::1] box,         # IN (B_NSIZE,) box vector
                 ContactLaw law not None,       # IN
                 ContactRecord record not None):  # OUT
    """Tensor sums over the current contacts (eqs. 22-24), one pass.

    ``record.sums`` (length S_NSIZE) receives the unnormalised sums named by the
    ``S_*`` slots above (the caller divides by the area): stress
    sum f_a l_b, fabric sum (V_i + V_j) n_a n_b, stiffness / k
    sum |l|^2 n_a n_b n_c n_d, the number of contacts, the elastic energy and
    the largest overlap; with friction also the sliding contacts, the
    mobilized friction, the tangential spring energy and the stiffness sum of
    the sticking contacts' tangential springs.  The contacts themselves go
    to ``record.contact_i/j`` and ``record.contact_data`` columns (l_x, l_y, delta, f_n, f_t,
    sliding) when those buffers are long enough (else only the sums are
    computed).  Returns the number of contacts.

    The force is the full contact force f_n n + f_t t, evaluated at the
    current velocities with the stored springs (``tangential_force`` without
    advancing them).  A contact is sliding if the last time step left it at
    the Coulomb limit (``pair_slip``) or if the springs exceed it at the
    current velocities; a sliding contact carries f_t = +-mu f_n.
    """
    _need_length("box", box.shape[0], B_NSIZE)
    _need_length("contacts_per_particle", record.contacts_per_particle.shape[0], particles.n)
    if npairs < 0 or npairs > pairs.capacity:
        raise ValueError(f"npairs = {npairs} outside [0, {pairs.capacity}]")
    # locals as in the loop before the typed contract: the compiler then keeps the
    # sums in registers exactly as it did, so the measurements stay bit-identical
    cdef const double[:, ::1] pos = particles.pos
    cdef const double[:, ::1] vel = particles.vel
    cdef const double[::1] radius = particles.radius
    cdef const int[::1] pair_i = pairs.pair_i
    cdef const int[::1] pair_j = pairs.pair_j
    cdef const signed char[:, ::1] pair_shift = pairs.pair_shift
    cdef double[::1] out = record.sums
    cdef int[::1] contacts_per_particle = record.contacts_per_particle
    cdef int[::1] contact_i = record.contact_i
    cdef int[::1] contact_j = record.contact_j
    cdef double[:, ::1] contact_data = record.contact_data
    cdef double Lx = box[B_LX], Ly = box[B_LY], Lxdot = box[B_LXDOT], Lydot = box[B_LYDOT]
    cdef double k = law.c.k, gamma_p = law.c.gamma_p, k_t = law.c.k_t, gamma_t = law.c.gamma_t
    cdef double mu = law.c.mu
    cdef int clip = law.c.clip
    cdef Py_ssize_t p, i, j, nc = 0
    cdef double dx, dy, d2, rs, nx, ny, delta, fn
    cdef double Dx = Lxdot / Lx, Dy = Lydot / Ly
    cdef double s[S_NSIZE]
    cdef int q
    for q in range(S_NSIZE):
        s[q] = 0.0
    for i in range(contacts_per_particle.shape[0]):
        contacts_per_particle[i] = 0
    if mu > 0.0:
        with nogil:
            nc = _contact_sums_friction(pos, vel, radius, pair_i, pair_j, pair_shift, npairs, Lx, Ly,
                                        Dx, Dy, k, gamma_p, clip, s, contacts_per_particle,
                                        contact_i, contact_j, contact_data, particles.omega,
                                        pairs.pair_xi, pairs.pair_slip, k_t, gamma_t, mu)
        for q in range(S_NSIZE):
            out[q] = s[q]
        return nc
    with nogil:
        for p in range(npairs):
            i = pair_i[p]
            j = pair_j[p]
            dx = pos[i, 0] - pos[j, 0] + pair_shift[p, 0] * Lx
            dy = pos[i, 1] - pos[j, 1] + pair_shift[p, 1] * Ly
            rs = radius[i] + radius[j]
            d2 = dx * dx + dy * dy
            if d2 >= rs * rs:
                continue
            fn = normal_force(dx, dy, d2, vel[i, 0] - vel[j, 0] + Dx * dx, vel[i, 1] - vel[j, 1] + Dy * dy,
                              rs, k, gamma_p, clip, &nx, &ny, &delta)
            _record_contact(s, contacts_per_particle, contact_i, contact_j, contact_data, nc, i, j, dx, dy,
                            d2, nx, ny, delta, rs, radius[i], radius[j], k, fn, fn * nx, fn * ny, 0.0, 0)
            nc += 1
    for q in range(S_NSIZE):
        out[q] = s[q]
    return nc
