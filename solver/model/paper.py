"""The paper's law (``paper``): the Magnanimo-Luding model, unchanged.

One job: the increment of the paper's rate form (docs/physics.md section 7,
eqs. 14-21) over one recorded increment, for the integrator of
``solver.model.integrate``, and the closed form of eq. 21.  This is the
reference variant: its arithmetic is today's, operation for operation, so
its predictions are bit-identical to those of the model before the variants
existed.

Conventions (docs/physics.md section 5): 2D, SI, compression positive,
eps_v = (eps_xx + eps_yy)/2, gamma = (eps_xx - eps_yy)/2,
sigma_v = (sigma_xx + sigma_yy)/2, sigma_dev = (sigma_xx - sigma_yy)/2.
Stresses and moduli are in N/m (force per unit length).
"""
from __future__ import annotations

import numpy as np

from ..config.model import ModelParameters
from ..errors import ModelError
from . import _laws

__all__ = ["EQUATIONS", "anisotropy_closed_form", "start", "initial_S", "increment", "phi", "nonpositive_message"]

#: the law in plain text (the report and the docs show it)
EQUATIONS = ("d sigma_v = 2B d eps_v + A d gamma;  d sigma_dev = A d eps_v + 2G S d gamma,  "
             "S = 1 - sign(d gamma) s/s_max,  s = sigma_dev/sigma_v;  "
             "dA/d|gamma| = beta_a (sign(d gamma) A_max - A)")


def anisotropy_closed_form(gamma, A_max: float, beta_a: float, A0: float = 0.0) -> np.ndarray:
    """Anisotropy along one monotonic shear leg from gamma = 0 (docs/physics.md, eq. (21)).

    A(gamma) = sign(gamma) A_max (1 - exp(-beta_a |gamma|)) + A0 exp(-beta_a |gamma|)

    This is the exact solution of dA/d|gamma| = beta_a (sign(d gamma) A_max - A)
    with f = 1 and d gamma of constant sign; gamma is measured from the start of
    the leg, so sign(gamma) = sign(d gamma).

    Parameters
    ----------
    gamma : array_like, float64 [-]
        Shear strain since the start of the leg.
    A_max : float [N/m]
        Saturated anisotropy (any units: the result has the units of A_max and A0,
        so A/(2B) curves work as well).
    beta_a : float [-]
        Growth rate per unit |gamma|, >= 0.
    A0 : float [N/m]
        Anisotropy at gamma = 0.

    Returns
    -------
    ndarray, same shape as gamma, float64 [N/m]
    """
    gamma = np.asarray(gamma, dtype=float)
    decay = np.exp(-beta_a * np.abs(gamma))
    return np.sign(gamma) * A_max * (1.0 - decay) + A0 * decay


#: (1 - exp(-x))/x, continuous at x = 0; the mean of exp(-x t) over t in [0, 1]
phi = _laws.phi


def start(params: ModelParameters, sigma_v: float, sigma_dev: float, A: float) -> tuple:
    """The state (sigma_v, sigma_dev, A) at the first point."""
    return (sigma_v, sigma_dev, A)


def initial_S(params: ModelParameters, state: tuple, d_gamma: float) -> float:
    """S at the first point with the sign of the whole first increment
    ``d_gamma`` (numpy's sign: only an exact zero is 0)."""
    sv, sd = state[0], state[1]
    return 1.0 - float(np.sign(d_gamma)) * sd / (params.s_max * sv)


def increment(params: ModelParameters, state: tuple, de: float, dg: float, substeps: int,
              k: int) -> tuple[tuple, float]:
    """``substeps`` sub-increments (de, dg) of the exponential midpoint
    scheme (``solver.model.integrate``) from state (sigma_v, sigma_dev, A);
    returns the new state and S at the end (``k``: the increment's index,
    for the error message).  Per sub-increment, with sgn = sign(d gamma) and
    phi(x) = (1 - exp(-x))/x (the arithmetic is ``solver.model._laws._paper``):

    * stage 1, coefficients at the start: S0 = 1 - sgn s/s_max,
      r0 = beta_a |dg| (S0 or 1), A-mean over the half step
      target + (A - target) phi(r0/2), and the midpoint state
      sigma_v,half = sigma_v + (2B de + dg A-mean)/2, sigma_dev,half from
      the linear equation with lam0 = 2G|dg|/(s_max sigma_v) over half a step;
    * stage 2, the full sub-increment with the coefficients frozen at the
      midpoint: sigma_dev by the exact solution of its linear equation,
      sigma_v += 2B de + dg A-mean, A = target + (A - target) exp(-r).
    """
    try:
        return _laws.paper_increment(params, state, de, dg, substeps, k)
    except _laws.IncrementFailure as exc:
        raise ModelError(nonpositive_message(*exc.args)) from None


def nonpositive_message(k: int, sigma_v: float) -> str:
    return (f"sigma_v reached {sigma_v:.6g} N/m in the increment to point {k + 1}: the model needs "
            "sigma_v > 0 (s = sigma_dev/sigma_v); the path extends (eps_v < 0) too far for B, "
            "or the anisotropy lowers the pressure too much; shorten the path or check B and A_max")
