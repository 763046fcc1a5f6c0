"""Parameter identification with uncertainties (METHOD.md section 7).

One job: turn ensemble curves of an isotropic compression and a pure shear test
into the parameters of the constitutive model (``solver.model``), each with a
standard error and a fit quality, and compare the model with the simulation.

Identification (the paper's recipe; how each step is made exact for the
model's own curves is stated on the function that does it):

* B: slope 2B of sigma_v against eps_v in isotropic compression (linear).
* G: initial slope 2G S of sigma_dev against gamma in pure shear, S = 1 at the
  isotropic start.  By default (``shear_method="model"``) the slope is taken
  against int S d gamma instead of gamma, which removes the bias of the
  curvature inside any finite window (a straight line over gamma <= 0.005
  underestimates 2G by ~20% at 2G/(s_max sigma_v) = 100).
* s_max: saturated sigma_dev/sigma_v in pure shear; by default corrected for
  the growth of sigma_dev that a still-rising sigma_v (A != 0) drives, without
  which the plateau ratio is s_max/(1 + A_max s_max/(2G)).
* A_max, beta_a: nonlinear least-squares fit of eq. 21 to A/(2B) measured with
  the stiffness tensor (eq. 24); A0 from the prepared state.

Uncertainties: when both ensembles have at least two realizations, every
standard error is the standard deviation of the estimates over a bootstrap
over realizations (realizations resampled with replacement, each ensemble on
its own, the whole identification repeated on the resampled mean curves); like
any bootstrap of a mean it is biased low by about sqrt((R-1)/R).  Otherwise
every standard error comes from the covariance of the fits of the mean curves
(linear least squares, ``scipy.optimize.curve_fit``, propagated to derived
parameters); those treat the points of a curve as independent and so are a
lower bound when the noise is correlated along the curve, as it is in DEM.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Literal, Optional, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator
from scipy.optimize import OptimizeWarning, curve_fit

from .errors import BiaxdemError
from .model import ModelParameters, anisotropy_closed_form, integrate

__all__ = [
    "FitError",
    "FitOptions",
    "IsotropicData",
    "PureShearData",
    "ParameterEstimate",
    "FitResult",
    "identify",
    "predict",
    "prediction_error",
]

PARAMETER_NAMES = ("B", "G", "s_max", "A_max", "beta_a", "A0")

# in the "model" shear method G depends on s_max only through S in the initial
# window and s_max on G only through sigma_dev'/(2G) on the plateau, so the
# fixed-point iteration contracts fast; the cap only guards against bad data
_MAX_SHEAR_ITERATIONS = 200
_SHEAR_RTOL = 1e-13


class FitError(BiaxdemError, ValueError):
    """The curves cannot be fitted; the message says what to change."""


class FitOptions(BaseModel):
    """Choices of the identification, with the defaults used in the project.

    Windows are taken on the monotonic loading part of each curve: the points
    from the first one up to the largest eps_v (isotropic) or gamma (pure
    shear).  Strains in the shear windows are measured from the first point,
    gamma - gamma[0].
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    iso_window: tuple[float, float] = Field(
        (0.0, 1.0),
        description="fractions (lo, hi) of the eps_v range of the loading part used for the linear fit "
                    "sigma_v = c + 2B eps_v; default the whole loading curve, as the paper fits one line",
    )
    shear_initial_window: float = Field(
        0.005, gt=0,
        description="upper bound of gamma - gamma[0] [-] for the initial slope 2G; 0.005 keeps a few tens "
                    "of points of a default DEM record (200 points, half-cosine to 0.1) in the window",
    )
    plateau_window: float = Field(
        0.3, gt=0, le=1,
        description="fraction of the gamma range at its end taken as the saturated regime (s_max); last 30%",
    )
    plateau_tolerance: float = Field(
        0.05, gt=0,
        description="largest relative growth of s = sigma_dev/sigma_v across the plateau window (from a "
                    "linear trend) accepted as saturated; beyond it the fit fails asking for more strain. "
                    "A decrease (softening after a peak of s) counts as saturated",
    )
    shear_method: Literal["model", "paper"] = Field(
        "model",
        description="'model': G and s_max from the integrated form of the model's shear law "
                    "(exact for model curves, uses S inside the windows); 'paper': straight line over "
                    "the initial window and plain plateau mean of s",
    )
    anisotropy_window: tuple[float, float] = Field(
        (0.0, 1.0),
        description="fractions (lo, hi) of the gamma range used for the eq. 21 fit of A/(2B); default all",
    )
    a0_mode: Literal["prepared", "free"] = Field(
        "prepared",
        description="'prepared': a0 = A0/(2B) is the mean A/(2B) at the first point (the prepared state) "
                    "and is held fixed in the eq. 21 fit; 'free': a0 is a third fit parameter",
    )
    anisotropy_min_saturation: float = Field(
        3.0, ge=0,
        description="smallest beta_a times the fitted gamma range accepted: 3 means A/(2B) came within "
                    "exp(-3) = 5% of its saturation, else A_max and beta_a are not separable; 0 disables",
    )
    B_source: Literal["fit", "tensor"] = Field(
        "fit",
        description="B converting A/(2B) to A: 'fit' (the identified B) or 'tensor' (mean B_c of the "
                    "stiffness tensor over the anisotropy window of the pure shear, eq. 15)",
    )
    n_bootstrap: int = Field(200, ge=2, le=100_000, description="bootstrap resamples over realizations")
    seed: int = Field(0, ge=0, description="seed of the bootstrap resampling")
    min_window_points: int = Field(5, ge=3, description="fewest points accepted in any fit window")

    @model_validator(mode="after")
    def _windows(self):
        for name in ("iso_window", "anisotropy_window"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo < hi <= 1.0:
                raise ValueError(f"{name} must satisfy 0 <= lo < hi <= 1, got ({lo}, {hi})")
        return self


def _curves(name: str, values, m: int, required: bool = True) -> Optional[np.ndarray]:
    if values is None:
        if required:
            raise FitError(f"{name} is required")
        return None
    arr = np.array(values, dtype=float)
    if arr.ndim == 1:
        arr = arr[np.newaxis, :]
    if arr.ndim != 2 or arr.shape[1] != m or arr.shape[0] < 1:
        raise FitError(f"{name} must have shape (R, {m}) (R realizations on the strain grid), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        r, k = np.argwhere(~np.isfinite(arr))[0]
        raise FitError(f"{name} must be finite; realization {r}, point {k} is {arr[r, k]}")
    arr.setflags(write=False)
    return arr


def _grid(name: str, values) -> np.ndarray:
    arr = np.array(values, dtype=float)
    if arr.ndim != 1 or arr.size < 2:
        raise FitError(f"{name} must be a one-dimensional grid of at least 2 points, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise FitError(f"{name} must be finite; {name}[{int(np.flatnonzero(~np.isfinite(arr))[0])}] is not")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class IsotropicData:
    """Ensemble of isotropic compression curves on a common strain grid.

    Attributes
    ----------
    eps_v : ndarray, shape (m,), float64 [-]
        Volumetric strain (compression positive) at the recorded points.
    sigma_v : ndarray, shape (R, m), float64 [N/m]
        sigma_v of each realization (a 1-D array is taken as R = 1).
    sigma_dev : ndarray, shape (R, m), float64 [N/m], optional
        sigma_dev of each realization (not used by the identification; kept for
        comparisons).
    """

    eps_v: np.ndarray
    sigma_v: np.ndarray
    sigma_dev: Optional[np.ndarray] = None

    def __post_init__(self):
        eps_v = _grid("IsotropicData.eps_v", self.eps_v)
        object.__setattr__(self, "eps_v", eps_v)
        object.__setattr__(self, "sigma_v", _curves("IsotropicData.sigma_v", self.sigma_v, eps_v.size))
        object.__setattr__(self, "sigma_dev",
                           _curves("IsotropicData.sigma_dev", self.sigma_dev, eps_v.size, required=False))
        if self.sigma_dev is not None and self.sigma_dev.shape != self.sigma_v.shape:
            raise FitError(f"IsotropicData.sigma_dev has shape {self.sigma_dev.shape}, "
                           f"sigma_v has {self.sigma_v.shape}")

    @property
    def n_realizations(self) -> int:
        """Number of realizations R."""
        return self.sigma_v.shape[0]


@dataclass(frozen=True, eq=False)
class PureShearData:
    """Ensemble of pure shear curves (eps_v = 0) on a common strain grid.

    Attributes
    ----------
    gamma : ndarray, shape (m,), float64 [-]
        Shear strain (compression of x positive) at the recorded points.
    sigma_v, sigma_dev : ndarray, shape (R, m), float64 [N/m]
        Stresses of each realization (1-D arrays are taken as R = 1).
    A_over_2B : ndarray, shape (R, m), float64 [-]
        Anisotropy ratio A/(2B) from the stiffness tensor (eq. 24).
    B_c : ndarray, shape (R, m), float64 [N/m], optional
        Bulk modulus from the stiffness tensor (eq. 15); needed only with
        ``FitOptions.B_source = "tensor"``.
    """

    gamma: np.ndarray
    sigma_v: np.ndarray
    sigma_dev: np.ndarray
    A_over_2B: np.ndarray
    B_c: Optional[np.ndarray] = None

    def __post_init__(self):
        gamma = _grid("PureShearData.gamma", self.gamma)
        object.__setattr__(self, "gamma", gamma)
        shapes = set()
        for name in ("sigma_v", "sigma_dev", "A_over_2B", "B_c"):
            arr = _curves(f"PureShearData.{name}", getattr(self, name), gamma.size, required=name != "B_c")
            object.__setattr__(self, name, arr)
            if arr is not None:
                shapes.add(arr.shape)
        if len(shapes) != 1:
            raise FitError(f"PureShearData curves must all have the same number of realizations, got {sorted(shapes)}")

    @property
    def n_realizations(self) -> int:
        """Number of realizations R."""
        return self.sigma_v.shape[0]


class ParameterEstimate(BaseModel):
    """One identified parameter with its uncertainty and the quality of its fit."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    value: float = Field(..., description="estimate, in the parameter's unit (B, G, A_max, A0 [N/m]; s_max, beta_a [-])")
    stderr: float = Field(..., description="standard error, same unit; NaN when not available")
    quality: float = Field(..., description="fit quality, see quality_measure")
    quality_measure: Literal["r2", "plateau_rel_rms"] = Field(
        ...,
        description="'r2': coefficient of determination of the fit that gave the value (1 is perfect); "
                    "'plateau_rel_rms': RMS of s/mean(s) - 1 over the plateau window (0 is perfectly flat)",
    )


class FitResult(BaseModel):
    """Identified model parameters, the options used and diagnostics."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    B: ParameterEstimate
    G: ParameterEstimate
    s_max: ParameterEstimate
    A_max: ParameterEstimate
    beta_a: ParameterEstimate
    A0: ParameterEstimate
    options: FitOptions
    uncertainty: Literal["covariance", "bootstrap"] = Field(..., description="where the standard errors come from")
    n_realizations_isotropic: int = Field(..., ge=1)
    n_realizations_shear: int = Field(..., ge=1)
    bootstrap_failures: int = Field(0, ge=0, description="bootstrap resamples that could not be fitted (skipped)")
    a_max: float = Field(..., description="fitted A_max/(2B) of eq. 21 [-]")
    a0: float = Field(..., description="A0/(2B) used in eq. 21 [-]")
    B_anisotropy: float = Field(..., description="B used to convert A/(2B) to A [N/m] (see FitOptions.B_source)")

    def to_dict(self) -> dict:
        """Plain, JSON-safe dictionary (NaN and infinities become None).

        ``{"parameters": {name: {"value", "stderr", "quality", "quality_measure"}},
        "options": {...}, "diagnostics": {...}}`` with names B, G, s_max, A_max,
        beta_a, A0.
        """
        parameters = {name: {key: _json_float(val) if isinstance(val, float) else val
                             for key, val in getattr(self, name).model_dump().items()}
                      for name in PARAMETER_NAMES}
        diagnostics = {
            "uncertainty": self.uncertainty,
            "n_realizations_isotropic": self.n_realizations_isotropic,
            "n_realizations_shear": self.n_realizations_shear,
            "bootstrap_failures": self.bootstrap_failures,
            "a_max": _json_float(self.a_max),
            "a0": _json_float(self.a0),
            "B_anisotropy": _json_float(self.B_anisotropy),
        }
        return {"parameters": parameters, "options": self.options.model_dump(mode="json"),
                "diagnostics": diagnostics}

    def model_parameters(self) -> ModelParameters:
        """The identified parameters as a ``ModelParameters`` (anisotropy rate factor 1, as in eq. 21)."""
        return ModelParameters(B=self.B.value, G=self.G.value, s_max=self.s_max.value,
                               A_max=self.A_max.value, beta_a=self.beta_a.value, A0=self.A0.value)


def _json_float(x: float) -> Optional[float]:
    return float(x) if math.isfinite(x) else None


# ----------------------------------------------------------------------------- fits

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


def _fit_B(eps_v: np.ndarray, sigma_v: np.ndarray, options: FitOptions):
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
    return 0.5 * line.slope, 0.5 * line.slope_stderr, line.r2


def _fit_shear(gamma: np.ndarray, sigma_v: np.ndarray, sigma_dev: np.ndarray, options: FitOptions):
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

    ``"paper"`` method: a straight line over the initial window (slope 2G) and
    the plain plateau mean of s (s_max), as in the paper.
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

    if options.shear_method == "paper":
        line = _fit_line(g[initial], sd[initial])
        if not line.slope > 0.0:
            raise FitError(f"pure shear: non-positive initial slope 2G = {line.slope:.6g} N/m; "
                           "widen shear_initial_window or check the sign convention")
        n_plateau = plateau.size
        s_err = float(np.std(s[plateau], ddof=1)) / math.sqrt(n_plateau)
        return (0.5 * line.slope, 0.5 * line.slope_stderr, line.r2), (s_plateau, s_err, plateau_quality)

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
    return (G, G_err, line_G.r2), (s_max, s_err, plateau_quality)


def _fit_anisotropy(gamma: np.ndarray, a_curve: np.ndarray, options: FitOptions):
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
    return {
        "a_max": float(popt[0]), "a_max_err": float(stderr[0]),
        "beta_a": float(popt[1]), "beta_a_err": float(stderr[1]),
        "a0": a0, "a0_err": a0_err, "r2": _r2(a_w, residual), "window": idx,
    }


def _estimate(iso_eps_v, iso_sigma_v, shear_gamma, shear_sv, shear_sd, shear_a, shear_Bc, options):
    """Point estimates from mean curves; stderr entries from the fit covariances."""
    B, B_err, B_r2 = _fit_B(iso_eps_v, iso_sigma_v, options)
    (G, G_err, G_r2), (s_max, s_err, s_quality) = _fit_shear(shear_gamma, shear_sv, shear_sd, options)
    aniso = _fit_anisotropy(shear_gamma, shear_a, options)
    if options.B_source == "tensor":
        if shear_Bc is None:
            raise FitError("FitOptions.B_source = 'tensor' needs PureShearData.B_c (the tensor bulk modulus)")
        B_a, B_a_err = float(shear_Bc[aniso["window"]].mean()), 0.0
        if not B_a > 0.0:
            raise FitError(f"the mean tensor bulk modulus B_c = {B_a:.6g} N/m is not positive")
    else:
        B_a, B_a_err = B, B_err
    A_max = 2.0 * B_a * aniso["a_max"]
    A0 = 2.0 * B_a * aniso["a0"]
    return {
        "B": (B, B_err, B_r2, "r2"),
        "G": (G, G_err, G_r2, "r2"),
        "s_max": (s_max, s_err, s_quality, "plateau_rel_rms"),
        "A_max": (A_max, 2.0 * math.hypot(B_a * aniso["a_max_err"], aniso["a_max"] * B_a_err),
                  aniso["r2"], "r2"),
        "beta_a": (aniso["beta_a"], aniso["beta_a_err"], aniso["r2"], "r2"),
        "A0": (A0, 2.0 * math.hypot(B_a * aniso["a0_err"], aniso["a0"] * B_a_err), aniso["r2"], "r2"),
        "_a_max": aniso["a_max"], "_a0": aniso["a0"], "_B_a": B_a, "_window": aniso["window"],
    }


def identify(iso: IsotropicData, shear: PureShearData, options: FitOptions = FitOptions()) -> FitResult:
    """Identify B, G, s_max, A_max, beta_a and A0 (METHOD.md section 7).

    Parameters
    ----------
    iso : IsotropicData
        Isotropic compression ensemble (eps_v grid, sigma_v of R realizations).
    shear : PureShearData
        Pure shear ensemble (gamma grid, sigma_v, sigma_dev, A/(2B) and
        optionally B_c of R realizations).
    options : FitOptions
        Windows, methods and bootstrap settings.

    Returns
    -------
    FitResult
        Each parameter with value, standard error and fit quality.  Values come
        from the realization-mean curves; standard errors from a bootstrap over
        realizations when both ensembles have R >= 2 (``options.n_bootstrap``
        resamples, seed ``options.seed``; resamples that fail to fit are
        skipped and counted), otherwise from the fit covariances of the mean
        curves (module docstring).

    Raises
    ------
    FitError
        The curves cannot be fitted: too few points in a window, non-finite
        data, a non-positive slope, no saturation in pure shear, eq. 21 not
        converging, or more than half of the bootstrap resamples failing.
    """
    if not isinstance(iso, IsotropicData):
        raise FitError(f"iso must be an IsotropicData, got {type(iso).__name__}")
    if not isinstance(shear, PureShearData):
        raise FitError(f"shear must be a PureShearData, got {type(shear).__name__}")

    def estimate(iso_rows, shear_rows):
        return _estimate(
            iso.eps_v, iso.sigma_v[iso_rows].mean(axis=0), shear.gamma,
            shear.sigma_v[shear_rows].mean(axis=0), shear.sigma_dev[shear_rows].mean(axis=0),
            shear.A_over_2B[shear_rows].mean(axis=0),
            None if shear.B_c is None else shear.B_c[shear_rows].mean(axis=0), options)

    R_iso, R_shear = iso.n_realizations, shear.n_realizations
    point = estimate(np.arange(R_iso), np.arange(R_shear))
    stderr = {name: point[name][1] for name in PARAMETER_NAMES}

    if options.B_source == "tensor" and R_shear >= 2:
        # spread of the per-realization window means; the covariance path has no
        # other handle on the scatter of the tensor bulk modulus
        B_a_err = float(np.std(shear.B_c[:, point["_window"]].mean(axis=1), ddof=1)) / math.sqrt(R_shear)
        for name, ratio in (("A_max", "_a_max"), ("A0", "_a0")):
            stderr[name] = math.hypot(stderr[name], 2.0 * point[ratio] * B_a_err)

    uncertainty = "covariance"
    failures = 0
    if R_iso >= 2 and R_shear >= 2:
        uncertainty = "bootstrap"
        rng = np.random.default_rng(options.seed)
        samples = []
        for _ in range(options.n_bootstrap):
            iso_rows = rng.integers(0, R_iso, R_iso)
            shear_rows = rng.integers(0, R_shear, R_shear)
            try:
                sample = estimate(iso_rows, shear_rows)
            except FitError:
                failures += 1
                continue
            samples.append([sample[name][0] for name in PARAMETER_NAMES])
        if len(samples) < max(2, options.n_bootstrap // 2):
            raise FitError(f"bootstrap: {failures} of {options.n_bootstrap} resamples over realizations could "
                           "not be fitted; the ensemble is too noisy for the windows: add realizations, or "
                           "widen the windows")
        spread = np.std(np.asarray(samples), axis=0, ddof=1)
        stderr = dict(zip(PARAMETER_NAMES, (float(x) for x in spread)))

    estimates = {
        name: ParameterEstimate(value=point[name][0], stderr=stderr[name], quality=point[name][2],
                                quality_measure=point[name][3])
        for name in PARAMETER_NAMES
    }
    return FitResult(**estimates, options=options, uncertainty=uncertainty,
                     n_realizations_isotropic=R_iso, n_realizations_shear=R_shear,
                     bootstrap_failures=failures, a_max=point["_a_max"], a0=point["_a0"],
                     B_anisotropy=point["_B_a"])


def predict(model: Union[FitResult, ModelParameters], gamma, eps_v, sigma_v0: float, sigma_dev0: float,
            substeps: int = 4) -> dict[str, np.ndarray]:
    """Integrate the identified model along a simulated strain path.

    Parameters
    ----------
    model : FitResult or ModelParameters
        Identified parameters.
    gamma, eps_v : array_like, shape (m,), float64 [-]
        The simulated path (pure shear: eps_v = 0).
    sigma_v0, sigma_dev0 : float [N/m]
        Stresses at the first point, usually the simulated mean there.
    substeps : int
        Sub-increments per recorded increment (``solver.model.integrate``).

    Returns
    -------
    dict of ndarray, each shape (m,)
        ``sigma_v``, ``sigma_dev``, ``A`` [N/m] and ``S`` [-].
    """
    params = model.model_parameters() if isinstance(model, FitResult) else model
    if not isinstance(params, ModelParameters):
        raise ValueError(f"model must be a FitResult or ModelParameters, got {type(model).__name__}")
    return integrate(params, eps_v, gamma, sigma_v0, sigma_dev0, substeps=substeps)


def prediction_error(pred: dict, sim_mean_sigma_v, sim_mean_sigma_dev,
                     stress_scale: Optional[float] = None) -> dict[str, float]:
    """RMS differences between model and simulation, relative to a stress scale.

    err_x = sqrt(mean((x_model - x_sim)^2)) / stress_scale for x = sigma_v,
    sigma_dev (the paper's final comparison, METHOD.md section 7).

    Parameters
    ----------
    pred : dict
        Output of ``predict`` (needs ``sigma_v`` and ``sigma_dev``).
    sim_mean_sigma_v, sim_mean_sigma_dev : array_like, shape (m,), float64 [N/m]
        Ensemble-mean simulated stresses on the same points.
    stress_scale : float [N/m], optional
        Normalising stress, > 0; default the mean of ``sim_mean_sigma_v``.

    Returns
    -------
    dict
        ``sigma_v`` and ``sigma_dev`` (relative RMS errors [-]) and the
        ``stress_scale`` used [N/m].
    """
    errors = {}
    sim = {"sigma_v": np.asarray(sim_mean_sigma_v, dtype=float),
           "sigma_dev": np.asarray(sim_mean_sigma_dev, dtype=float)}
    for name, values in sim.items():
        model_values = np.asarray(pred[name], dtype=float)
        if values.shape != model_values.shape:
            raise ValueError(f"sim_mean_{name} has shape {values.shape}, the prediction {model_values.shape}")
        if not np.all(np.isfinite(values)):
            raise ValueError(f"sim_mean_{name} must be finite")
    scale = float(np.mean(sim["sigma_v"])) if stress_scale is None else float(stress_scale)
    if not (math.isfinite(scale) and scale > 0.0):
        raise ValueError(f"stress_scale must be finite and > 0 [N/m], got {scale}")
    for name, values in sim.items():
        errors[name] = float(np.sqrt(np.mean((np.asarray(pred[name]) - values) ** 2))) / scale
    errors["stress_scale"] = scale
    return errors
