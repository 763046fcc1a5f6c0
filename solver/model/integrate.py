"""The one integrator of every model variant, under strain or mixed control.

One job: advance a variant's law (``solver.model.paper``,
``solver.model.variants``) increment by increment along a recorded path, each
increment either prescribed in strain or, under mixed control, with one axis
solved so that its stress holds a target (the DEM box's control, eqs. 7-8).
``integrate`` takes the path as (eps_v, gamma), ``integrate_mixed`` as
(eps_xx, eps_yy) with NaN where an axis is stress-controlled; both run the
same loop (``_run``), so a variant integrates the same way on every path.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..config.model import ModelParameters
from ..errors import ModelError
from . import _laws, paper
from .variants import DILATANCY, ELASTIC_COUPLING, REVERSAL_MEMORY

__all__ = ["LAWS", "law_of", "integrate", "integrate_mixed"]


class _PaperLaw:
    """The paper's law behind the interface of ``variants.VariantLaw``."""

    name = "paper"
    equations = paper.EQUATIONS

    @staticmethod
    def start(params, sigma_v, sigma_dev, A):
        return paper.start(params, sigma_v, sigma_dev, A)

    @staticmethod
    def initial_S(params, state, d_eps_v, d_gamma):
        return paper.initial_S(params, state, d_gamma)

    @staticmethod
    def increment(params, state, de, dg, substeps, k):
        return paper.increment(params, state, de, dg, substeps, k)

    @staticmethod
    def strain_path(params, state, d_eps, d_gam, substeps, out):
        _laws.strain_path(params, False, False, False, state, d_eps, d_gam, substeps,
                          out["sigma_v"], out["sigma_dev"], out["A"], out["S"])


#: variant name -> its law (``start``, ``initial_S``, ``increment``, ``equations``)
LAWS = {law.name: law for law in (_PaperLaw(), ELASTIC_COUPLING, REVERSAL_MEMORY, DILATANCY)}


def law_of(params: ModelParameters):
    """The law of the variant that ``params`` (a ``ModelParameters`` or one
    of its variant subclasses) belongs to."""
    if not isinstance(params, ModelParameters):
        raise ValueError(f"params must be a ModelParameters (or a variant's parameters), got "
                         f"{type(params).__name__}")
    return LAWS[type(params).variant]


def _run(params: ModelParameters, sigma_v0: float, sigma_dev0: float, m: int, substeps: int,
         next_increment: Callable) -> tuple[dict[str, np.ndarray], object]:
    """The loop: from the first point, per increment k -> k+1 ask
    ``next_increment(k, trial)`` for the sub-increment (d eps_v, d gamma)
    (``trial(de, dg)`` integrates a candidate from the current state, for a
    stress-controlled axis to solve against), then advance the state by it."""
    law = law_of(params)
    state = law.start(params, sigma_v0, sigma_dev0, float(params.A0))
    out = _first_point(params, sigma_v0, sigma_dev0, m)
    for k in range(m - 1):
        def trial(de: float, dg: float, start=state, k=k):
            return law.increment(params, start, de, dg, substeps, k)

        de, dg = next_increment(k, trial)
        state, S = trial(de, dg)
        out["sigma_v"][k + 1], out["sigma_dev"][k + 1], out["A"][k + 1] = state[0], state[1], state[2]
        out["S"][k + 1] = S
    return out, law


def _first_point(params: ModelParameters, sigma_v0: float, sigma_dev0: float, m: int) -> dict[str, np.ndarray]:
    out = {name: np.empty(m) for name in ("sigma_v", "sigma_dev", "A", "S")}
    out["sigma_v"][0], out["sigma_dev"][0], out["A"][0] = sigma_v0, sigma_dev0, float(params.A0)
    out["S"][0] = 1.0
    return out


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
    """Integrate a model variant along a diagonal strain path (docs/physics.md, eqs. (14), (18)-(21)).

    The paper's rate form (``params`` a ``ModelParameters``), with
    s = sigma_dev/sigma_v:

        d sigma_v   = 2B d eps_v + A d gamma                            (eq. 14)
        d sigma_dev = A d eps_v  + 2G S d gamma,  S = 1 - sign(d gamma) s/s_max
        dA/d|gamma| = f beta_a (sign(d gamma) A_max - A),  f = 1 or S     (eq. 20)

    and the variants' (``params`` one of the variant parameter models) as
    stated in ``solver.model.variants``.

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
      f = 1 it is exact as well (the variants' factor S_e is taken at the
      midpoint).
    * sigma_dev obeys the linear equation d sigma_dev/dt = q - lam sigma_dev with
      q = A d eps_v + 2G d gamma and lam = 2G |d gamma| / (s_max sigma_v);
      q and lam are frozen at the midpoint and the equation is solved exactly,
      so sigma_dev relaxes towards sign(d gamma) s_max sigma_v without overshoot
      for any step size, and a path with A = 0 and d eps_v = 0 is exact.

    Parameters
    ----------
    params : ModelParameters or a variant's parameters
        B, G, s_max, A_max, beta_a, A0, the anisotropy rate factor, and the
        variant's own parameters; its class selects the variant.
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
    law_of(params)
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
    d_eps = np.diff(eps_v) / substeps
    d_gam = np.diff(gamma) / substeps
    # the loop of _run for prescribed increments, in C (solver.model._laws): the same bits
    law = law_of(params)
    out = _first_point(params, sigma_v0, sigma_dev0, m)
    try:
        law.strain_path(params, law.start(params, sigma_v0, sigma_dev0, float(params.A0)), d_eps, d_gam,
                        substeps, out)
    except _laws.IncrementFailure as exc:
        raise ModelError(paper.nonpositive_message(*exc.args)) from None
    first = (float(eps_v[1] - eps_v[0]), float(gamma[1] - gamma[0])) if m > 1 else (0.0, 0.0)
    out["S"][0] = law.initial_S(params, (sigma_v0, sigma_dev0), *first)
    return out


def integrate_mixed(params: ModelParameters, eps_xx, eps_yy, sigma_xx, sigma_yy, sigma_v0: float,
                    sigma_dev0: float, substeps: int = 4) -> dict[str, np.ndarray]:
    """Integrate a model variant under mixed control: per increment, each
    axis is strain- or stress-controlled, as in the DEM's box (eqs. 7-8).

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
    params : ModelParameters or a variant's parameters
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

    law_of(params)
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

    def split(d_xx: float, d_yy: float) -> tuple[float, float]:
        return 0.5 * (d_xx + d_yy) / substeps, 0.5 * (d_xx - d_yy) / substeps

    def next_increment(k: int, trial) -> tuple[float, float]:
        dyy = eyy[k + 1] - eyy[k]
        dxx = exx[k + 1] - exx[k]
        if free_x[k + 1] or free_y[k + 1]:
            axis_sign = 1.0 if free_x[k + 1] else -1.0   # sigma_xx = sv + sd, sigma_yy = sv - sd
            target = txx[k + 1] if free_x[k + 1] else tyy[k + 1]

            def residual(d_free: float) -> float:
                new, _ = trial(*(split(d_free, dyy) if free_x[k + 1] else split(dxx, d_free)))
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
        return split(dxx, dyy)

    out, law = _run(params, sigma_v0, sigma_dev0, m, substeps, next_increment)
    if m > 1:
        first = (0.5 * ((exx[1] + eyy[1]) - (exx[0] + eyy[0])), 0.5 * ((exx[1] - eyy[1]) - (exx[0] - eyy[0])))
    else:
        first = (0.0, 0.0)
    out["S"][0] = law.initial_S(params, (sigma_v0, sigma_dev0), *first)
    out.update(eps_xx=exx, eps_yy=eyy, eps_v=0.5 * (exx + eyy), gamma=0.5 * (exx - eyy),
               sigma_xx=out["sigma_v"] + out["sigma_dev"], sigma_yy=out["sigma_v"] - out["sigma_dev"])
    return out

