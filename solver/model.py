"""The Magnanimo-Luding constitutive model, integrated along a diagonal strain path.

One job: given model parameters and a path (eps_v, gamma) sampled at points,
return the model's sigma_v, sigma_dev, anisotropy A and stress isotropy S at
those points (docs/physics.md section 7).  Pure numpy; no compiled code.

Conventions (docs/physics.md section 5): 2D, SI, compression positive,
eps_v = (eps_xx + eps_yy)/2, gamma = (eps_xx - eps_yy)/2,
sigma_v = (sigma_xx + sigma_yy)/2, sigma_dev = (sigma_xx - sigma_yy)/2.
Stresses and moduli are in N/m (force per unit length).
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from .errors import BiaxdemError

__all__ = [
    "ModelParameters",
    "ModelError",
    "integrate",
    "integrate_mixed",
    "anisotropy_closed_form",
]


class ModelError(BiaxdemError, ValueError):
    """The model cannot be integrated along the given path (e.g. sigma_v <= 0)."""


class ModelParameters(BaseModel):
    """Parameters of the incremental model (docs/physics.md section 7, eqs. (14)-(21)).

    The anisotropy evolution is dA/d|gamma| = f beta_a (sign(d gamma) A_max - A);
    ``anisotropy_rate_factor`` selects f: ``"one"`` (f = 1, the paper's choice
    everywhere) or ``"S"`` (f = S, the stress isotropy; the paper mentions
    arguments for it but does not use it).
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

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


def _phi(x: float) -> float:
    """(1 - exp(-x))/x, continuous at x = 0; the mean of exp(-x t) over t in [0, 1]."""
    if abs(x) < 1e-8:
        return 1.0 - 0.5 * x
    return -math.expm1(-x) / x


def _as_path(name: str, values) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} must have at least one point")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ValueError(f"{name} must be finite; {name}[{bad}] = {arr[bad]}")
    return arr


def integrate(params: ModelParameters, eps_v, gamma, sigma_v0: float, sigma_dev0: float,
              substeps: int = 1) -> dict[str, np.ndarray]:
    """Integrate the model along a diagonal strain path (docs/physics.md, eqs. (14), (18)-(21)).

    The rate form, with s = sigma_dev/sigma_v:

        d sigma_v   = 2B d eps_v + A d gamma                            (eq. 14)
        d sigma_dev = A d eps_v  + 2G S d gamma,  S = 1 - sign(d gamma) s/s_max
        dA/d|gamma| = f beta_a (sign(d gamma) A_max - A),  f = 1 or S     (eq. 20)

    Each increment between consecutive points is split into ``substeps`` equal
    sub-increments (d eps_v, d gamma), with sign(d gamma) that of the increment,
    so a reversal switches S and the anisotropy target at once and the rates
    use |d gamma| (stable on unloading and cycles).  Each sub-increment is
    advanced by an exponential midpoint scheme (second order in the
    sub-increment size), in the path parameter t in [0, 1]:

    * A relaxes exponentially to sign(d gamma) A_max with rate
      r = f beta_a |d gamma|: A(t) = a* + (A_start - a*) exp(-r t).  With f = 1
      this is the exact solution (the closed form of eq. 21 over the
      sub-increment); with f = S the factor is taken at the midpoint.
    * sigma_v uses the exact mean of that A(t) over the sub-increment, so with
      f = 1 it is exact as well.
    * sigma_dev obeys the linear equation d sigma_dev/dt = q - lam sigma_dev with
      q = A d eps_v + 2G d gamma and lam = 2G |d gamma| / (s_max sigma_v);
      q and lam are frozen at the midpoint and the equation is solved exactly,
      so sigma_dev relaxes towards sign(d gamma) s_max sigma_v without overshoot
      for any step size, and a path with A = 0 and d eps_v = 0 is exact.

    Parameters
    ----------
    params : ModelParameters
        B, G, s_max, A_max, beta_a, A0 and the anisotropy rate factor.
    eps_v : array_like, shape (m,), float64 [-]
        Volumetric strain at the points (compression positive).
    gamma : array_like, shape (m,), float64 [-]
        Shear strain at the points (same length as ``eps_v``).
    sigma_v0 : float [N/m]
        sigma_v at the first point; must be > 0 (s and S need it).
    sigma_dev0 : float [N/m]
        sigma_dev at the first point.
    substeps : int
        Sub-increments per increment, >= 1.  The error falls as substeps**-2.

    Returns
    -------
    dict of ndarray, each shape (m,), float64
        ``sigma_v`` [N/m], ``sigma_dev`` [N/m], ``A`` [N/m] and ``S`` [-].
        ``S[k]`` is the isotropy with the sign of the increment that arrives at
        point k (``S[0]``: of the first increment; S = 1 where d gamma = 0).

    Raises
    ------
    ValueError
        Inputs of different lengths, not one-dimensional, non-finite,
        ``sigma_v0 <= 0`` or ``substeps < 1`` (the message names the argument).
    ModelError
        sigma_v becomes non-positive along the path (the model is undefined there).
    """
    if not isinstance(params, ModelParameters):
        raise ValueError(f"params must be a ModelParameters, got {type(params).__name__}")
    eps_v = _as_path("eps_v", eps_v)
    gamma = _as_path("gamma", gamma)
    if gamma.shape != eps_v.shape:
        raise ValueError(f"gamma and eps_v must have the same length, got {gamma.size} and {eps_v.size}")
    if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    substeps = int(substeps)
    sigma_v0 = float(sigma_v0)
    sigma_dev0 = float(sigma_dev0)
    if not math.isfinite(sigma_v0) or sigma_v0 <= 0.0:
        raise ValueError(f"sigma_v0 must be finite and > 0 [N/m], got {sigma_v0}")
    if not math.isfinite(sigma_dev0):
        raise ValueError(f"sigma_dev0 must be finite [N/m], got {sigma_dev0}")

    m = eps_v.size
    out_sv = np.empty(m)
    out_sd = np.empty(m)
    out_A = np.empty(m)
    out_S = np.empty(m)
    sv, sd, A = sigma_v0, sigma_dev0, float(params.A0)
    out_sv[0], out_sd[0], out_A[0] = sv, sd, A
    first_sign = float(np.sign(gamma[1] - gamma[0])) if m > 1 else 0.0
    out_S[0] = 1.0 - first_sign * sd / (params.s_max * sv)

    d_eps = np.diff(eps_v) / substeps
    d_gam = np.diff(gamma) / substeps
    for k in range(m - 1):
        sv, sd, A, S = _increment(params, sv, sd, A, float(d_eps[k]), float(d_gam[k]), substeps, k)
        out_sv[k + 1], out_sd[k + 1], out_A[k + 1], out_S[k + 1] = sv, sd, A, S
    return {"sigma_v": out_sv, "sigma_dev": out_sd, "A": out_A, "S": out_S}


def _increment(params: ModelParameters, sv: float, sd: float, A: float, de: float, dg: float,
               substeps: int, k: int) -> tuple[float, float, float, float]:
    """``substeps`` sub-increments (de, dg) of the scheme of ``integrate``
    from (sigma_v, sigma_dev, A); returns them and S at the end (``k``: the
    increment's index, for the error message)."""
    B, G, s_max = params.B, params.G, params.s_max
    A_max, beta_a = params.A_max, params.beta_a
    rate_is_S = params.anisotropy_rate_factor == "S"
    sgn = math.copysign(1.0, dg) if dg != 0.0 else 0.0
    abs_dg = abs(dg)
    target = sgn * A_max
    for _ in range(substeps):
        # stage 1: first-order state at the midpoint, coefficients from the start
        S0 = 1.0 - sgn * sd / (s_max * sv)
        r0 = beta_a * abs_dg * (S0 if rate_is_S else 1.0)
        mean_A_half = target + (A - target) * _phi(0.5 * r0)
        sv_half = sv + 0.5 * (2.0 * B * de + dg * mean_A_half)
        lam0 = 2.0 * G * abs_dg / (s_max * sv)
        q0 = de * mean_A_half + 2.0 * G * dg
        sd_half = sd + 0.5 * (q0 - lam0 * sd) * _phi(0.5 * lam0)
        if sv_half <= 0.0:
            raise ModelError(_nonpositive_message(k, sv_half))

        # stage 2: full sub-increment with coefficients frozen at the midpoint
        S_half = 1.0 - sgn * sd_half / (s_max * sv_half)
        r = beta_a * abs_dg * (S_half if rate_is_S else 1.0)
        mean_A = target + (A - target) * _phi(r)
        lam = 2.0 * G * abs_dg / (s_max * sv_half)
        q = de * mean_A + 2.0 * G * dg
        sd = sd + (q - lam * sd) * _phi(lam)
        sv = sv + 2.0 * B * de + dg * mean_A
        A = target + (A - target) * math.exp(-r)
        if sv <= 0.0:
            raise ModelError(_nonpositive_message(k, sv))
    return sv, sd, A, 1.0 - sgn * sd / (s_max * sv)


def integrate_mixed(params: ModelParameters, eps_xx, eps_yy, sigma_xx, sigma_yy, sigma_v0: float,
                    sigma_dev0: float, substeps: int = 4) -> dict[str, np.ndarray]:
    """Integrate the model under mixed control: per increment, each axis is
    strain- or stress-controlled, as in the DEM's box (eqs. 7-8).

    Point k+1 of axis a is stress-controlled where ``eps_aa[k+1]`` is NaN:
    its strain increment is then the root of
    sigma_aa(end of increment) = ``sigma_aa[k+1]`` (the target [N/m]), with
    sigma_xx = sigma_v + sigma_dev and sigma_yy = sigma_v - sigma_dev, each
    trial increment integrated by the scheme of ``integrate``
    (``scipy.optimize.brentq`` on a bracket grown from the tangent-stiffness
    guess, to round-off).  Elsewhere the strains are prescribed.  One
    stress-controlled axis per increment at most.

    Parameters
    ----------
    params : ModelParameters
    eps_xx, eps_yy : array_like, shape (m,), float64 [-]
        Prescribed strains (compression positive); NaN where the axis is
        stress-controlled.  ``eps_xx[0]`` and ``eps_yy[0]`` must be given.
    sigma_xx, sigma_yy : array_like, shape (m,), float64 [N/m]
        Target stresses where the axis is stress-controlled (ignored
        elsewhere; NaN allowed there).
    sigma_v0, sigma_dev0 : float [N/m]
        Stresses at the first point.
    substeps : int
        Sub-increments per increment.

    Returns
    -------
    dict of ndarray, each shape (m,)
        ``eps_xx``, ``eps_yy``, ``eps_v``, ``gamma`` (with the solved free
        strains), ``sigma_xx``, ``sigma_yy``, ``sigma_v``, ``sigma_dev``, ``A``,
        ``S``.
    """
    from scipy.optimize import brentq

    exx = np.array(eps_xx, dtype=float)
    eyy = np.array(eps_yy, dtype=float)
    txx = np.asarray(sigma_xx, dtype=float)
    tyy = np.asarray(sigma_yy, dtype=float)
    m = exx.size
    if not (eyy.shape == txx.shape == tyy.shape == exx.shape) or exx.ndim != 1:
        raise ValueError("eps_xx, eps_yy, sigma_xx and sigma_yy must be one-dimensional of one length")
    if not (np.isfinite(exx[0]) and np.isfinite(eyy[0])):
        raise ValueError("eps_xx[0] and eps_yy[0] must be given (the start of the path)")
    free_x, free_y = np.isnan(exx), np.isnan(eyy)
    both = np.flatnonzero(free_x & free_y)
    if both.size:
        raise ValueError(f"point {int(both[0])}: both axes stress-controlled; give one strain")
    for name, free, target in (("sigma_xx", free_x, txx), ("sigma_yy", free_y, tyy)):
        if np.any(free & ~np.isfinite(target)):
            raise ValueError(f"{name} must be finite where its axis is stress-controlled")
    sigma_v0, sigma_dev0 = float(sigma_v0), float(sigma_dev0)
    if not (math.isfinite(sigma_v0) and sigma_v0 > 0.0 and math.isfinite(sigma_dev0)):
        raise ValueError(f"sigma_v0 must be finite and > 0 and sigma_dev0 finite [N/m], got {sigma_v0}, {sigma_dev0}")
    sv, sd, A = sigma_v0, sigma_dev0, float(params.A0)
    out = {name: np.empty(m) for name in ("sigma_v", "sigma_dev", "A", "S")}
    out["sigma_v"][0], out["sigma_dev"][0], out["A"][0] = sv, sd, A
    out["S"][0] = 1.0
    for k in range(m - 1):
        dyy = eyy[k + 1] - eyy[k]
        dxx = exx[k + 1] - exx[k]

        def step(d_xx: float, d_yy: float):
            de = 0.5 * (d_xx + d_yy) / substeps
            dg = 0.5 * (d_xx - d_yy) / substeps
            return _increment(params, sv, sd, A, de, dg, substeps, k)

        if free_x[k + 1] or free_y[k + 1]:
            axis_sign = 1.0 if free_x[k + 1] else -1.0   # sigma_xx = sv + sd, sigma_yy = sv - sd
            target = txx[k + 1] if free_x[k + 1] else tyy[k + 1]

            def residual(d_free: float) -> float:
                new = step(d_free, dyy) if free_x[k + 1] else step(dxx, d_free)
                return new[0] + axis_sign * new[1] - target

            scale = max(abs(dyy if free_x[k + 1] else dxx), 1e-12)
            f0 = residual(0.0)
            slope = (residual(scale) - f0) / scale
            guess = -f0 / slope if slope > 0.0 else 0.0
            lo, hi, width = guess - scale, guess + scale, scale
            for _ in range(60):
                f_lo, f_hi = residual(lo), residual(hi)
                if f_lo * f_hi <= 0.0:
                    break
                width *= 2.0
                lo, hi = guess - width, guess + width
            else:
                raise ModelError(f"increment {k + 1}: no strain holds the controlled stress at {target:.6g} N/m")
            root = brentq(residual, lo, hi, xtol=1e-300, rtol=1e-15, maxiter=200)
            if free_x[k + 1]:
                exx[k + 1], dxx = exx[k] + root, root
            else:
                eyy[k + 1], dyy = eyy[k] + root, root
        sv, sd, A, S = step(dxx, dyy)
        out["sigma_v"][k + 1], out["sigma_dev"][k + 1], out["A"][k + 1], out["S"][k + 1] = sv, sd, A, S
    first_sign = float(np.sign((exx[1] - eyy[1]) - (exx[0] - eyy[0]))) if m > 1 else 0.0
    out["S"][0] = 1.0 - first_sign * sigma_dev0 / (params.s_max * sigma_v0)
    out.update(eps_xx=exx, eps_yy=eyy, eps_v=0.5 * (exx + eyy), gamma=0.5 * (exx - eyy),
               sigma_xx=out["sigma_v"] + out["sigma_dev"], sigma_yy=out["sigma_v"] - out["sigma_dev"])
    return out


def _nonpositive_message(k: int, sigma_v: float) -> str:
    return (f"sigma_v reached {sigma_v:.6g} N/m in the increment to point {k + 1}: the model needs "
            "sigma_v > 0 (s = sigma_dev/sigma_v); the path extends (eps_v < 0) too far for B, "
            "or the anisotropy lowers the pressure too much; shorten the path or check B and A_max")
