# cython: language_level=3
"""Hot loops of the periodic biaxial-box DEM: neighbour list, contact forces,
velocity-Verlet integration with box control, contact tensor sums.

Everything here runs without the GIL on typed, C-contiguous memoryviews that
Python (``solver.kernels``) validates and preallocates.  Nothing raises: the
kernels return status bits (``STATUS_*``) that ``solver.errors`` turns into
exceptions with an actionable message.

Conventions (METHOD.md sections 1-5)
------------------------------------
* Positions are real coordinates, unwrapped between neighbour-list builds.
  The box deforms affinely: every step, ``x <- lambda * x + v * dt`` with
  ``lambda = L(t+dt)/L(t)`` per axis, so ``v`` is the fluctuating (peculiar)
  velocity, relative to the affine flow ``x * Ldot/L``.
* A pair ``k`` of the half list stores its periodic image as integer shifts so
  that the branch vector is ``l = x_i - x_j + shift * L`` (minimum image at
  build time; valid until the next build by the displacement criterion).
* The contact normal force (eq. 5) is ``f = (k delta + gamma_p ddelta/dt) n``
  with ``ddelta/dt = -n . (v_i - v_j + D l)``, ``D = diag(Ldot/L)``: the affine
  relative velocity across periodic images is included.
* Friction (mu > 0, a separate force routine; mu = 0 runs the frictionless
  code unchanged): each disk has an angular velocity ``omega`` (moment of
  inertia m r^2/2) and the contact a tangential spring ``xi`` along
  t = (-n_y, n_x), kept in ``pair_xi`` parallel to the half list and carried
  over by (min id, max id) at every rebuild (``build_list``).  See
  ``tangential_force`` for the Cundall-Strack law.
"""
from libc.math cimport sqrt, cos, sin, exp, floor, isfinite, fabs, M_PI

# The kernel contract, defined here once.  ``cpdef enum`` makes every name a
# module-level int as well, which ``solver.state``, ``solver.kernels``,
# ``solver.errors`` and ``solver.measure`` read (never a copy by hand).

# status bits returned by the kernels
cpdef enum:
    STATUS_OK = 0
    STATUS_NONFINITE = 1
    STATUS_OVERLAP = 2
    STATUS_LIST_OVERFLOW = 4
    STATUS_BOX_TOO_SMALL = 8

# indices into the box-state vector `box`
cpdef enum:
    B_LX = 0
    B_LY = 1
    B_LXDOT = 2
    B_LYDOT = 3
    B_LX_BUILD = 4      # box lengths at the last neighbour-list build
    B_LY_BUILD = 5
    B_SXX = 6           # contact stress of the last force evaluation [N/m]
    B_SYY = 7
    B_NSIZE = 8

# indices into the per-axis control rows `ctrl[a, :]`
cpdef enum:
    C_MODE = 0          # MODE_*
    C_LREF = 1          # box length at zero strain [m]
    C_EPS0 = 2          # strain at leg start (compression positive)
    C_DEPS = 3          # strain increment of the leg
    C_T0 = 4            # leg start time [s]
    C_T = 5             # leg duration [s]
    C_PROFILE = 6       # PROFILE_*
    C_TARGET = 7        # target stress for stress control [N/m]
    C_MASS = 8          # box mass m_L [kg]
    C_DAMP = 9          # box damping gamma_L [N s/m]
    C_RATE_MAX = 10     # largest |Ldot|/L of a stress-controlled axis [1/s]; 0: no cap
    C_NSIZE = 11

# values of ctrl[a, C_MODE] and ctrl[a, C_PROFILE]
cpdef enum:
    MODE_STRAIN = 0
    MODE_STRESS = 1
    MODE_FIXED = 2
    PROFILE_HALF_COSINE = 0
    PROFILE_LINEAR = 1

# indices into the integer counters `count`
cpdef enum:
    I_STEP = 0          # global step index (time = step * dt)
    I_NPAIRS = 1
    I_PENDING = 2       # 1: positions advanced, forces of this step not yet computed
    I_REBUILDS = 3
    I_FAIL_STEP = 4
    I_FAIL_INDEX = 5
    I_FORCES_READY = 6  # 1 once acc holds the forces of the current positions
    I_STASHED = 7       # 1 while the stash holds the spring history of a list being rebuilt
    I_NSIZE = 8

# slots of the tensor-sum vector of `contact_sums` (unnormalised sums)
cpdef enum:
    S_FX_LX = 0         # sum f_x l_x            (stress, times the area)
    S_FY_LY = 1         # sum f_y l_y
    S_FX_LY = 2         # sum f_x l_y
    S_FY_LX = 3         # sum f_y l_x
    S_FAB_XX = 4        # sum (V_i + V_j) n_x n_x (fabric, times the area)
    S_FAB_YY = 5        # sum (V_i + V_j) n_y n_y
    S_FAB_XY = 6        # sum (V_i + V_j) n_x n_y
    S_K_XXXX = 7        # sum |l|^2 n_x^4        (stiffness / k, times the area)
    S_K_YYYY = 8        # sum |l|^2 n_y^4
    S_K_XXYY = 9        # sum |l|^2 n_x^2 n_y^2
    S_CONTACTS = 10     # number of contacts
    S_ELASTIC = 11      # elastic energy sum k delta^2 / 2 [J]
    S_MAX_OVERLAP = 12  # largest 2 delta / (r_i + r_j)
    S_SLIDING = 13      # number of contacts at the Coulomb limit
    S_MOBILIZED = 14    # sum |f_t| / (mu f_n) over contacts with f_n > 0
    S_LOADED = 15       # number of contacts with f_n > 0
    S_TANGENTIAL_ELASTIC = 16  # tangential spring energy sum k_t xi^2 / 2 [J]
    S_KT_XXYY = 17      # sum over sticking contacts |l|^2 n_x^2 n_y^2 (stiffness / k_t)
    S_NSIZE = 18


cdef inline void strain_leg(const double[:, ::1] ctrl, int a, double t,
                            double* L, double* Ldot) noexcept nogil:
    """Box length and rate of a strain-controlled axis at time t.

    eps(t) = eps0 + deps * (1 - cos(pi tau))/2 (half cosine, METHOD.md 3.2) or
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


cdef int build_list(double[:, ::1] pos, double[:, ::1] vel, double[:, ::1] acc,
                    double[:, ::1] ref, double[::1] radius, double[::1] invm,
                    long long[::1] ids, double[:, ::1] scratch, long long[::1] iscratch,
                    int[::1] cell_start, int[::1] order,
                    int[::1] pair_i, int[::1] pair_j, signed char[:, ::1] pair_shift,
                    int[::1] pair_start, double[::1] box, double skin, double r_max,
                    long long[::1] count, double[::1] omega, double[::1] alpha,
                    double[::1] inv_inertia,
                    double[::1] pair_xi, signed char[::1] pair_slip, int friction,
                    int[::1] stash_start, long long[::1] stash_other, double[::1] stash_xi,
                    signed char[::1] stash_slip) noexcept nogil:
    """Sort particles by cell and rebuild the half Verlet list.

    Particles are wrapped into the box and reordered by cell (counting sort,
    stable) so that neighbours are close in memory; `ids` follows them.  A pair
    (i < j) is listed if |l| < r_i + r_j + skin.  The cell size is at least the
    list cutoff 2 r_max + skin; with fewer than three cells along an axis only
    the distinct neighbour cells are visited, so no pair is counted twice
    (the small-box rule of MDAnalysis' nsgrid).  Returns a status.

    With ``friction``, the tangential spring history belongs to the contact,
    not to the list slot: before the reorder, the pairs with a non-zero
    spring are stashed by (lo, hi) = (min id, max id), counting-sorted by lo
    (``stash_start`` is the CSR offset over lo); after the build each new
    pair looks its key up among the few entries of its lo (a new pair starts
    at zero).  ``count[I_STASHED]`` keeps the stash across a list overflow,
    so the retried build does not stash the half-written list.
    """
    cdef Py_ssize_t n = pos.shape[0]
    cdef double Lx = box[B_LX], Ly = box[B_LY]
    cdef double cut = 2.0 * r_max + skin
    cdef int ncx = <int>(Lx / cut), ncy = <int>(Ly / cut)
    cdef int ncell, c, cx, cy, ox, oy, nox, noy, c2, a, b, q, kk
    cdef int offx[3]
    cdef int offy[3]
    cdef Py_ssize_t i, j, ii, jj, npairs = 0, cap = pair_i.shape[0]
    cdef double dx, dy, rc, d2, x, y
    cdef signed char sx, sy
    cdef long long lo, hi, idi, idj
    if Lx < 2.0 * cut or Ly < 2.0 * cut:
        return STATUS_BOX_TOO_SMALL
    if friction and count[I_STASHED] == 0:
        _stash_history(ids, pair_i, pair_j, pair_xi, pair_slip, count[I_NPAIRS], n,
                       stash_start, order, stash_other, stash_xi, stash_slip)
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
        order[i] = cy * ncx + cx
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
    _permute2(pos, scratch, order)
    _permute2(vel, scratch, order)
    _permute2(acc, scratch, order)
    _permute1(radius, scratch, order)
    _permute1(invm, scratch, order)
    _permute1(omega, scratch, order)
    _permute1(alpha, scratch, order)
    _permute1(inv_inertia, scratch, order)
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
    for cy in range(ncy):
        for cx in range(ncx):
            c = cy * ncx + cx
            for i in range(cell_start[c], cell_start[c + 1]):
                pair_start[i] = <int>npairs
                for a in range(noy):
                    for b in range(nox):
                        c2 = ((cy + offy[a] + ncy) % ncy) * ncx + (cx + offx[b] + ncx) % ncx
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
            for q in range(stash_start[lo], stash_start[lo + 1]):
                if stash_other[q] == hi:
                    pair_xi[kk] = stash_xi[q]
                    pair_slip[kk] = stash_slip[q]
                    break
        count[I_STASHED] = 0
    box[B_LX_BUILD] = Lx
    box[B_LY_BUILD] = Ly
    return STATUS_OK


cdef void _stash_history(const long long[::1] ids, const int[::1] pair_i, const int[::1] pair_j,
                         const double[::1] pair_xi, const signed char[::1] pair_slip,
                         Py_ssize_t npairs, Py_ssize_t n, int[::1] stash_start, int[::1] cursor,
                         long long[::1] stash_other, double[::1] stash_xi,
                         signed char[::1] stash_slip) noexcept nogil:
    """Counting sort of the pairs with a non-zero spring by lo = min id:
    entries of lo are stash_start[lo]:stash_start[lo+1], holding hi = max id,
    the spring and the sliding flag.  ``cursor`` needs n ints."""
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


cdef inline double normal_force(double dx, double dy, double d2, double dvx, double dvy,
                                double rs, double k, double gamma_p, int clip,
                                double* nx, double* ny, double* delta) noexcept nogil:
    """Normal force of a pair in contact (eq. 5), positive when repulsive.

    (dx, dy) = l, the branch vector from j to i with d2 = |l|^2 < rs^2;
    (dvx, dvy) = v_i - v_j + D l, the relative velocity with its affine part.
    f_n = k delta + gamma_p d(delta)/dt with delta = rs - |l| and
    d(delta)/dt = -n . (dvx, dvy); clipped at zero if ``clip``.  Writes the
    unit normal n = l/|l| and the overlap.  The one place of the force law:
    the dynamics and the measurements both call it.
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


cdef int contact_forces(const double* pos, const double* vel, double* force,
                        const double* radius, const int* pair_j, const int* pair_start,
                        const signed char* pair_shift, Py_ssize_t n,
                        double Lx, double Ly, double Dx, double Dy,
                        double k, double gamma_p, int clip,
                        double max_overlap, double* sxx, double* syy,
                        Py_ssize_t* worst) noexcept nogil:
    """Normal spring-dashpot forces (eq. 5) into `force`; returns a status.

    Arrays are raw pointers to C-contiguous (n, 2) / (n,) / (npairs, 2)
    buffers, so that the compiler sees plain address arithmetic.  Walks the
    CSR half list so that particle i's position, velocity and force stay in
    registers.  Accumulates the contact stress sums sum f_x l_x and
    sum f_y l_y (the caller divides by the area).  An overlap beyond
    max_overlap of the pair's mean radius (r_i + r_j)/2 sets STATUS_OVERLAP
    (pair in `worst`).
    """
    cdef Py_ssize_t p, i, j, pend
    cdef double xi, yi, vxi, vyi, ri, rj, fxi, fyi
    cdef double dx, dy, d2, rs, nx, ny, delta, fn, fx, fy
    cdef double sum_xx = 0.0, sum_yy = 0.0
    cdef double overlap_limit = 0.5 * max_overlap  # times r_i + r_j
    cdef int status = STATUS_OK
    for i in range(2 * n):
        force[i] = 0.0
    for i in range(n):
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
            force[2 * j] -= fx
            force[2 * j + 1] -= fy
            sum_xx += fx * dx
            sum_yy += fy * dy
            if delta > overlap_limit * rs:
                status = STATUS_OVERLAP
                worst[0] = p
        force[2 * i] += fxi
        force[2 * i + 1] += fyi
    sxx[0] = sum_xx
    syy[0] = sum_yy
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


cdef int contact_forces_friction(const double* pos, const double* vel, const double* omega,
                                 double* force, double* torque, const double* radius,
                                 const int* pair_j, const int* pair_start,
                                 const signed char* pair_shift, double* pair_xi,
                                 signed char* pair_slip, Py_ssize_t n,
                                 double Lx, double Ly, double Dx, double Dy,
                                 double k, double gamma_p, int clip,
                                 double k_t, double gamma_t, double mu, double dt,
                                 int affine_t, double max_overlap, double* sxx, double* syy,
                                 Py_ssize_t* worst) noexcept nogil:
    """Normal (eq. 5) plus tangential (``tangential_force``) contact forces
    and torques; the frictional twin of ``contact_forces``, same walk.

    Contact point at distance a_i = r_i - delta/2 from the centre of i along
    -n (and a_j = r_j - delta/2 from j along +n, so a_i + a_j = |l|).  Its
    relative tangential velocity, the rate of the spring:
    v_t = t . (v_i - v_j + D l) - (a_i omega_i + a_j omega_j),
    peculiar velocities plus the affine flow across the periodic image, and
    both rotations.  Force on i: f_n n + f_t t (on j the opposite); torques
    tau_i = -a_i f_t and tau_j = -a_j f_t (the same lever arms as in v_t, so
    the work of the contact forces is exactly minus the rate of the spring
    energies).  A pair out of contact drops its spring (xi = 0).

    ``affine_t = 0`` leaves the affine term D l out of v_t: the contact
    kinematics of LAMMPS' ``fix deform ... remap x`` (whose velocities are
    peculiar and whose pair styles never add the affine flow), used only by
    the golden comparison with LAMMPS; the physics is ``affine_t = 1``.
    """
    cdef Py_ssize_t p, i, j, pend
    cdef double xi_, yi, vxi, vyi, wi, ri, rj, fxi, fyi, ti
    cdef double dx, dy, d2, d, inv, rs, nx, ny, delta, fn, ft, fx, fy, dvx, dvy, ai, aj, vt, s
    cdef double rvx, rvy
    cdef double sum_xx = 0.0, sum_yy = 0.0
    cdef double overlap_limit = 0.5 * max_overlap
    cdef double inv_k_t = 1.0 / k_t
    cdef int status = STATUS_OK, sliding
    for i in range(2 * n):
        force[i] = 0.0
    for i in range(n):
        torque[i] = 0.0
    for i in range(n):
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
            d = sqrt(d2)
            inv = 1.0 / d
            nx = dx * inv
            ny = dy * inv
            delta = rs - d
            rvx = vxi - vel[2 * j]
            rvy = vyi - vel[2 * j + 1]
            dvx = rvx + Dx * dx
            dvy = rvy + Dy * dy
            fn = k * delta - gamma_p * (dvx * nx + dvy * ny)
            if clip and fn < 0.0:
                fn = 0.0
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
            force[2 * j] -= fx
            force[2 * j + 1] -= fy
            torque[j] -= aj * ft
            sum_xx += fx * dx
            sum_yy += fy * dy
            if delta > overlap_limit * rs:
                status = STATUS_OVERLAP
                worst[0] = p
        force[2 * i] += fxi
        force[2 * i + 1] += fyi
        torque[i] += ti
    sxx[0] = sum_xx
    syy[0] = sum_yy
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


cdef inline int forces_and_accelerations(double[:, ::1] pos, double[:, ::1] vel, double[:, ::1] acc,
                                         double[::1] radius, double[::1] invm,
                                         int[::1] pair_j, int[::1] pair_start,
                                         signed char[:, ::1] pair_shift, double[::1] box,
                                         double[:, ::1] force, double k, double gamma_p,
                                         double gamma_b, int clip, double max_overlap,
                                         double half, int kick, Py_ssize_t* worst,
                                         int friction, double[::1] omega, double[::1] alpha,
                                         double[::1] inv_inertia, double[::1] torque, double[::1] pair_xi,
                                         signed char[::1] pair_slip, double k_t, double gamma_t,
                                         double mu, double gamma_r, int update,
                                         int affine_t) noexcept nogil:
    """Steps 5-6 of ``advance``: contact forces (eq. 5) at the current
    positions and box rate, the contact stress into box[B_SXX], box[B_SYY],
    a = (f - gamma_b v) / m (eq. 2, background damping on the peculiar
    velocity), and, if ``kick``, the half kick v += a dt/2.  Returns the
    status of ``contact_forces``.

    With ``friction`` the frictional routine runs instead (springs advanced
    by v_t dt if ``update``; a force evaluation that is not a time step,
    e.g. the first one of a run, leaves them) and the rotation gets
    alpha = (tau - gamma_r r^2 omega) / I with I = m r^2 / 2
    (``inv_inertia`` = 1/I, permuted with the particles; gamma_r r^2 / I =
    2 gamma_r / m), and the half kick of omega, in the same pass as the
    translation."""
    cdef Py_ssize_t i, n = pos.shape[0]
    cdef double sxx = 0.0, syy = 0.0, V, ax, ay, al
    cdef double Dx = box[B_LXDOT] / box[B_LX]
    cdef double Dy = box[B_LYDOT] / box[B_LY]
    cdef int status
    if friction:
        # a constant affine_t at each call site: the compiler specializes the loop on it
        if affine_t:
            status = contact_forces_friction(&pos[0, 0], &vel[0, 0], &omega[0], &force[0, 0], &torque[0],
                                             &radius[0], &pair_j[0], &pair_start[0], &pair_shift[0, 0],
                                             &pair_xi[0], &pair_slip[0], n, box[B_LX], box[B_LY], Dx, Dy,
                                             k, gamma_p, clip, k_t, gamma_t, mu,
                                             2.0 * half if update else 0.0, 1, max_overlap,
                                             &sxx, &syy, worst)
        else:
            status = contact_forces_friction(&pos[0, 0], &vel[0, 0], &omega[0], &force[0, 0], &torque[0],
                                             &radius[0], &pair_j[0], &pair_start[0], &pair_shift[0, 0],
                                             &pair_xi[0], &pair_slip[0], n, box[B_LX], box[B_LY], Dx, Dy,
                                             k, gamma_p, clip, k_t, gamma_t, mu,
                                             2.0 * half if update else 0.0, 0, max_overlap,
                                             &sxx, &syy, worst)
        V = box[B_LX] * box[B_LY]
        box[B_SXX] = sxx / V
        box[B_SYY] = syy / V
        # one pass for translation and rotation; gamma_r r^2 / I = 2 gamma_r / m
        for i in range(n):
            ax = (force[i, 0] - gamma_b * vel[i, 0]) * invm[i]
            ay = (force[i, 1] - gamma_b * vel[i, 1]) * invm[i]
            al = torque[i] * inv_inertia[i] - 2.0 * gamma_r * invm[i] * omega[i]
            acc[i, 0] = ax
            acc[i, 1] = ay
            alpha[i] = al
            if kick:
                vel[i, 0] += half * ax
                vel[i, 1] += half * ay
                omega[i] += half * al
        return status
    status = contact_forces(&pos[0, 0], &vel[0, 0], &force[0, 0], &radius[0],
                            &pair_j[0], &pair_start[0], &pair_shift[0, 0], n,
                            box[B_LX], box[B_LY], Dx, Dy,
                            k, gamma_p, clip, max_overlap, &sxx, &syy, worst)
    V = box[B_LX] * box[B_LY]
    box[B_SXX] = sxx / V
    box[B_SYY] = syy / V
    for i in range(n):
        ax = (force[i, 0] - gamma_b * vel[i, 0]) * invm[i]
        ay = (force[i, 1] - gamma_b * vel[i, 1]) * invm[i]
        acc[i, 0] = ax
        acc[i, 1] = ay
        if kick:
            vel[i, 0] += half * ax
            vel[i, 1] += half * ay
    return status


def advance(double[:, ::1] pos, double[:, ::1] vel, double[:, ::1] acc,
            double[:, ::1] ref, double[::1] radius, double[::1] invm,
            long long[::1] ids,
            int[::1] pair_i, int[::1] pair_j, signed char[:, ::1] pair_shift,
            int[::1] pair_start, double[::1] box, const double[:, ::1] ctrl, long long[::1] count,
            double[:, ::1] force, double[:, ::1] scratch, long long[::1] iscratch,
            int[::1] cell_start, int[::1] order,
            double dt, double k, double gamma_p, double gamma_b, int clip,
            double skin, double r_max, double max_overlap,
            long long nsteps, int force_rebuild,
            double[::1] omega, double[::1] alpha, double[::1] inv_inertia, double[::1] torque,
            double[::1] pair_xi, signed char[::1] pair_slip,
            int[::1] stash_start, long long[::1] stash_other,
            double[::1] stash_xi, signed char[::1] stash_slip,
            double k_t, double gamma_t, double mu, double gamma_r,
            int rebuild_every_step=0, int tangential_affine=1):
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

    Returns the status bits; on any status the state is at a step boundary,
    except for STATUS_LIST_OVERFLOW, where count[I_PENDING] marks the step
    as half done so that a call with a larger list resumes it exactly.

    Friction (mu > 0): steps 1 and 6
    kick omega as well, step 4 carries the spring history over, step 5 runs
    ``contact_forces_friction``.  With mu = 0 none of that runs: the
    frictionless step is the code of before friction, bit for bit.
    ``rebuild_every_step`` rebuilds the list at every step (a test of the
    history bookkeeping); ``tangential_affine = 0`` is the LAMMPS-kinematics
    hook of ``contact_forces_friction`` (tests only).
    """
    cdef Py_ssize_t n = pos.shape[0], i, worst = -1
    cdef long long s
    cdef int status = STATUS_OK, a, rebuild
    cdef double half = 0.5 * dt
    cdef double Lnew[2]
    cdef double Ldotnew[2]
    cdef double lam[2]
    cdef double L[2]
    cdef double t, x, y, dx, dy, md2, lam_min, allowed
    cdef int friction = mu > 0.0
    if friction and k_t <= 0.0:
        raise ValueError("advance with mu > 0 needs k_t > 0")
    with nogil:
        if force_rebuild and count[I_PENDING] == 0:
            status = build_list(pos, vel, acc, ref, radius, invm, ids, scratch, iscratch,
                                cell_start, order, pair_i, pair_j, pair_shift,
                                pair_start, box, skin, r_max, count, omega, alpha,
                                inv_inertia, pair_xi, pair_slip, friction, stash_start, stash_other,
                                stash_xi, stash_slip)
        if status == STATUS_OK and count[I_FORCES_READY] == 0 and count[I_PENDING] == 0:
            # velocity Verlet needs the forces of the initial positions
            status = forces_and_accelerations(pos, vel, acc, radius, invm, pair_j, pair_start,
                                              pair_shift, box, force, k, gamma_p, gamma_b, clip,
                                              max_overlap, half, 0, &worst, friction, omega, alpha,
                                              inv_inertia, torque, pair_xi, pair_slip, k_t, gamma_t, mu,
                                              gamma_r, 0, tangential_affine)
            count[I_FORCES_READY] = 1
            if status != STATUS_OK:
                count[I_FAIL_STEP] = count[I_STEP]
                if worst >= 0:
                    count[I_FAIL_INDEX] = worst
        s = 0
        while s < nsteps and status == STATUS_OK:
            t = (count[I_STEP] + 1) * dt
            if count[I_PENDING] == 0:
                # 1. half kick
                if friction:
                    for i in range(n):
                        vel[i, 0] += half * acc[i, 0]
                        vel[i, 1] += half * acc[i, 1]
                        omega[i] += half * alpha[i]
                else:
                    for i in range(n):
                        vel[i, 0] += half * acc[i, 0]
                        vel[i, 1] += half * acc[i, 1]
                # 2. box
                L[0] = box[B_LX]
                L[1] = box[B_LY]
                for a in range(2):
                    if ctrl[a, C_MODE] == MODE_STRAIN:
                        strain_leg(ctrl, a, t, &Lnew[a], &Ldotnew[a])
                    elif ctrl[a, C_MODE] == MODE_STRESS:
                        Ldotnew[a] = box_half_kick(box, ctrl, a, L[1 - a], half)
                        Lnew[a] = L[a] + dt * Ldotnew[a]
                    else:
                        Lnew[a] = L[a]
                        Ldotnew[a] = 0.0
                    lam[a] = Lnew[a] / L[a]
                    box[B_LX + a] = Lnew[a]
                    box[B_LXDOT + a] = Ldotnew[a]
                # 3. drift with affine remap; displacement since the last build
                md2 = 0.0
                for i in range(n):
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
                # 4. list validity: a pair beyond r_i+r_j+skin at build time is at
                # least lam_min (r_i+r_j+skin) - 2 d_max apart now.
                lam_min = box[B_LX] / box[B_LX_BUILD]
                if box[B_LY] / box[B_LY_BUILD] < lam_min:
                    lam_min = box[B_LY] / box[B_LY_BUILD]
                if lam_min > 1.0:
                    lam_min = 1.0
                allowed = lam_min * skin - (1.0 - lam_min) * 2.0 * r_max
                rebuild = 2.0 * sqrt(md2) >= allowed or rebuild_every_step
                if not isfinite(md2):
                    status = STATUS_NONFINITE
                    count[I_FAIL_STEP] = count[I_STEP] + 1
                    break
            else:
                rebuild = 1
            count[I_PENDING] = 0
            if rebuild:
                status = build_list(pos, vel, acc, ref, radius, invm, ids, scratch,
                                    iscratch, cell_start, order, pair_i, pair_j,
                                    pair_shift, pair_start, box, skin, r_max, count, omega,
                                    alpha, inv_inertia, pair_xi, pair_slip, friction, stash_start,
                                    stash_other, stash_xi, stash_slip)
                if status == STATUS_LIST_OVERFLOW:
                    count[I_PENDING] = 1
                    break
                if status != STATUS_OK:
                    count[I_FAIL_STEP] = count[I_STEP] + 1
                    break
            # 5-6. forces at t + dt, second half kick of v, then of Ldot
            status = forces_and_accelerations(pos, vel, acc, radius, invm, pair_j, pair_start,
                                              pair_shift, box, force, k, gamma_p, gamma_b, clip,
                                              max_overlap, half, 1, &worst, friction, omega, alpha,
                                              inv_inertia, torque, pair_xi, pair_slip, k_t, gamma_t, mu,
                                              gamma_r, 1, tangential_affine)
            for a in range(2):
                if ctrl[a, C_MODE] == MODE_STRESS:
                    box[B_LXDOT + a] = box_half_kick(box, ctrl, a, box[B_LX + 1 - a], half)
            count[I_STEP] += 1
            s += 1
            if status != STATUS_OK:
                count[I_FAIL_STEP] = count[I_STEP]
                if worst >= 0:
                    count[I_FAIL_INDEX] = worst
                break
            if not (isfinite(box[B_SXX]) and isfinite(box[B_SYY]) and isfinite(box[B_LX])
                    and isfinite(box[B_LY])):
                status = STATUS_NONFINITE
                count[I_FAIL_STEP] = count[I_STEP]
                break
    return status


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


def contact_sums(const double[:, ::1] pos, const double[:, ::1] vel,
                 const double[::1] radius,
                 const int[::1] pair_i, const int[::1] pair_j,
                 const signed char[:, ::1] pair_shift, Py_ssize_t npairs,
                 double Lx, double Ly, double Lxdot, double Lydot,
                 double k, double gamma_p, int clip,
                 double[::1] out, int[::1] contacts_per_particle,
                 int[::1] contact_i, int[::1] contact_j, double[:, ::1] contact_data,
                 const double[::1] omega, const double[::1] pair_xi,
                 const signed char[::1] pair_slip, double k_t, double gamma_t, double mu):
    """Tensor sums over the current contacts (eqs. 22-24), one pass.

    ``out`` (length S_NSIZE) receives the unnormalised sums named by the
    ``S_*`` slots above (the caller divides by the area): stress
    sum f_a l_b, fabric sum (V_i + V_j) n_a n_b, stiffness / k
    sum |l|^2 n_a n_b n_c n_d, the number of contacts, the elastic energy and
    the largest overlap; with friction also the sliding contacts, the
    mobilized friction, the tangential spring energy and the stiffness sum of
    the sticking contacts' tangential springs.  The contacts themselves go
    to contact_i/j and contact_data columns (l_x, l_y, delta, f_n, f_t,
    sliding) when those buffers are long enough (else only the sums are
    computed).  Returns the number of contacts.

    The force is the full contact force f_n n + f_t t, evaluated at the
    current velocities with the stored springs (``tangential_force`` without
    advancing them).  A contact is sliding if the last time step left it at
    the Coulomb limit (``pair_slip``) or if the springs exceed it at the
    current velocities; a sliding contact carries f_t = +-mu f_n.
    """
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
                                        contact_i, contact_j, contact_data, omega, pair_xi, pair_slip,
                                        k_t, gamma_t, mu)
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


def build_pairs(double[:, ::1] pos, double[:, ::1] vel, double[:, ::1] acc,
                double[:, ::1] ref, double[::1] radius, double[::1] invm,
                long long[::1] ids, int[::1] pair_i, int[::1] pair_j,
                signed char[:, ::1] pair_shift, int[::1] pair_start, double[::1] box,
                long long[::1] count, double[:, ::1] scratch, long long[::1] iscratch,
                int[::1] cell_start, int[::1] order, double skin, double r_max,
                double[::1] omega, double[::1] alpha, double[::1] inv_inertia, double[::1] pair_xi,
                signed char[::1] pair_slip, int friction, int[::1] stash_start,
                long long[::1] stash_other, double[::1] stash_xi, signed char[::1] stash_slip):
    """Rebuild the neighbour list (sorting particles by cell, carrying the
    spring history over if ``friction``); returns a status."""
    cdef int status
    with nogil:
        status = build_list(pos, vel, acc, ref, radius, invm, ids, scratch, iscratch,
                            cell_start, order, pair_i, pair_j, pair_shift, pair_start,
                            box, skin, r_max, count, omega, alpha, inv_inertia, pair_xi, pair_slip,
                            friction, stash_start, stash_other, stash_xi, stash_slip)
    return status
