# cython: language_level=3
"""The kernel contract, declared once: status bits, slot indices and the
typed arguments of ``solver._core``.

``cpdef enum`` makes every name a module-level int of ``solver._core`` as
well, which ``solver.state``, ``solver.kernels``, ``solver.errors`` and
``solver.measure`` read (never a copy by hand).  The argument classes are
built in Python with keyword-only arguments (``solver.kernels`` does it), so
a misnamed or missing field raises ``TypeError`` at once instead of shifting
every later argument; the hot loops then read their typed fields without
the GIL.  Each field is marked as scikit-learn's ``_k_means_lloyd.pyx``
marks its arguments: IN (read only), OUT (overwritten), INOUT (read and
updated).
"""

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


ctypedef struct contact_law_t:
    double k            # normal stiffness [N/m]
    double gamma_p      # normal dashpot [N s/m]
    double gamma_b      # background damping on the peculiar velocity [N s/m]
    int clip            # 1: the normal force is clipped at zero (no attraction)
    double max_overlap  # overlap limit, fraction of the pair's mean radius
    double k_t          # tangential stiffness [N/m] (> 0 when mu > 0)
    double gamma_t      # tangential dashpot [N s/m]
    double mu           # Coulomb coefficient; 0: the frictionless kernel
    double gamma_r      # rotational damping [N s/m]
    int friction        # mu > 0 (derived, never passed)
    int tangential_affine  # 0: LAMMPS' remap-x contact kinematics (golden test only)


ctypedef struct stepping_t:
    double dt           # time step [s]
    double skin         # Verlet skin [m]
    double r_max        # largest radius the cell size allows for [m]
    int rebuild_every_step  # 1: rebuild the list at every step (tests the history bookkeeping)


cdef class ContactLaw:
    """IN: the contact law and damping (keyword-only constructor)."""
    cdef contact_law_t c


cdef class Stepping:
    """IN: time step, list skin and cell sizing (keyword-only constructor)."""
    cdef stepping_t c


cdef class Particles:
    """INOUT: the per-particle arrays, permuted together at every list
    build (sorted by cell), of one length n."""
    cdef readonly Py_ssize_t n
    cdef double[:, ::1] pos         # INOUT (n, 2) positions [m], unwrapped between builds
    cdef double[:, ::1] vel         # INOUT (n, 2) peculiar velocities [m/s]
    cdef double[:, ::1] acc         # INOUT (n, 2) accelerations of the last forces [m/s^2]
    cdef double[:, ::1] ref         # INOUT (n, 2) positions at the last build, advected affinely
    cdef double[::1] radius         # INOUT (n,) [m] (permuted only)
    cdef double[::1] invm           # INOUT (n,) 1/m [1/kg] (permuted only)
    cdef double[::1] omega          # INOUT (n,) angular velocities [1/s]
    cdef double[::1] alpha          # INOUT (n,) angular accelerations [1/s^2]
    cdef long long[::1] ids         # INOUT (n,) original index of each row


cdef class Pairs:
    """INOUT: the half Verlet list (CSR over i) and its spring history."""
    cdef readonly Py_ssize_t capacity
    cdef int[::1] pair_i            # INOUT (capacity,)
    cdef int[::1] pair_j            # INOUT (capacity,)
    cdef signed char[:, ::1] pair_shift  # INOUT (capacity, 2) periodic image shifts
    cdef int[::1] pair_start        # INOUT (n + 1,) CSR offsets
    cdef double[::1] pair_xi        # INOUT (capacity,) tangential springs [m]
    cdef signed char[::1] pair_slip  # INOUT (capacity,) 1: at the Coulomb limit


cdef class Box:
    """The periodic box: its state vector (INOUT, ``B_*`` slots) and the
    per-axis control rows (IN, ``C_*`` slots)."""
    cdef double[::1] box            # INOUT (B_NSIZE,)
    cdef const double[:, ::1] ctrl  # IN (2, C_NSIZE)


cdef class Workspace:
    """OUT: scratch buffers owned by ``solver.kernels.Kernel``; nothing in
    them survives a call except the stash across a list overflow."""
    cdef double[:, ::1] force       # OUT (n, 2) contact forces [N]
    cdef double[::1] torque         # OUT (n,) contact torques [N m]
    cdef double[:, ::1] scratch     # OUT (n, 2) permutation buffer
    cdef long long[::1] iscratch    # OUT (max(n, cells),) cell cursors, id permutation
    cdef int[::1] cell_start        # OUT (cells + 1,) cell offsets
    cdef int[::1] order             # OUT (n,) cell, then destination of each particle
    cdef int[::1] stash_start       # INOUT (n + 1,) stash offsets by lo = min id
    cdef long long[::1] stash_other  # INOUT (capacity,) hi = max id of a stashed contact
    cdef double[::1] stash_xi       # INOUT (capacity,) its spring
    cdef signed char[::1] stash_slip  # INOUT (capacity,) its sliding flag
    cdef double[:, ::1] halo        # OUT (chunks, 3 n): forces a particle range sends past its end
    cdef double[:, ::1] packed      # OUT (n, 4): (x, y, v_x, v_y) rows the vector walk reads
    cdef double[::1] torque_i       # OUT (n,): torques the vector walk adds at i (scratch: their forces)
    cdef double[::1] pair_rs        # OUT (capacity,): r_i + r_j of each listed pair, written with the list


cdef class ContactRecord:
    """OUT: what ``contact_sums`` writes: the sums (``S_*`` slots), the
    contacts per particle and, when long enough, the contact list."""
    cdef double[::1] sums           # OUT (S_NSIZE,)
    cdef int[::1] contacts_per_particle  # OUT (n,)
    cdef int[::1] contact_i         # OUT (capacity,)
    cdef int[::1] contact_j         # OUT (capacity,)
    cdef double[:, ::1] contact_data  # OUT (capacity, 6): l_x, l_y, delta, f_n, f_t, sliding
