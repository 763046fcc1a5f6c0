"""The increments of the model laws in C: the paper's law and the
parameterised variant law (``elastic_coupling``, ``reversal_memory``,
``dilatancy``), and the loop over a strain-controlled path.

One job: the arithmetic of ``solver.model.paper.increment`` and
``solver.model.variants.VariantLaw.increment`` (the exponential midpoint
scheme of ``solver.model.integrate``), operation for operation as the
Python of before this module, so that every prediction, fit and ranking
keeps its bits.  The module is compiled without FMA contraction
(``-ffp-contract=off`` in setup.py): a fused multiply-add would round
differently from Python's float arithmetic.  ``exp`` and ``expm1`` are the C
library's, which Python's ``math.exp`` and ``math.expm1`` call.
``tests/solver/oracles.py`` keeps the Python scheme as the oracle of
``test_c_laws_give_the_bits_of_the_python_scheme`` (tests/solver/test_model_variants.py).

A fit integrates each candidate along the identification tests thousands
of times (the ranking of the variants: about 2.7 million increments in the
default experiment); in Python that was 30 s of a refit, here it is a
fraction of a second.
"""
# cython: language_level=3, cdivision=True
from libc.math cimport copysign, exp, expm1, fabs

#: |d gamma| <= ROUNDOFF_REL |d eps_v| + ROUNDOFF_ABS is round-off (sign 0); see
#: solver.model.variants, which re-exports them
ROUNDOFF_REL = 1e-9
ROUNDOFF_ABS = 1e-15
#: smallest s_max - sign(d gamma) s_r, as a fraction of s_max (solver.model.variants)
MIN_SPAN = 1e-3

cdef double _ROUNDOFF_REL = ROUNDOFF_REL
cdef double _ROUNDOFF_ABS = ROUNDOFF_ABS
cdef double _MIN_SPAN = MIN_SPAN


cdef inline double _phi(double x) noexcept nogil:
    """(1 - exp(-x))/x, continuous at x = 0 (solver.model.paper.phi)."""
    if fabs(x) < 1e-8:
        return 1.0 - 0.5 * x
    return -expm1(-x) / x


def phi(double x):
    """(1 - exp(-x))/x, continuous at x = 0; the mean of exp(-x t) over t in [0, 1]."""
    return _phi(x)


cdef inline double _roundoff_sign(double de, double dg) noexcept nogil:
    if fabs(dg) <= _ROUNDOFF_REL * fabs(de) + _ROUNDOFF_ABS:
        return 0.0
    return copysign(1.0, dg)


def roundoff_sign(double de, double dg):
    """sign(d gamma), 0 where |d gamma| is at round-off of the strains."""
    return _roundoff_sign(de, dg)


ctypedef struct params_t:
    double B, G, s_max, A_max, beta_a
    int rate_is_S
    # the variant law only
    int memory
    double relax       # 1/gamma_cs with dilatancy, else 0
    double offset      # D gamma_cs with dilatancy, else 0


cdef int _paper(const params_t* p, double* st, double de, double dg, int substeps, double* S_end,
                double* bad) noexcept nogil:
    """The paper's law, ``substeps`` sub-increments from st = (sigma_v,
    sigma_dev, A); 1 (and the value in ``bad``) where sigma_v <= 0."""
    cdef double B = p.B, G = p.G, s_max = p.s_max, A_max = p.A_max, beta_a = p.beta_a
    cdef double sv = st[0], sd = st[1], A = st[2]
    cdef double sgn = copysign(1.0, dg) if dg != 0.0 else 0.0
    cdef double abs_dg = fabs(dg)
    cdef double target = sgn * A_max
    cdef double S0, r0, mean_A_half, sv_half, lam0, q0, sd_half, S_half, r, mean_A, lam, q
    cdef int it
    for it in range(substeps):
        # stage 1: first-order state at the midpoint, coefficients from the start
        S0 = 1.0 - sgn * sd / (s_max * sv)
        r0 = beta_a * abs_dg * (S0 if p.rate_is_S else 1.0)
        mean_A_half = target + (A - target) * _phi(0.5 * r0)
        sv_half = sv + 0.5 * (2.0 * B * de + dg * mean_A_half)
        lam0 = 2.0 * G * abs_dg / (s_max * sv)
        q0 = de * mean_A_half + 2.0 * G * dg
        sd_half = sd + 0.5 * (q0 - lam0 * sd) * _phi(0.5 * lam0)
        if sv_half <= 0.0:
            bad[0] = sv_half
            return 1
        # stage 2: the full sub-increment with coefficients frozen at the midpoint
        S_half = 1.0 - sgn * sd_half / (s_max * sv_half)
        r = beta_a * abs_dg * (S_half if p.rate_is_S else 1.0)
        mean_A = target + (A - target) * _phi(r)
        lam = 2.0 * G * abs_dg / (s_max * sv_half)
        q = de * mean_A + 2.0 * G * dg
        sd = sd + (q - lam * sd) * _phi(lam)
        sv = sv + 2.0 * B * de + dg * mean_A
        A = target + (A - target) * exp(-r)
        if sv <= 0.0:
            bad[0] = sv
            return 1
    st[0] = sv
    st[1] = sd
    st[2] = A
    S_end[0] = 1.0 - sgn * sd / (s_max * sv)
    return 0


cdef int _variant(const params_t* p, double* st, double de, double dg, int substeps, double* S_end,
                  double* bad) noexcept nogil:
    """The variant law, ``substeps`` sub-increments from st = (sigma_v,
    sigma_dev, A, s_r, last sign, eps_v, sigma_v at the start); 1 (and the
    value in ``bad``) where sigma_v <= 0."""
    cdef double B = p.B, G = p.G, s_max = p.s_max, A_max = p.A_max, beta_a = p.beta_a
    cdef double relax = p.relax, offset = p.offset
    cdef double sv = st[0], sd = st[1], A = st[2], s_r = st[3], last = st[4], eps_v = st[5], p_start = st[6]
    cdef double sgn = _roundoff_sign(de, dg)
    cdef double span, floor_, abs_dg, target, lam_scale, q_shear, inv_span
    cdef double S0, Se0, r0, mean_A_half, plastic0, sv_half, lam0, q0, sd_half
    cdef double S_half, Se, r, mean_A, lam, q, plastic
    cdef int it
    if sgn != 0.0:
        if p.memory and last != 0.0 and sgn != last:
            s_r = sd / sv          # a reversal: S restarts from 1 here
        last = sgn
    span = s_max - sgn * s_r       # max(span, floor) as Python's max: the first unless the second is larger
    floor_ = _MIN_SPAN * s_max
    if floor_ > span:
        span = floor_
    abs_dg = fabs(dg)
    target = sgn * A_max
    lam_scale = 2.0 * G * abs_dg / span
    q_shear = 2.0 * G * dg * (s_max / span)
    inv_span = sgn / span
    for it in range(substeps):
        S0 = 1.0 - inv_span * (sd / sv - s_r)
        Se0 = 0.0 if S0 < 0.0 else (1.0 if S0 > 1.0 else S0)
        r0 = beta_a * abs_dg * (S0 if p.rate_is_S else 1.0)
        mean_A_half = target + (A - target) * _phi(0.5 * r0)
        plastic0 = relax * (sv - p_start - offset - 2.0 * B * eps_v) * (1.0 - Se0) * abs_dg
        sv_half = sv + 0.5 * (2.0 * B * de + dg * mean_A_half * Se0 - plastic0)
        lam0 = lam_scale / sv
        q0 = de * mean_A_half + q_shear
        sd_half = sd + 0.5 * (q0 - lam0 * sd) * _phi(0.5 * lam0)
        if sv_half <= 0.0:
            bad[0] = sv_half
            return 1
        S_half = 1.0 - inv_span * (sd_half / sv_half - s_r)
        Se = 0.0 if S_half < 0.0 else (1.0 if S_half > 1.0 else S_half)
        r = beta_a * abs_dg * (S_half if p.rate_is_S else 1.0)
        mean_A = target + (A - target) * _phi(r)
        lam = lam_scale / sv_half
        q = de * mean_A + q_shear
        sd = sd + (q - lam * sd) * _phi(lam)
        plastic = relax * (sv_half - p_start - offset - 2.0 * B * (eps_v + 0.5 * de)) * (1.0 - Se) * abs_dg
        sv = sv + 2.0 * B * de + dg * mean_A * Se - plastic
        eps_v = eps_v + de
        A = target + (A - target) * exp(-r)
        if sv <= 0.0:
            bad[0] = sv
            return 1
    st[0] = sv
    st[1] = sd
    st[2] = A
    st[3] = s_r
    st[4] = last
    st[5] = eps_v
    S_end[0] = 1.0 - inv_span * (sd / sv - s_r)
    return 0


cdef params_t _params_of(object params, bint memory, bint dilatancy) except *:
    cdef params_t p
    p.B = params.B
    p.G = params.G
    p.s_max = params.s_max
    p.A_max = params.A_max
    p.beta_a = params.beta_a
    p.rate_is_S = params.anisotropy_rate_factor == "S"
    p.memory = memory
    # the critical-state relaxation rate per unit plastic shear, and p_cs - sigma_v,start at
    # the start volume (0: none)
    p.relax = 1.0 / params.gamma_cs if dilatancy else 0.0
    p.offset = params.D * params.gamma_cs if dilatancy else 0.0
    return p


cdef inline void _need_state(tuple state, Py_ssize_t size) except *:
    if len(state) != size:
        raise ValueError(f"the law's state has {size} entries, got {len(state)}")


class IncrementFailure(Exception):
    """sigma_v <= 0 in an increment: ``args`` = (increment index k, the value)."""


def paper_increment(params, tuple state, double de, double dg, int substeps, int k):
    """One increment of the paper's law: (new state, S at the end).  Raises
    IncrementFailure(k, sigma_v) where sigma_v <= 0."""
    cdef params_t p = _params_of(params, False, False)
    cdef double st[3]
    cdef double S = 0.0, bad = 0.0
    _need_state(state, 3)
    st[0], st[1], st[2] = state[0], state[1], state[2]
    if _paper(&p, st, de, dg, substeps, &S, &bad):
        raise IncrementFailure(k, bad)
    return (st[0], st[1], st[2]), S


def variant_increment(params, bint memory, bint dilatancy, tuple state, double de, double dg, int substeps,
                      int k):
    """One increment of the variant law: (new state, S at the end).  Raises
    IncrementFailure(k, sigma_v) where sigma_v <= 0."""
    cdef params_t p = _params_of(params, memory, dilatancy)
    cdef double st[7]
    cdef double S = 0.0, bad = 0.0
    cdef int a
    _need_state(state, 7)
    for a in range(7):
        st[a] = state[a]
    if _variant(&p, st, de, dg, substeps, &S, &bad):
        raise IncrementFailure(k, bad)
    return (st[0], st[1], st[2], st[3], st[4], st[5], st[6]), S


def strain_path(params, bint variant, bint memory, bint dilatancy, tuple state, const double[::1] d_eps,
                const double[::1] d_gam, int substeps, double[::1] sigma_v, double[::1] sigma_dev,
                double[::1] A, double[::1] S):
    """Every increment k -> k+1 of a strain-controlled path (sub-increments
    d_eps[k], d_gam[k], ``substeps`` of each) from ``state``, into
    sigma_v[k + 1], sigma_dev[k + 1], A[k + 1], S[k + 1] (index 0 is the
    caller's).  Raises IncrementFailure(k, sigma_v) where sigma_v <= 0."""
    cdef params_t p = _params_of(params, memory, dilatancy)
    cdef double st[7]
    cdef double s_end = 0.0, bad = 0.0
    cdef Py_ssize_t k, m = d_eps.shape[0]
    cdef int a, failed = 0
    if d_gam.shape[0] != m or sigma_v.shape[0] < m + 1 or sigma_dev.shape[0] < m + 1 or A.shape[0] < m + 1 \
            or S.shape[0] < m + 1:
        raise ValueError("strain_path: d_eps, d_gam must be of one length m, the outputs of length m + 1")
    _need_state(state, 7 if variant else 3)
    for a in range(len(state)):
        st[a] = state[a]
    with nogil:
        for k in range(m):
            if variant:
                failed = _variant(&p, st, d_eps[k], d_gam[k], substeps, &s_end, &bad)
            else:
                failed = _paper(&p, st, d_eps[k], d_gam[k], substeps, &s_end, &bad)
            if failed:
                break
            sigma_v[k + 1] = st[0]
            sigma_dev[k + 1] = st[1]
            A[k + 1] = st[2]
            S[k + 1] = s_end
    if failed:
        raise IncrementFailure(k, bad)
