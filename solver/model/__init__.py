"""The constitutive model and its variants, integrated along any recorded path.

One job: given a variant's parameters and a path (strain-driven, or mixed
control with one axis holding a stress), return the model's sigma_v,
sigma_dev, anisotropy A and stress isotropy S at the recorded points
(docs/physics.md section 7).  Pure numpy; no compiled code.

* ``paper``: the paper's law, unchanged (the reference);
* ``variants``: ``elastic_coupling``, ``reversal_memory``, ``dilatancy``;
* ``integrate``: the one integrator (``integrate``, ``integrate_mixed``).

The parameter models live in ``solver.config.model`` and are re-exported
here, as are ``ModelError`` (``solver.errors``) and the variants' equations
(``EQUATIONS``, plain text).
"""
from __future__ import annotations

from ..config.model import (MODEL_VARIANTS, VARIANT_PARAMETERS, DilatancyParameters, ElasticCouplingParameters,
                            ModelParameters, ReversalMemoryParameters)
from ..errors import ModelError
from .integrate import LAWS, integrate, integrate_mixed, law_of
from .paper import anisotropy_closed_form
from .variants import ROUNDOFF_ABS, ROUNDOFF_REL, roundoff_sign

__all__ = [
    "ModelParameters",
    "ElasticCouplingParameters",
    "ReversalMemoryParameters",
    "DilatancyParameters",
    "MODEL_VARIANTS",
    "VARIANT_PARAMETERS",
    "EQUATIONS",
    "ModelError",
    "LAWS",
    "law_of",
    "integrate",
    "integrate_mixed",
    "anisotropy_closed_form",
    "roundoff_sign",
    "ROUNDOFF_REL",
    "ROUNDOFF_ABS",
]

#: variant name -> its law in plain text
EQUATIONS = {name: LAWS[name].equations for name in MODEL_VARIANTS}
