"""The parameters of the constitutive model and of its variants.

``ModelParameters`` holds the parameters every variant shares (B, G, s_max,
A_max, beta_a, A0: the paper's model, docs/physics.md section 7); each variant has
its own parameter model, a subclass that names the variant and adds the
variant's own parameters.  The laws themselves are in ``solver.model``.

===================  ============================================  ==============
variant              what it changes                               own parameters
===================  ============================================  ==============
paper                nothing: the paper's model, unchanged         none
elastic_coupling     the coupling A acts on the elastic part of    none
                     the shear increment only (A S_e d gamma)
reversal_memory      as elastic_coupling, S measured from the      none
                     stress ratio at the last reversal (Masing)
dilatancy            as reversal_memory, plus a plastic            D [N/m],
                     volumetric term that relaxes the pressure     gamma_cs [-]
                     to a critical-state line and vanishes on it
===================  ============================================  ==============
"""
from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["ModelParameters", "ElasticCouplingParameters", "ReversalMemoryParameters", "DilatancyParameters",
           "MODEL_VARIANTS", "VARIANT_PARAMETERS", "VariantName", "OWN_PARAMETERS", "CALIBRATABLE"]

#: The model variants, the reference first.
MODEL_VARIANTS = ("paper", "elastic_coupling", "reversal_memory", "dilatancy")
VariantName = Literal["paper", "elastic_coupling", "reversal_memory", "dilatancy"]


class ModelParameters(BaseModel):
    """Parameters of the incremental model (docs/physics.md section 7, eqs. (14)-(21)):
    the paper's variant, and the parameters every variant shares.

    The anisotropy evolution is dA/d|gamma| = f beta_a (sign(d gamma) A_max - A);
    ``anisotropy_rate_factor`` selects f: ``"one"`` (f = 1, the paper's choice
    everywhere) or ``"S"`` (f = S, the stress isotropy; the paper mentions
    arguments for it but does not use it).
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    #: the variant these parameters belong to (``solver.model.law_of``)
    variant: ClassVar[str] = "paper"
    #: the variant's own parameters (fitted by least squares, ``solver.fit_variants``)
    own: ClassVar[tuple[str, ...]] = ()

    B: float = Field(..., gt=0, description="bulk modulus B [N/m] (eq. 15): d sigma_v = 2B d eps_v + ...")
    G: float = Field(..., gt=0, description="shear modulus G [N/m] (eq. 16): d sigma_dev = ... + 2G S d gamma")
    s_max: float = Field(..., gt=0, description="largest deviatoric stress ratio sigma_dev/sigma_v (critical state) [-]")
    A_max: float = Field(..., description="saturated anisotropy A_max [N/m] (eq. 21); reached with the sign of d gamma")
    beta_a: float = Field(..., ge=0, description="growth rate beta_a of the anisotropy per unit |gamma| [-] (eq. 21)")
    A0: float = Field(0.0, description="anisotropy A at the start of the path [N/m] (prepared state; paper: about 0)")
    anisotropy_rate_factor: Literal["one", "S"] = Field(
        "one",
        description="factor f on the rate beta_a: 'one' (f = 1, paper) or 'S' (f = stress isotropy S)",
    )


class ElasticCouplingParameters(ModelParameters):
    """``elastic_coupling``: d sigma_v = 2B d eps_v + A S_e d gamma, S_e = clip(S, 0, 1).
    No parameter of its own."""

    variant: ClassVar[str] = "elastic_coupling"


class ReversalMemoryParameters(ModelParameters):
    """``reversal_memory``: as ``elastic_coupling``, with S measured from the
    stress ratio at the last reversal of d gamma.  No parameter of its own."""

    variant: ClassVar[str] = "reversal_memory"


class DilatancyParameters(ModelParameters):
    """``dilatancy``: as ``reversal_memory`` plus a plastic volumetric term
    that drives the state to a critical-state line:

        d sigma_v gains [D - (sigma_v - sigma_v,start - 2B (eps_v - eps_v,start))/gamma_cs] (1 - S_e) |d gamma|
                      = -(sigma_v - p_cs) (1 - S_e) |d gamma| / gamma_cs,
        p_cs = sigma_v,start + D gamma_cs + 2B (eps_v - eps_v,start),

    (1 - S_e)|d gamma| the plastic shear increment.  D is the plastic
    pressure rate at the start state; gamma_cs the plastic shear over which
    the state reaches the critical-state line p_cs.  The term is zero at the
    elastic start (S_e = 1) and on that line: constant-volume shear settles at
    p_cs, drained shear at the volume where p_cs equals the held pressure.
    gamma_cs -> infinity would be a constant rate D (1 - S_e)|d gamma|,
    which never settles."""

    variant: ClassVar[str] = "dilatancy"
    own: ClassVar[tuple[str, ...]] = ("D", "gamma_cs")

    D: float = Field(0.0, ge=-1e9, le=1e9,
                     description="plastic pressure rate at the start state [N/m]: d sigma_v gains D (1 - S_e) "
                                 "|d gamma| there; negative: the pressure falls under constant-volume shear")
    gamma_cs: float = Field(1.0, gt=0, le=100.0,
                            description="plastic shear strain over which the state relaxes to the critical-state "
                                        "line [-]; the critical-state pressure at the start volume is "
                                        "sigma_v,start + D gamma_cs")


#: variant name -> its parameter model
VARIANT_PARAMETERS = {cls.variant: cls for cls in (ModelParameters, ElasticCouplingParameters,
                                                    ReversalMemoryParameters, DilatancyParameters)}

#: parameters a variant owns beyond the shared ones, per variant
OWN_PARAMETERS = {name: cls.own for name, cls in VARIANT_PARAMETERS.items()}

#: parameters ``FitOptions.calibrate_parameters`` may name (beside each
#: variant's own, which are always calibrated)
CALIBRATABLE = ("B", "G", "s_max", "A_max", "beta_a", "D", "gamma_cs")
