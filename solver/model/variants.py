"""The three variants of the paper's law: ``elastic_coupling``,
``reversal_memory`` and ``dilatancy`` (one parameterised law).

One job: the increment of each variant's rate form over one recorded
increment, for the integrator of ``solver.model.integrate``.  The variants
share the paper's parameters and its anisotropy evolution and differ in the
volumetric row and in S; the equations, with s = sigma_dev/sigma_v:

``elastic_coupling``
    d sigma_v   = 2B d eps_v + A S_e d gamma,  S_e = clip(S, 0, 1)
    d sigma_dev = A d eps_v + 2G S d gamma,    S = 1 - sign(d gamma) s/s_max
    The deviatoric row says 2G S d gamma = 2G d gamma_e: S is the elastic
    fraction of the shear increment.  The paper applies the coupling A (a
    reversible tangent, measured on the contact network) to the whole
    increment, so at the critical state (S -> 0, the increment almost all
    plastic) it keeps raising the pressure at constant volume without bound;
    here it acts on the elastic part only and stops there.

``reversal_memory``
    as ``elastic_coupling`` with S = 1 - sign(d gamma) (s - s_r)/(s_max -
    sign(d gamma) s_r), s_r the ratio at the last reversal of d gamma
    (Masing: after a reversal the response restarts elastic, S = 1, and
    relaxes to the critical ratio sign(d gamma) s_max over twice the
    distance).  s_r = 0 until the first reversal, so on a monotonic leg from
    an isotropic state S is the paper's and the variant equals
    ``elastic_coupling``.

``dilatancy``
    as ``reversal_memory`` plus a plastic volumetric term that relaxes the
    state to a critical-state line:
    d sigma_v = 2B d eps_v + A S_e d gamma - (sigma_v - p_cs)(1 - S_e)|d gamma|/gamma_cs,
    p_cs = sigma_v,start + D gamma_cs + 2B (eps_v - eps_v,start).
    (1 - S_e)|d gamma| is the plastic shear increment; p_cs is the pressure
    of the critical state at the current volume (a line parallel to the
    elastic compression line, D gamma_cs above the start pressure, the
    prepared state's); D is the plastic pressure rate at the start state
    (the term equals D (1 - S_e)|d gamma| there).  The term is zero at the elastic start (S_e = 1) and
    on the critical-state line, and it drives the state there over a plastic
    shear of order gamma_cs: under continued constant-volume shear the
    pressure settles at p_cs (d sigma_v/d gamma -> 0), under drained shear
    (sigma_v held) the volume settles where p_cs equals the held pressure.
    A constant dilatancy rate D (1 - S_e)|d gamma| would do neither: at the
    critical state (1 - S_e) -> 1 and it keeps changing the pressure or the
    volume without end.

Also for every variant (not for ``paper``, which stays as it was): the sign
of an increment whose |d gamma| is at round-off (``ROUNDOFF_REL`` |d eps_v|
+ ``ROUNDOFF_ABS``) is 0, so that S = 1 and the anisotropy target is 0 along
isotropic legs (the paper's law flips S between about 0.1 and 1.8 there on
the noise of the recorded gamma, of order 1e-17).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..config.model import ModelParameters
from ..errors import ModelError
from .paper import nonpositive_message, phi

__all__ = ["VariantLaw", "ELASTIC_COUPLING", "REVERSAL_MEMORY", "DILATANCY", "ROUNDOFF_REL", "ROUNDOFF_ABS",
           "roundoff_sign"]

#: |d gamma| <= ROUNDOFF_REL |d eps_v| + ROUNDOFF_ABS is round-off: sign 0.
#: The recorded gamma of an isotropic leg is ~3e-17 (lengths of order 1
#: subtracted); any prescribed shear increment is many orders larger.
ROUNDOFF_REL = 1e-9
ROUNDOFF_ABS = 1e-15
#: smallest s_max - sign(d gamma) s_r, as a fraction of s_max: a guard for a
#: reversal recorded beyond the critical ratio (the model's own s never is)
_MIN_SPAN = 1e-3


def roundoff_sign(de: float, dg: float) -> float:
    """sign(d gamma), 0 where |d gamma| is at round-off of the strains."""
    if abs(dg) <= ROUNDOFF_REL * abs(de) + ROUNDOFF_ABS:
        return 0.0
    return math.copysign(1.0, dg)


@dataclass(frozen=True)
class VariantLaw:
    """One variant of the paper's law (module docstring).

    State: (sigma_v, sigma_dev, A, s_r, last_sign, eps_v, p_start): the
    stresses [N/m], the anisotropy [N/m], the stress ratio at the last
    reversal, the last non-zero sign of d gamma, eps_v since the start and
    sigma_v at the start [N/m]."""

    name: str
    equations: str
    memory: bool
    dilatancy: bool

    def start(self, params: ModelParameters, sigma_v: float, sigma_dev: float, A: float) -> tuple:
        """The state at the first point: no reversal yet (s_r = 0, last sign 0)."""
        return (sigma_v, sigma_dev, A, 0.0, 0.0, 0.0, sigma_v)

    def initial_S(self, params: ModelParameters, state: tuple, d_eps_v: float, d_gamma: float) -> float:
        """S at the first point with the sign of the first increment."""
        sgn = roundoff_sign(d_eps_v, d_gamma)
        return 1.0 if sgn == 0.0 else 1.0 - sgn * state[1] / (state[0] * params.s_max)

    def increment(self, params: ModelParameters, state: tuple, de: float, dg: float, substeps: int,
                  k: int) -> tuple[tuple, float]:
        """``substeps`` sub-increments (de, dg) of the exponential midpoint
        scheme of ``solver.model.integrate``; returns the new state and S at
        the end.  The volumetric row uses S_e at the start (stage 1) and at
        the midpoint (stage 2), like the anisotropy's rate factor."""
        B, G, s_max = params.B, params.G, params.s_max
        A_max, beta_a = params.A_max, params.beta_a
        # the critical-state relaxation rate per unit plastic shear (0: none)
        relax = 1.0 / params.gamma_cs if self.dilatancy else 0.0
        offset = params.D * params.gamma_cs if self.dilatancy else 0.0   # p_cs - sigma_v,start at the start volume
        rate_is_S = params.anisotropy_rate_factor == "S"
        sv, sd, A, s_r, last, eps_v, p_start = state
        sgn = roundoff_sign(de, dg)
        if sgn != 0.0:
            if self.memory and last != 0.0 and sgn != last:
                s_r = sd / sv          # a reversal: S restarts from 1 here
            last = sgn
        span = max(s_max - sgn * s_r, _MIN_SPAN * s_max)
        abs_dg = abs(dg)
        target = sgn * A_max
        lam_scale = 2.0 * G * abs_dg / span
        q_shear = 2.0 * G * dg * (s_max / span)

        # S = 1 - sign(d gamma) (s - s_r)/span, written out (the hot loop of every fit)
        inv_span = sgn / span
        for _ in range(substeps):
            S0 = 1.0 - inv_span * (sd / sv - s_r)
            Se0 = 0.0 if S0 < 0.0 else (1.0 if S0 > 1.0 else S0)
            r0 = beta_a * abs_dg * (S0 if rate_is_S else 1.0)
            mean_A_half = target + (A - target) * phi(0.5 * r0)
            plastic0 = relax * (sv - p_start - offset - 2.0 * B * eps_v) * (1.0 - Se0) * abs_dg
            sv_half = sv + 0.5 * (2.0 * B * de + dg * mean_A_half * Se0 - plastic0)
            lam0 = lam_scale / sv
            q0 = de * mean_A_half + q_shear
            sd_half = sd + 0.5 * (q0 - lam0 * sd) * phi(0.5 * lam0)
            if sv_half <= 0.0:
                raise ModelError(nonpositive_message(k, sv_half))

            S_half = 1.0 - inv_span * (sd_half / sv_half - s_r)
            Se = 0.0 if S_half < 0.0 else (1.0 if S_half > 1.0 else S_half)
            r = beta_a * abs_dg * (S_half if rate_is_S else 1.0)
            mean_A = target + (A - target) * phi(r)
            lam = lam_scale / sv_half
            q = de * mean_A + q_shear
            sd = sd + (q - lam * sd) * phi(lam)
            plastic = relax * (sv_half - p_start - offset - 2.0 * B * (eps_v + 0.5 * de)) * (1.0 - Se) * abs_dg
            sv = sv + 2.0 * B * de + dg * mean_A * Se - plastic
            eps_v = eps_v + de
            A = target + (A - target) * math.exp(-r)
            if sv <= 0.0:
                raise ModelError(nonpositive_message(k, sv))
        return (sv, sd, A, s_r, last, eps_v, p_start), 1.0 - inv_span * (sd / sv - s_r)


ELASTIC_COUPLING = VariantLaw(
    "elastic_coupling",
    "d sigma_v = 2B d eps_v + A S_e d gamma,  S_e = clip(S, 0, 1);  d sigma_dev = A d eps_v + 2G S d gamma,  "
    "S = 1 - sign(d gamma) s/s_max;  dA/d|gamma| = beta_a (sign(d gamma) A_max - A)",
    memory=False, dilatancy=False)
REVERSAL_MEMORY = VariantLaw(
    "reversal_memory",
    "as elastic_coupling, with S = 1 - sign(d gamma) (s - s_r)/(s_max - sign(d gamma) s_r), s_r the stress "
    "ratio at the last reversal of d gamma (0 before the first)",
    memory=True, dilatancy=False)
DILATANCY = VariantLaw(
    "dilatancy",
    "as reversal_memory, plus -(sigma_v - p_cs)(1 - S_e)|d gamma|/gamma_cs in d sigma_v, "
    "p_cs = sigma_v,start + D gamma_cs + 2B (eps_v - eps_v,start) (the critical-state line; the term is zero at "
    "S_e = 1 and on that line, so undrained pressure and drained volume settle there)",
    memory=True, dilatancy=True)
