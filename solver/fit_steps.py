"""The three identification steps on mean curves (docs/physics.md section 8) and
their least-squares tools, with typed results.

* ``fit_B``: B from the isotropic slope 2B;
* ``fit_shear``: G and s_max from pure shear;
* ``fit_anisotropy``: A_max/(2B), beta_a and A0/(2B) from eq. 21;
* ``estimate``: all three on one set of mean curves, as a ``PointEstimate``.

``solver.fit`` validates the ensembles, averages (or bootstraps) them and
calls ``estimate``; how each step is made exact for the model's own curves is
stated on the function that does it.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.optimize import OptimizeWarning, curve_fit

from .config import FitOptions
from .errors import FitError
from .model import anisotropy_closed_form

__all__ = ["FitError", "Estimate", "ShearFit", "AnisotropyFit", "PointEstimate", "fit_B", "fit_shear", "fit_anisotropy",
           "estimate"]

# in the "model" shear method G depends on s_max only through S in the initial
# window and s_max on G only through sigma_dev'/(2G) on the plateau, so the
# fixed-point iteration contracts fast; the cap only guards against bad data
_MAX_SHEAR_ITERATIONS = 200
_SHEAR_RTOL = 1e-13


@dataclass(frozen=True)
class Estimate:
    """One parameter from one fit: value, standard error, fit quality.

    ``quality_measure`` is "r2" (coefficient of determination, 1 is perfect)
    or "plateau_rel_rms" (RMS of s/mean(s) - 1 over the plateau window).
    """

    value: float
    stderr: float
    quality: float
    quality_measure: str = "r2"


@dataclass(frozen=True)
class ShearFit:
    """G and s_max from pure shear, and what the initial window shows.

    ``window`` is the initial window used [-] (gamma - gamma[0]);
    ``G_windows`` the pairs (window, 2G) for that window and for 2x and 4x
    it (the curvature's effect in plain sight; 2G of a window that reaches
    the plateau or the end of the loading is left out); ``window_converged``
    whether halving the window changed 2G by less than
    ``FitOptions.G_window_rtol`` ('initial_slope' only; else None);
    ``A0_slope`` the initial slope of sigma_v against gamma over the same
    window [N/m]: A at the start, the paper's way to read A0
    (d sigma_v = A d gamma at eps_v = 0).
    """

    G: Estimate
    s_max: Estimate
    window: float
    G_windows: tuple
    window_converged: object
    A0_slope: Estimate


@dataclass(frozen=True)
class AnisotropyFit:
    """Eq. 21 fitted to A/(2B): a = A/(2B) ratios [-] with standard errors,
    the fit's r2 and the indices of its window on the loading part."""

    a_max: float
    a_max_err: float
    beta_a: float
    beta_a_err: float
    a0: float
    a0_err: float
    r2: float
    window: np.ndarray


@dataclass(frozen=True)
class PointEstimate:
    """The identification of one set of mean curves: every parameter
    (``PARAMETER_NAMES``) as an ``Estimate`` with covariance errors, and the
    eq. 21 ratios and the B that converted them."""

    estimates: dict
    a_max: float
    a0: float
    B_anisotropy: float
    window: np.ndarray
    shear: ShearFit


@dataclass(frozen=True)
class _Line:
    slope: float
    intercept: float
    slope_stderr: float
    r2: float


def _r2(y: np.ndarray, residual: np.ndarray) -> float:
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    ss_res = float(np.sum(residual ** 2))
    if ss_tot == 0.0:
        return 1.0 if ss_res == 0.0 else 0.0
    return 1.0 - ss_res / ss_tot


def _fit_line(x: np.ndarray, y: np.ndarray) -> _Line:
    """Ordinary least squares y = intercept + slope x with the slope's standard error."""
    x_mean = x.mean()
    dx = x - x_mean
    sxx = float(dx @ dx)
    if not sxx > 0.0:
        raise FitError("a fit window has no spread in its abscissa; widen the window")
    slope = float(dx @ (y - y.mean())) / sxx
    intercept = float(y.mean() - slope * x_mean)
    residual = y - (intercept + slope * x)
    dof = x.size - 2
    slope_stderr = math.sqrt(float(residual @ residual) / dof / sxx) if dof > 0 else math.nan
    return _Line(slope, intercept, slope_stderr, _r2(y, residual))


def _loading_leg(name: str, strain: np.ndarray) -> int:
    """Number of points of the monotonic loading part (up to the largest strain)."""
    n = int(np.argmax(strain)) + 1
    if n < 2:
        raise FitError(f"{name} never exceeds its first value {strain[0]}: no loading part to fit "
                       "(compression is positive: isotropic compression has eps_v > 0, pure shear gamma > 0)")
    if np.any(np.diff(strain[:n]) <= 0.0):
        k = int(np.flatnonzero(np.diff(strain[:n]) <= 0.0)[0])
        raise FitError(f"{name} must increase strictly up to its maximum; {name}[{k + 1}] = {strain[k + 1]} "
                       f"after {name}[{k}] = {strain[k]}: drop repeated points or pass the loading leg only")
    return n


def _window(name: str, option: str, mask: np.ndarray, options: FitOptions) -> np.ndarray:
    idx = np.flatnonzero(mask)
    if idx.size < options.min_window_points:
        raise FitError(f"{name}: only {idx.size} points in the window set by FitOptions.{option}, need at "
                       f"least {options.min_window_points} (min_window_points): widen {option} or record "
                       "more points")
    return idx


def _cumulative_integral(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """int_{x0}^{x} y dx' at every point, fourth order on smooth data with any spacing.

    Simpson's rule (scipy >= 1.12); on older scipy the antiderivative of the
    interpolating cubic spline, of the same order.
    """
    if x.size < 4:
        return np.concatenate(([0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(x))))
    try:
        from scipy.integrate import cumulative_simpson
    except ImportError:
        from scipy.interpolate import CubicSpline
        return CubicSpline(x, y).antiderivative()(x)
    return cumulative_simpson(y, x=x, initial=0.0)


def fit_B(eps_v: np.ndarray, sigma_v: np.ndarray, options: FitOptions):
    """B from sigma_v = c + 2B eps_v (eq. 14 with d gamma = 0), linear least squares."""
    n = _loading_leg("IsotropicData.eps_v", eps_v)
    eps, sv = eps_v[:n], sigma_v[:n]
    lo, hi = options.iso_window
    span = eps[-1] - eps[0]
    # a relative margin keeps the end points of the default window (0, 1) inside it
    tol = 1e-12 * span
    idx = _window("isotropic compression", "iso_window",
                  (eps >= eps[0] + lo * span - tol) & (eps <= eps[0] + hi * span + tol), options)
    line = _fit_line(eps[idx], sv[idx])
    if not line.slope > 0.0:
        raise FitError(f"isotropic compression: sigma_v does not increase with eps_v (slope 2B = "
                       f"{line.slope:.6g} N/m); check the sign convention (compression positive) or iso_window")
    return Estimate(0.5 * line.slope, 0.5 * line.slope_stderr, line.r2)


def fit_shear(gamma: np.ndarray, sigma_v: np.ndarray, sigma_dev: np.ndarray, options: FitOptions):
    """G and s_max from one monotonic pure shear curve (eq. 14 with d eps_v = 0, eq. 18).

    With d eps_v = 0 and d gamma > 0 the model gives
    d sigma_dev/d gamma = 2G S = 2G (1 - s/s_max), s = sigma_dev/sigma_v, so

        sigma_dev(gamma) = c + 2G int_0^gamma S d gamma'
                         = c + 2G gamma - (2G/s_max) int_0^gamma s d gamma'.

    ``"model"`` method: in the initial window (where S = 1 at the isotropic
    start) regress sigma_dev on int S to get the initial slope 2G without the
    bias of the curvature that S < 1 causes inside any finite window; on the
    plateau regress sigma_dev - 2G gamma on int s to get q = 2G/s_max, i.e.
    s_max = s/(1 - sigma_dev'/(2G)): the plateau ratio, corrected for the
    growth of sigma_dev that a still-growing sigma_v (A != 0) drives.  The two
    depend weakly on each other and are iterated to a fixed point starting from
    the plateau mean of s.  Both regressions use the measured sigma_v and s, so
    for curves of the model itself they are exact up to the Simpson quadrature
    (fourth order in the point spacing).

    ``"initial_slope"`` method (default, the paper's definition of G,
    docs/physics.md section 8): 2G is the slope of a straight line through
    sigma_dev against gamma over the largest initial window whose halving
    changes that slope by less than ``G_window_rtol`` (``_initial_window``),
    s_max the plain plateau mean of s.  The slopes of 2x and 4x that window
    are reported beside it (``ShearFit.G_windows``): the curvature S < 1
    lowers a straight line's slope as the window grows.

    ``"paper"`` method: a straight line over the fixed initial window (slope
    2G) and the plain plateau mean of s (s_max).

    Returns a ``ShearFit``.
    """
    n = _loading_leg("PureShearData.gamma", gamma)
    g = gamma[:n] - gamma[0]
    sv, sd = sigma_v[:n], sigma_dev[:n]
    if np.any(sv <= 0.0):
        raise FitError("pure shear: the mean sigma_v is not positive everywhere on the loading part; "
                       "s = sigma_dev/sigma_v is undefined (check the units and the sign convention)")
    s = sd / sv
    initial = _window("pure shear initial slope", "shear_initial_window",
                      g <= options.shear_initial_window * (1.0 + 1e-12), options)
    plateau = _window("pure shear plateau", "plateau_window",
                      g >= (1.0 - options.plateau_window) * g[-1] * (1.0 - 1e-12), options)
    if initial[-1] >= plateau[0]:
        raise FitError("pure shear: the initial window reaches into the plateau window; lower "
                       "shear_initial_window or plateau_window, or raise the shear strain")

    s_plateau = float(s[plateau].mean())
    if not s_plateau > 0.0:
        raise FitError(f"pure shear: the plateau stress ratio s = {s_plateau:.6g} is not positive; gamma > 0 "
                       "(compression of x) must give sigma_dev > 0")
    trend = _fit_line(g[plateau], s[plateau])
    change = trend.slope * (g[plateau[-1]] - g[plateau[0]]) / s_plateau
    # only growth means "not saturated": frictionless packings pass a peak of s
    # and soften slightly towards the critical state, which is saturation
    if change > options.plateau_tolerance:
        raise FitError(f"pure shear has not saturated: s = sigma_dev/sigma_v changes by {100 * change:.3g}% "
                       f"across the plateau window (plateau_tolerance {100 * options.plateau_tolerance:.3g}%); "
                       "raise the shear strain (longer test), or narrow plateau_window")
    plateau_quality = float(np.sqrt(np.mean((s[plateau] / s_plateau - 1.0) ** 2)))

    def initial_line(window: float) -> Optional[_Line]:
        idx = np.flatnonzero(g <= window * (1.0 + 1e-12))
        if idx.size < options.min_window_points or idx[-1] >= plateau[0]:
            return None
        return _fit_line(g[idx], sd[idx])

    def finish(G: Estimate, s_max: Estimate, window: float, converged) -> ShearFit:
        pairs = tuple((w, line.slope) for w in (window, 2.0 * window, 4.0 * window)
                      if (line := initial_line(w)) is not None)
        idx = np.flatnonzero(g <= window * (1.0 + 1e-12))
        a0 = _fit_line(g[idx], sv[idx])
        return ShearFit(G=G, s_max=s_max, window=window, G_windows=pairs, window_converged=converged,
                        A0_slope=Estimate(a0.slope, a0.slope_stderr, a0.r2))

    if options.shear_method in ("paper", "initial_slope"):
        n_plateau = plateau.size
        s_err = float(np.std(s[plateau], ddof=1)) / math.sqrt(n_plateau)
        s_est = Estimate(s_plateau, s_err, plateau_quality, "plateau_rel_rms")
        window, converged = options.shear_initial_window, None
        if options.shear_method == "initial_slope":
            window, converged = _initial_window(initial_line, options)
        line = initial_line(window)
        if not line.slope > 0.0:
            raise FitError(f"pure shear: non-positive initial slope 2G = {line.slope:.6g} N/m; "
                           "widen shear_initial_window or check the sign convention")
        return finish(Estimate(0.5 * line.slope, 0.5 * line.slope_stderr, line.r2), s_est, window, converged)

    int_s = _cumulative_integral(s, g)

    def plateau_s_max(G: float):
        line = _fit_line(int_s[plateau], sd[plateau] - 2.0 * G * g[plateau])
        q = -line.slope
        if not q > 0.0:
            raise FitError(f"pure shear: on the plateau sigma_dev grows faster than 2G (= {2 * G:.6g} N/m) "
                           "per unit gamma, so no s_max fits; the curve has not saturated: raise the shear "
                           "strain, or use shear_method='paper'")
        return 2.0 * G / q, line.slope_stderr / q

    s_max = s_plateau
    G = math.nan
    for _ in range(_MAX_SHEAR_ITERATIONS):
        int_S = g - int_s / s_max
        line_G = _fit_line(int_S[initial], sd[initial])
        if not line_G.slope > 0.0:
            raise FitError(f"pure shear: non-positive initial slope 2G = {line_G.slope:.6g} N/m; "
                           "widen shear_initial_window or check the sign convention")
        G_new = 0.5 * line_G.slope
        s_max_new, s_rel_err = plateau_s_max(G_new)
        converged = (abs(s_max_new - s_max) <= _SHEAR_RTOL * s_max
                     and abs(G_new - G) <= _SHEAR_RTOL * G_new)
        s_max, G = s_max_new, G_new
        if converged:
            break
    else:
        raise FitError("pure shear: G and s_max did not converge; the curve does not follow the model's "
                       "shear law; try shear_method='paper'")
    G_err = 0.5 * line_G.slope_stderr
    # s_max = 2G/q with q nearly proportional to G: their errors cancel to first
    # order, so propagate G's error through the plateau fit, not as a ratio
    h = 1e-6 * G
    ds_dG = (plateau_s_max(G + h)[0] - plateau_s_max(G - h)[0]) / (2.0 * h)
    s_err = math.hypot(s_max * s_rel_err, ds_dG * G_err)
    return finish(Estimate(G, G_err, line_G.r2), Estimate(s_max, s_err, plateau_quality, "plateau_rel_rms"),
                  options.shear_initial_window, None)


def _initial_window(initial_line, options: FitOptions) -> tuple[float, bool]:
    """The largest window w = shear_initial_window / 2^k for which halving it
    changes the slope 2G by less than G_window_rtol (relative to the halved
    window's slope).  Windows are halved while they keep min_window_points;
    if none passes, the one whose halving changed 2G the least (reported as
    not converged)."""
    slopes = []
    window = options.shear_initial_window
    while (line := initial_line(window)) is not None:
        slopes.append((window, line.slope))
        window *= 0.5
    if not slopes:
        raise FitError(f"pure shear initial slope: fewer than {options.min_window_points} points "
                       f"(min_window_points) with gamma - gamma[0] <= {options.shear_initial_window} "
                       "(shear_initial_window): widen shear_initial_window or record more points")
    best, best_change = 0, math.inf
    for k in range(len(slopes) - 1):
        change = abs(slopes[k][1] - slopes[k + 1][1]) / abs(slopes[k + 1][1])
        if change < options.G_window_rtol:
            return slopes[k][0], True
        if change < best_change:
            best, best_change = k, change
    return slopes[best][0], False


def fit_anisotropy(gamma: np.ndarray, a_curve: np.ndarray, options: FitOptions):
    """a_max = A_max/(2B), beta_a and a0 = A0/(2B) from eq. 21 fitted to A/(2B).

    a(gamma) = a_max (1 - exp(-beta_a gamma)) + a0 exp(-beta_a gamma), gamma
    from the first point, by ``scipy.optimize.curve_fit`` (trust region,
    beta_a >= 0).  Exact for model curves with rate factor 1, whose A follows
    eq. 21 exactly.
    """
    n = _loading_leg("PureShearData.gamma", gamma)
    g = gamma[:n] - gamma[0]
    a = a_curve[:n]
    lo, hi = options.anisotropy_window
    tol = 1e-12 * g[-1]
    idx = _window("anisotropy", "anisotropy_window", (g >= lo * g[-1] - tol) & (g <= hi * g[-1] + tol), options)
    g_w, a_w = g[idx], a[idx]
    a0_prepared = float(a[0])

    tail = a_w[-max(1, idx.size // 5):]
    a_max_guess = float(tail.mean())
    a0_guess = a0_prepared
    rise = a_max_guess - a0_guess
    if abs(rise) <= 1e-12 * max(1.0, abs(a_max_guess)):
        raise FitError("anisotropy: A/(2B) does not change along the pure shear, so beta_a cannot be "
                       "identified; check that A_over_2B comes from the stiffness tensor (eq. 24)")
    crossed = np.flatnonzero((a_w - a0_guess) / rise >= 1.0 - math.exp(-1.0))
    g_cross = g_w[crossed[0]] if crossed.size and g_w[crossed[0]] > 0.0 else g_w[-1] / 3.0
    beta_guess = 1.0 / g_cross

    if options.a0_mode == "prepared":
        def law(x, a_max, beta):
            return anisotropy_closed_form(x, a_max, beta, a0_prepared)
        p0, lower, upper = [a_max_guess, beta_guess], [-np.inf, 0.0], [np.inf, np.inf]
    else:
        def law(x, a_max, beta, a0):
            return anisotropy_closed_form(x, a_max, beta, a0)
        p0, lower, upper = [a_max_guess, beta_guess, a0_guess], [-np.inf, 0.0, -np.inf], [np.inf, np.inf, np.inf]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", OptimizeWarning)
            popt, pcov = curve_fit(law, g_w, a_w, p0=p0, bounds=(lower, upper), method="trf",
                                   x_scale="jac", ftol=1e-14, xtol=1e-14, gtol=1e-14, max_nfev=2000)
    except (RuntimeError, OptimizeWarning, ValueError) as exc:
        raise FitError(f"anisotropy: the eq. 21 fit of A/(2B) did not converge ({exc}); raise the shear "
                       "strain so A/(2B) saturates, or change anisotropy_window / a0_mode") from None
    if not np.all(np.isfinite(popt)):
        raise FitError("anisotropy: the eq. 21 fit gave non-finite parameters; raise the shear strain")
    residual = a_w - law(g_w, *popt)
    saturation = popt[1] * (g_w[-1] - g_w[0])
    if saturation < options.anisotropy_min_saturation:
        raise FitError(f"anisotropy has not saturated: beta_a * gamma range = {saturation:.3g} < "
                       f"anisotropy_min_saturation = {options.anisotropy_min_saturation:.3g}, so A_max and "
                       "beta_a are not separable; raise the shear strain (or lower anisotropy_min_saturation)")
    if not np.all(np.isfinite(pcov)):
        pcov = np.full((len(popt), len(popt)), np.nan)
    a0 = float(popt[2]) if options.a0_mode == "free" else a0_prepared
    if options.a0_mode == "free":
        a0_err = math.sqrt(max(float(pcov[2, 2]), 0.0))
    else:
        # the prepared a0 is one point of the mean curve: the residual RMS of
        # eq. 21 stands in for its noise, and since the fit holds a0 fixed its
        # error moves a_max and beta_a along dp/da0 = -(J^T J)^-1 J^T df/da0
        a0_err = float(np.sqrt(np.mean(residual ** 2)))
        decay = np.exp(-popt[1] * g_w)
        jac = np.column_stack((1.0 - decay, g_w * decay * (popt[0] - a0)))
        dp_da0 = -np.linalg.lstsq(jac, decay, rcond=None)[0]
        pcov = pcov + np.outer(dp_da0, dp_da0) * a0_err ** 2
    stderr = np.sqrt(np.clip(np.diag(pcov), 0.0, None))
    return AnisotropyFit(a_max=float(popt[0]), a_max_err=float(stderr[0]), beta_a=float(popt[1]),
                         beta_a_err=float(stderr[1]), a0=a0, a0_err=a0_err, r2=_r2(a_w, residual), window=idx)


def estimate(iso_eps_v, iso_sigma_v, shear_gamma, shear_sv, shear_sd, shear_a, shear_Bc,
             options: FitOptions) -> PointEstimate:
    """Point estimates from mean curves; standard errors from the fit covariances."""
    B = fit_B(iso_eps_v, iso_sigma_v, options)
    shear = fit_shear(shear_gamma, shear_sv, shear_sd, options)
    G, s_max = shear.G, shear.s_max
    aniso = fit_anisotropy(shear_gamma, shear_a, options)
    if options.B_source == "tensor":
        if shear_Bc is None:
            raise FitError("FitOptions.B_source = 'tensor' needs PureShearData.B_c (the tensor bulk modulus)")
        B_a, B_a_err = float(shear_Bc[aniso.window].mean()), 0.0
        if not B_a > 0.0:
            raise FitError(f"the mean tensor bulk modulus B_c = {B_a:.6g} N/m is not positive")
    else:
        B_a, B_a_err = B.value, B.stderr
    estimates = {
        "B": B,
        "G": G,
        "s_max": s_max,
        "A_max": Estimate(2.0 * B_a * aniso.a_max, 2.0 * math.hypot(B_a * aniso.a_max_err, aniso.a_max * B_a_err),
                          aniso.r2),
        "beta_a": Estimate(aniso.beta_a, aniso.beta_a_err, aniso.r2),
        "A0": Estimate(2.0 * B_a * aniso.a0, 2.0 * math.hypot(B_a * aniso.a0_err, aniso.a0 * B_a_err), aniso.r2),
    }
    return PointEstimate(estimates=estimates, a_max=aniso.a_max, a0=aniso.a0, B_anisotropy=B_a,
                         window=aniso.window, shear=shear)
