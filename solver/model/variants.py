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

from dataclasses import dataclass

from ..config.model import ModelParameters
from ..errors import ModelError
from . import _laws
from .paper import nonpositive_message

__all__ = ["VariantLaw", "ELASTIC_COUPLING", "REVERSAL_MEMORY", "DILATANCY", "ROUNDOFF_REL", "ROUNDOFF_ABS",
           "roundoff_sign"]

#: |d gamma| <= ROUNDOFF_REL |d eps_v| + ROUNDOFF_ABS is round-off: sign 0.
#: The recorded gamma of an isotropic leg is ~3e-17 (lengths of order 1
#: subtracted); any prescribed shear increment is many orders larger.
#: (The floor of s_max - sign(d gamma) s_r, a guard for a reversal recorded
#: beyond the critical ratio, is ``_laws.MIN_SPAN`` = 1e-3 of s_max.)
ROUNDOFF_REL = _laws.ROUNDOFF_REL
ROUNDOFF_ABS = _laws.ROUNDOFF_ABS
#: sign(d gamma), 0 where |d gamma| <= ROUNDOFF_REL |d eps_v| + ROUNDOFF_ABS
roundoff_sign = _laws.roundoff_sign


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
        the midpoint (stage 2), like the anisotropy's rate factor; a change
        of sign of d gamma records s_r = s first (with ``memory``).  The
        arithmetic is ``solver.model._laws._variant``."""
        try:
            return _laws.variant_increment(params, self.memory, self.dilatancy, state, de, dg, substeps, k)
        except _laws.IncrementFailure as exc:
            raise ModelError(nonpositive_message(*exc.args)) from None

    def strain_path(self, params: ModelParameters, state: tuple, d_eps, d_gam, substeps: int, out: dict) -> None:
        """Every increment of a strain-controlled path into ``out`` (from index 1)."""
        _laws.strain_path(params, True, self.memory, self.dilatancy, state, d_eps, d_gam, substeps,
                          out["sigma_v"], out["sigma_dev"], out["A"], out["S"])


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
