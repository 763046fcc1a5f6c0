"""Parameter identification with uncertainties (docs/physics.md section 8).

One job: turn ensemble curves of an isotropic compression and a pure shear test
into the parameters of the constitutive model (``solver.model``), each with a
standard error and a fit quality, and compare the model with the simulation.

Identification (the paper's recipe; how each step is made exact for the
model's own curves is stated on the function that does it):

* B: slope 2B of sigma_v against eps_v in isotropic compression (linear).
* G: initial slope 2G S of sigma_dev against gamma in pure shear, S = 1 at the
  isotropic start.  By default (``shear_method="initial_slope"``, the paper's
  definition) a straight line over the largest initial window whose halving
  changes 2G by less than 2 %, with 2G of 2x and 4x that window reported (a
  straight line over gamma <= 0.005 underestimates 2G by ~20% at
  2G/(s_max sigma_v) = 100).  ``shear_method="model"`` takes the slope
  against int S d gamma instead of gamma, which removes the bias of the
  curvature inside any finite window.
* s_max: saturated sigma_dev/sigma_v in pure shear, the plateau mean; with
  ``shear_method="model"`` corrected for the growth of sigma_dev that a
  still-rising sigma_v (A != 0) drives, without which the plateau ratio is
  s_max/(1 + A_max s_max/(2G)).
* A_max, beta_a: nonlinear least-squares fit of eq. 21 to A/(2B) measured with
  the stiffness tensor (docs/physics.md, eqs. (24)-(25)); A0 from the prepared state (the tensor
  value), and beside it (``FitResult.A0_slope``) the paper's reading, the
  initial slope of sigma_v against gamma in pure shear.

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
from dataclasses import dataclass
from typing import Callable, Literal, Optional, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from .config import PARAMETER_NAMES, VARIANT_PARAMETERS, FitOptions
from .errors import Cancelled, FitError
from .fit_steps import estimate
from .model import ModelParameters, integrate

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
    G_window: float = Field(..., description="initial window of gamma - gamma[0] used for 2G [-]")
    G_window_converged: Optional[bool] = Field(
        None, description="'initial_slope': halving G_window changed 2G by less than G_window_rtol")
    G_windows: list[tuple[float, float]] = Field(
        default_factory=list, description="(window [-], 2G [N/m]) for the window used and for 2x and 4x it")
    A0_slope: float = Field(..., description="initial slope of sigma_v against gamma in pure shear [N/m]: A0 "
                                             "read the paper's way (d sigma_v = A d gamma); A0 itself is the "
                                             "prepared state's tensor value")
    A0_slope_stderr: float = Field(..., description="standard error of A0_slope from its line fit [N/m]")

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
            "G_window": _json_float(self.G_window),
            "G_window_converged": self.G_window_converged,
            "G_windows": [[_json_float(w), _json_float(two_G)] for w, two_G in self.G_windows],
            "A0_slope": _json_float(self.A0_slope),
            "A0_slope_stderr": _json_float(self.A0_slope_stderr),
        }
        return {"parameters": parameters, "options": self.options.model_dump(mode="json"),
                "diagnostics": diagnostics}

    def model_parameters(self, variant: str = "paper", **update) -> ModelParameters:
        """The identified parameters as the parameter model of ``variant``
        (``solver.config.model``; anisotropy rate factor 1, as in eq. 21);
        ``update`` overrides fields (a variant's own parameters, A0)."""
        fields = dict(B=self.B.value, G=self.G.value, s_max=self.s_max.value,
                      A_max=self.A_max.value, beta_a=self.beta_a.value, A0=self.A0.value)
        return VARIANT_PARAMETERS[variant](**{**fields, **update})


def _json_float(x: float) -> Optional[float]:
    return float(x) if math.isfinite(x) else None


# ----------------------------------------------------------------------------- identification

def identify(iso: IsotropicData, shear: PureShearData, options: FitOptions = FitOptions(),
             cancel: Optional[Callable[[], bool]] = None,
             on_resample: Optional[Callable] = None) -> FitResult:
    """Identify B, G, s_max, A_max, beta_a and A0 (docs/physics.md section 8).

    Parameters
    ----------
    iso : IsotropicData
        Isotropic compression ensemble (eps_v grid, sigma_v of R realizations).
    shear : PureShearData
        Pure shear ensemble (gamma grid, sigma_v, sigma_dev, A/(2B) and
        optionally B_c of R realizations).
    options : FitOptions
        Windows, methods and bootstrap settings.
    cancel : callable() -> bool, optional
        Polled before the point estimate and before each bootstrap resample;
        True raises ``solver.errors.Cancelled``.
    on_resample : callable(iso_rows, shear_rows, estimates), optional
        Called for each bootstrap resample that could be fitted, with the
        resampled realization rows and {name: value} of its parameters, so
        that the model variants' own parameters are bootstrapped on the same
        resamples (``solver.fit_variants``).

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
    Cancelled
        ``cancel()`` returned True.
    """
    def check_cancel(done: int) -> None:
        if cancel is not None and cancel():
            raise Cancelled(f"identification cancelled after {done} of {options.n_bootstrap} bootstrap resamples")

    if not isinstance(iso, IsotropicData):
        raise FitError(f"iso must be an IsotropicData, got {type(iso).__name__}")
    if not isinstance(shear, PureShearData):
        raise FitError(f"shear must be a PureShearData, got {type(shear).__name__}")

    def estimate_rows(iso_rows, shear_rows):
        return estimate(
            iso.eps_v, iso.sigma_v[iso_rows].mean(axis=0), shear.gamma,
            shear.sigma_v[shear_rows].mean(axis=0), shear.sigma_dev[shear_rows].mean(axis=0),
            shear.A_over_2B[shear_rows].mean(axis=0),
            None if shear.B_c is None else shear.B_c[shear_rows].mean(axis=0), options)

    R_iso, R_shear = iso.n_realizations, shear.n_realizations
    check_cancel(0)
    point = estimate_rows(np.arange(R_iso), np.arange(R_shear))
    stderr = {name: point.estimates[name].stderr for name in PARAMETER_NAMES}

    if options.B_source == "tensor" and R_shear >= 2:
        # spread of the per-realization window means; the covariance path has no
        # other handle on the scatter of the tensor bulk modulus
        B_a_err = float(np.std(shear.B_c[:, point.window].mean(axis=1), ddof=1)) / math.sqrt(R_shear)
        for name, ratio in (("A_max", point.a_max), ("A0", point.a0)):
            stderr[name] = math.hypot(stderr[name], 2.0 * ratio * B_a_err)

    uncertainty = "covariance"
    failures = 0
    if R_iso >= 2 and R_shear >= 2:
        uncertainty = "bootstrap"
        rng = np.random.default_rng(options.seed)
        samples = []
        for done in range(options.n_bootstrap):
            check_cancel(done)
            iso_rows = rng.integers(0, R_iso, R_iso)
            shear_rows = rng.integers(0, R_shear, R_shear)
            try:
                sample = estimate_rows(iso_rows, shear_rows)
            except FitError:
                failures += 1
                continue
            samples.append([sample.estimates[name].value for name in PARAMETER_NAMES])
            if on_resample is not None:
                on_resample(iso_rows, shear_rows, dict(zip(PARAMETER_NAMES, samples[-1])))
        if len(samples) < max(2, options.n_bootstrap // 2):
            raise FitError(f"bootstrap: {failures} of {options.n_bootstrap} resamples over realizations could "
                           "not be fitted; the ensemble is too noisy for the windows: add realizations, or "
                           "widen the windows")
        spread = np.std(np.asarray(samples), axis=0, ddof=1)
        stderr = dict(zip(PARAMETER_NAMES, (float(x) for x in spread)))

    estimates = {
        name: ParameterEstimate(value=est.value, stderr=stderr[name], quality=est.quality,
                                quality_measure=est.quality_measure)
        for name, est in point.estimates.items()
    }
    return FitResult(**estimates, options=options, uncertainty=uncertainty,
                     n_realizations_isotropic=R_iso, n_realizations_shear=R_shear,
                     bootstrap_failures=failures, a_max=point.a_max, a0=point.a0,
                     B_anisotropy=point.B_anisotropy, G_window=point.shear.window,
                     G_window_converged=point.shear.window_converged, G_windows=list(point.shear.G_windows),
                     A0_slope=point.shear.A0_slope.value, A0_slope_stderr=point.shear.A0_slope.stderr)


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
    sigma_dev (the paper's final comparison, docs/physics.md eq. (26)).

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
