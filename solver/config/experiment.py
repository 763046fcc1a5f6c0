"""The experiment: the identification's choices (``FitOptions``), the
ensemble experiment with its validation paths (``ExperimentConfig``), and the
paper's experiment at full size or quick (``experiment_config``, ``QUICK``)."""
from __future__ import annotations

import math
from typing import Literal, Optional, Sequence

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..errors import ConfigError
from .material import Material, Numerics, PrepareConfig, _Frozen, check_p0
from .model import CALIBRATABLE, VariantName
from .paths import ValidationPath
from .strain import STRAIN_NAMES, TEST_NAMES, TestConfig

__all__ = ["FitOptions", "ExperimentConfig", "DEFAULT_SNAPSHOTS", "QUICK", "QUICK_WALL_SECONDS",
           "experiment_config"]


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
        description="upper bound of gamma - gamma[0] [-] for the initial slope 2G: the largest window tried "
                    "by 'initial_slope' (halved until halving changes 2G by less than G_window_rtol), the "
                    "fixed window of 'model' and 'paper'",
    )
    G_window_rtol: float = Field(
        0.02, gt=0, le=1,
        description="'initial_slope': largest relative change of 2G on halving the initial window accepted",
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
    shear_method: Literal["initial_slope", "model", "paper"] = Field(
        "initial_slope",
        description="'initial_slope' (the paper's definition): 2G the initial slope of sigma_dev against gamma "
                    "in the largest window whose halving changes it by less than G_window_rtol, s_max the "
                    "plateau mean of s; 'model': G and s_max from the integrated form of the model's shear "
                    "law (exact for model curves, uses S inside the windows); 'paper': straight line over "
                    "the fixed initial window and plain plateau mean of s",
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
    model: VariantName = Field(
        "paper",
        description="the model variant whose predictions fill 'model', 'prediction_error' and the validation "
                    "paths' model (solver.model); every variant is identified and ranked regardless",
    )
    calibrate_on: tuple[str, ...] = Field(
        ("isotropic", "pure_shear"),
        min_length=1, max_length=22,
        description="curve sets (identification tests and/or validation path names) on which each variant's "
                    "calibrated parameters are fitted by least squares of its integrated prediction; errors on "
                    "these sets are reported as 'calibrated', on all others as 'predicted'",
    )
    calibrate_parameters: tuple[Literal[CALIBRATABLE], ...] = Field(
        (),
        description="shared parameters refitted by that least squares for every variant, besides each "
                    "variant's own (dilatancy: D, gamma_cs), which are always fitted; empty: the shared "
                    "parameters keep "
                    "the identification recipe's values (B from isotropic compression, G and s_max from pure "
                    "shear, A_max and beta_a from eq. 21)",
    )
    calibrate_curves: tuple[Literal["sigma_v", "sigma_dev", "eps_v"], ...] = Field(
        ("sigma_v",),
        min_length=1,
        description="curves whose residuals enter that least squares (each relative to its curve set's stress "
                    "scale, eps_v to its simulated change); eps_v counts only on stress-controlled paths",
    )

    @model_validator(mode="after")
    def _windows(self):
        for name in ("iso_window", "anisotropy_window"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo < hi <= 1.0:
                raise ValueError(f"{name} must satisfy 0 <= lo < hi <= 1, got ({lo}, {hi})")
        for name in ("calibrate_on", "calibrate_parameters", "calibrate_curves"):
            values = getattr(self, name)
            if len(set(values)) != len(values):
                raise ValueError(f"{name} must not repeat a name, got {list(values)}")
        return self


#: Snapshots of realization 0 in the default experiment (module docstring:
#: about 0.3 MB each for 1000 disks, 5 MB for the 16).
DEFAULT_SNAPSHOTS = {"isotropic": 5, "pure_shear": 11}

class ExperimentConfig(_Frozen):
    """An ensemble experiment: packings, element tests and (optionally) the
    identification of the constitutive model (docs/physics.md sections 4, 8).

    Realization r prepares packing r (seed derived from ``seed``, see the
    module docstring) and runs the isotropic test on it if
    r < ``iso_realizations`` and the pure shear if r < ``shear_realizations``.
    ``kind`` selects which tests run: one of them, or both followed by the
    identification and the model prediction.
    """

    kind: Literal["isotropic", "pure_shear", "identification"] = Field(
        "identification",
        description="'isotropic' or 'pure_shear': that ensemble only; 'identification': both ensembles, "
                    "then the parameter identification and the model prediction",
    )
    n_particles: int = Field(1000, ge=2, le=20_000, description="number of disks N per realization")
    iso_realizations: int = Field(
        10, ge=1, le=1000,
        description="realizations of the isotropic compression (the paper: 10); ignored for kind='pure_shear'",
    )
    shear_realizations: int = Field(
        100, ge=1, le=1000,
        description="realizations of the pure shear (the paper: 100); ignored for kind='isotropic'",
    )
    seed: int = Field(
        0, ge=0, le=2**63 - 1,
        description="root seed; realization r uses a seed spawned from it (numpy SeedSequence)",
    )
    p0: float = Field(100.0, gt=0, le=1e9, description="preparation pressure p0 [N/m]")
    material: Material = Field(default_factory=Material, description="particles and contact law (Table 1)")
    numerics: Numerics = Field(default_factory=Numerics, description="time step and neighbour search")
    prepare_mu: Optional[float] = Field(
        None, ge=0, le=10.0,
        description="friction coefficient of the preparation only [-]; default material.mu. 0 prepares "
                    "frictionless (denser) packings that the tests then shear with material.mu",
    )
    isotropic: TestConfig = Field(
        default_factory=lambda: TestConfig(test="isotropic", snapshots=DEFAULT_SNAPSHOTS["isotropic"]),
        description="the isotropic compression test (test must be 'isotropic'); default eps_v to 0.01 in 1 s, "
                    "5 snapshots of realization 0",
    )
    pure_shear: TestConfig = Field(
        default_factory=lambda: TestConfig(test="pure_shear", snapshots=DEFAULT_SNAPSHOTS["pure_shear"]),
        description="the pure shear test (test must be 'pure_shear'); default gamma to 0.1 in 5 s, "
                    "11 snapshots of realization 0",
    )
    fit: FitOptions = Field(default_factory=FitOptions, description="identification windows and choices")
    validation: list[ValidationPath] = Field(
        default_factory=list, max_length=20,
        description="paths the identified model is validated on (kind 'identification' only); empty: none",
    )
    validation_realizations: int = Field(10, ge=1, le=1000, description="realizations of each validation path")
    validation_time_scale: float = Field(
        1.0, gt=0, le=100.0,
        description="factor on the default durations of built-in validation paths (0.5: twice the rate)",
    )

    @model_validator(mode="after")
    def _consistent(self):
        for name in TEST_NAMES:
            test = getattr(self, name)
            if test.test != name:
                raise ValueError(f"{name}.test must be {name!r}, got {test.test!r}")
        check_p0(self.p0, self.material)
        names = [path.name for path in self.validation]
        if len(set(names)) != len(names):
            raise ValueError(f"validation path names must be unique, got {names}")
        if set(names) & set(TEST_NAMES):
            raise ValueError("a validation path may not be named isotropic or pure_shear")
        if self.validation and self.kind != "identification":
            raise ValueError("validation paths need kind='identification' (the model must be identified first)")
        unknown = [name for name in self.fit.calibrate_on if name not in TEST_NAMES + tuple(names)]
        if unknown:
            raise ValueError(f"fit.calibrate_on: unknown curve set(s) {unknown}; allowed: "
                             f"{', '.join(TEST_NAMES + tuple(names))}")
        try:
            self.numerics.check(self.material)
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        return self

    @property
    def tests(self) -> tuple[str, ...]:
        """Names of the tests this experiment runs: the element tests, then
        the validation paths."""
        tests = TEST_NAMES if self.kind == "identification" else (self.kind,)
        return tests + tuple(path.name for path in self.validation)

    def test_config(self, name: str) -> "TestConfig":
        """The ``TestConfig`` of test or validation path ``name``."""
        if name in TEST_NAMES:
            return getattr(self, name)
        path = next(p for p in self.validation if p.name == name)
        return TestConfig(test="pure_shear", legs=path.resolved_legs(self.p0, self.validation_time_scale),
                          n_records=path.n_records)

    def strain_name(self, name: str) -> str:
        """The abscissa of test or validation path ``name``."""
        if name in TEST_NAMES:
            return STRAIN_NAMES[name]
        return next(p for p in self.validation if p.name == name).abscissa

    def realizations(self, test: str) -> int:
        """Number of realizations of ``test``."""
        if test == "isotropic":
            return self.iso_realizations
        if test == "pure_shear":
            return self.shear_realizations
        return self.validation_realizations

    @property
    def n_realizations(self) -> int:
        """Number of packings prepared: max over the tests run."""
        return max(self.realizations(name) for name in self.tests)

    @property
    def prepare_material(self) -> Material:
        """The material of the preparation: ``material`` with ``prepare_mu``."""
        if self.prepare_mu is None or self.prepare_mu == self.material.mu:
            return self.material
        return Material(**{**self.material.model_dump(), "mu": self.prepare_mu})

    def prepare_config(self, seed: int) -> PrepareConfig:
        """The preparation of one realization (friction ``prepare_mu``; the
        tests use ``material``)."""
        return PrepareConfig(n_particles=self.n_particles, seed=seed, p0=self.p0,
                             material=self.prepare_material, numerics=self.numerics)

    def stage_steps(self) -> dict[str, int]:
        """Time steps of each stage of one realization: the preparation at
        most (``PrepareConfig.max_time``/dt), then each test run (its legs
        rounded to whole steps, as the simulation schedules them)."""
        dt = self.numerics.time_step(self.material)
        steps = {"prepare": int(math.ceil(self.prepare_config(0).max_time / dt))}
        for name in self.tests:
            steps[name] = int(sum(self.test_config(name).steps(dt)))
        return steps


#: Wall time of ``biaxdem reproduce --quick`` [s], the one figure the CLI's
#: help and the docs quote: measured end to end on the project's 2-core
#: machine (AMD EPYC, 2 worker processes) while it was otherwise idle
#: (``time biaxdem reproduce --quick --out DIR``); a loaded machine takes longer.
QUICK_WALL_SECONDS = 18

#: The ``quick`` experiment, as the ``ExperimentConfig`` fields that differ
#: from the paper's (the defaults: 1000 disks, 10 + 100 realizations, 10 per
#: validation path): ``QUICK_WALL_SECONDS`` end to end on two cores.  500
#: disks, 2 + 8 realizations, each test at twice the default rate (isotropic
#: eps_v to 0.01 in 0.5 s, pure shear gamma to 0.1 in 2.5 s: peak inertial
#: number 3.2e-4, still quasi-static) and without snapshots, validation paths
#: at twice their default rate.  The default fit options apply.
QUICK = {
    "n_particles": 500,
    "iso_realizations": 2,
    "shear_realizations": 8,
    # snapshots 0: a partial test object keeps the defaults' other fields (5 + 11 snapshots)
    "isotropic": {"test": "isotropic", "duration": 0.5, "snapshots": 0},
    "pure_shear": {"test": "pure_shear", "duration": 2.5, "snapshots": 0},
    "validation_realizations": 2,
    "validation_time_scale": 0.5,
}


def experiment_config(quick: bool = False, validate: Sequence[str] = (), **fields) -> ExperimentConfig:
    """The paper's experiment (``kind="identification"``).

    Parameters
    ----------
    quick : bool
        start from ``QUICK`` instead of the paper's sizes (the defaults).
    validate : sequence of str
        built-in validation paths to run (``solver.config.VALIDATION_NAMES``).
    **fields
        any ``ExperimentConfig`` field (``n_particles``, ``iso_realizations``,
        ``material``, ``prepare_mu`` ...); None leaves the field to ``quick``
        or the default, and a value given wins over ``quick``'s.

    Raises
    ------
    ConfigError
        a value out of its range or a name that is not a field, named.
    """
    data = {"kind": "identification", **(QUICK if quick else {})}
    data.update({name: value for name, value in fields.items() if value is not None})
    if validate:
        data["validation"] = [ValidationPath(name=name) for name in validate]
    try:
        return ExperimentConfig(**data)
    except ValidationError as exc:
        raise ConfigError.from_validation(exc, "ExperimentConfig") from None
