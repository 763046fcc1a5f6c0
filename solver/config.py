"""The parameter models: units, bounds, defaults.

One source of truth for the Python API, the CLI, the REST schema and the page
defaults.  Every model is a frozen pydantic model with ``extra="forbid"``;
units are in the field descriptions; physical cross-checks (time step against
the contact time, overdamping, radius order) live in model validators.

Defaults are the paper's Table 1 (METHOD.md section 2).  Choices the paper
leaves open are documented on the field that makes them.
"""
from __future__ import annotations

import math
from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .errors import ConfigError

__all__ = [
    "Material",
    "Numerics",
    "PrepareConfig",
    "StrainLeg",
    "TestConfig",
    "FitOptions",
    "ValidationPath",
    "ExperimentConfig",
    "TEST_NAMES",
    "STRAIN_NAMES",
    "PARAMETER_NAMES",
    "PARAMETER_UNITS",
    "DEFAULT_SNAPSHOTS",
    "leg_steps",
    "contact_time",
    "default_time_step",
    "default_box_mass",
    "validate",
]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Material(_Frozen):
    """Particles and the normal contact law (METHOD.md sections 1-2, eq. 5)."""

    k: float = Field(1.0e4, gt=0, le=1e12, description="normal contact stiffness k [N/m]")
    gamma_p: float = Field(0.2938, ge=0, le=1e6, description="normal (inter-particle) contact damping gamma_p [N s/m]")
    gamma_b: float = Field(0.0294, ge=0, le=1e6, description="background damping gamma_b on the velocity relative to the affine flow [N s/m]")
    rho: float = Field(20.0, ge=1e-6, le=1e8, description="2D particle density [kg/m^2]; m_p = rho pi r_p^2")
    r_min: float = Field(3.7e-3, ge=1e-7, le=10.0, description="smallest radius [m] (uniform radius distribution)")
    r_max: float = Field(7.4e-3, ge=1e-7, le=10.0, description="largest radius [m] (uniform radius distribution)")
    clip_attractive: bool = Field(False, description="clip the total normal force at zero (eq. 5 lets the dashpot pull; off by default)")
    mu: float = Field(0.0, ge=0, le=10.0, description="Coulomb friction coefficient mu [-]: |f_t| <= mu f_n; 0 = frictionless disks (the paper)")
    k_t: Optional[float] = Field(
        None, gt=0, le=1e12,
        description="tangential contact stiffness k_t [N/m] (Cundall-Strack spring); default 2/7 k")
    gamma_t: Optional[float] = Field(
        None, ge=0, le=1e6,
        description="tangential contact damping gamma_t [N s/m] on the tangential relative velocity; default gamma_p/4 (Luding's ratio)")
    gamma_r: Optional[float] = Field(
        None, ge=0, le=1e6,
        description="rotational background damping gamma_r [N s/m]: torque -gamma_r r_p^2 omega_p; default gamma_b/2, "
                    "so that rotation relaxes at the translational rate gamma_b/m_p")

    @model_validator(mode="after")
    def _physics(self):
        if self.r_min > self.r_max:
            raise ValueError(f"material.r_min ({self.r_min} m) must be <= material.r_max ({self.r_max} m)")
        m_r = 0.5 * self.rho * math.pi * self.r_min**2  # > 0: rho and r_min have lower bounds
        if self.k / m_r <= (self.gamma_p / (2.0 * m_r)) ** 2:
            raise ValueError(
                "material.gamma_p: the smallest contact is overdamped "
                f"(gamma_p must be < 2 sqrt(k m_r) = {2.0 * math.sqrt(self.k * m_r):.4g} N s/m)"
            )
        return self

    @property
    def frictional(self) -> bool:
        """True when contacts carry tangential forces (mu > 0)."""
        return self.mu > 0.0

    @property
    def k_tangential(self) -> float:
        """k_t in force [N/m]: the field, or 2/7 k (the ratio of LAMMPS'
        examples and Luding's papers; for disks it puts the tangential
        contact frequency, sqrt(3 k_t/m_r), just below the normal one)."""
        return self.k_t if self.k_t is not None else 2.0 / 7.0 * self.k

    @property
    def gamma_tangential(self) -> float:
        """gamma_t in force [N s/m]: the field, or gamma_p/4."""
        return self.gamma_t if self.gamma_t is not None else 0.25 * self.gamma_p

    @property
    def gamma_rotational(self) -> float:
        """gamma_r in force [N s/m]: the field, or gamma_b/2 (with I = m r^2/2
        the rotational relaxation rate 2 gamma_r/m then equals gamma_b/m)."""
        return self.gamma_r if self.gamma_r is not None else 0.5 * self.gamma_b

    @property
    def m_min(self) -> float:
        """Mass of the smallest particle [kg]."""
        return self.rho * math.pi * self.r_min**2

    @property
    def d_mean(self) -> float:
        """Mean diameter of the radius distribution [m]."""
        return self.r_min + self.r_max


def contact_time(material: Material) -> float:
    """Half period t_c of the smallest pair [s] (eq. 6).

    t_c = pi / sqrt(k/m_r - (gamma_p/(2 m_r))^2), m_r = m_min/2.
    """
    m_r = 0.5 * material.m_min
    return math.pi / math.sqrt(material.k / m_r - (material.gamma_p / (2.0 * m_r)) ** 2)


def default_time_step(material: Material, divisor: float = 50.0) -> float:
    """dt = t_c / divisor [s]; the paper's eq. 6 uses divisor 50."""
    return contact_time(material) / divisor


def default_box_mass(total_particle_mass: float) -> float:
    """Default box mass m_L [kg]: 1e-3 of the total particle mass.

    The paper gives none.  With gamma_L = 10 N s/m the box then moves in the
    overdamped regime (gamma_L^2 > 4 m_L K_box with K_box ~ 2B ~ 1e4 N/m), so
    it settles at p0 without oscillating and without ramming the jammed
    packing; a heavy box (of the order of the particle mass) overshoots into
    overlaps of tens of percent.
    """
    return 1e-3 * total_particle_mass


class Numerics(_Frozen):
    """Integration and neighbour-search settings."""

    dt: Optional[float] = Field(None, ge=1e-12, description="time step [s]; default t_c/dt_divisor (eq. 6). Must be <= t_c/10")
    dt_divisor: float = Field(50.0, ge=10.0, le=1e6, description="t_c/dt when dt is not given (eq. 6: 50)")
    skin: float = Field(0.2, gt=0, le=2.0, description="Verlet-list skin as a fraction of the mean diameter (LAMMPS-style, 0.2)")
    max_overlap: float = Field(
        0.5, gt=0, le=1.0,
        description="blow-up threshold: largest overlap / mean radius of the pair, 2 delta/(r_i + r_j); the "
                    "equilibrium at p0/k = 0.1 (p0 = 1000 N/m with Table 1) holds overlaps up to 0.36",
    )
    chunk_steps: int = Field(5000, ge=1, le=10**8, description="steps per compiled call (GIL released for a whole chunk)")

    def time_step(self, material: Material) -> float:
        """The time step in force for this material [s]."""
        return self.dt if self.dt is not None else default_time_step(material, self.dt_divisor)

    def check(self, material: Material) -> None:
        """Cross-check against the material: dt within the stability margin
        (with friction also of the tangential oscillation of the smallest
        pair, angular frequency sqrt(3 k_t / m_r) for disks: the tangential
        effective mass of two disks with I = m r^2/2 is m_r/3)."""
        t_c = contact_time(material)
        if material.frictional:
            t_c = min(t_c, math.pi / math.sqrt(3.0 * material.k_tangential / (0.5 * material.m_min)))
        if self.time_step(material) > t_c / 10.0:
            raise ConfigError(
                f"numerics.dt = {self.time_step(material):.4g} s is above the stability limit: allowed range "
                f"(0, {t_c / 10.0:.4g}] s, i.e. at most t_c/10 with t_c = {t_c:.4g} s (eq. 6)"
            )


class PrepareConfig(_Frozen):
    """Preparation of an isotropic packing at pressure p0 (METHOD.md 3.1).

    A random, overlap-free gas at ``gas_packing_fraction`` is compressed by the
    stress-controlled box of eqs. 7-8, its rate |Ldot|/L capped at
    ``max_strain_rate`` (works from p0 = 1 to 1000 N/m, p0/k = 1e-4 to 0.1:
    measured for 1000 disks 1.4e6 steps, 34 s at p0 = 1 N/m, where the gas
    closes at p0/gamma_L = 0.1/s; 3-5e4 steps, about 1 s from 100 to
    1000 N/m), until (all three hold, checked every
    ``check_every`` steps after at least one box relaxation time):
    |sigma_xx - p0| and |sigma_yy - p0| <= pressure_rtol p0, and the kinetic
    energy <= kinetic_rtol times the elastic energy.  Since each axis is
    controlled separately, isotropy follows from the pressure tolerance:
    |sigma_xx - sigma_yy| <= 2 pressure_rtol p0.
    """

    n_particles: int = Field(1000, ge=2, le=200_000, description="number of disks N")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="seed of the radii, positions and velocities")
    p0: float = Field(100.0, gt=0, le=1e9, description="target pressure p0 [N/m]")
    gamma_L: float = Field(10.0, ge=0, le=1e9, description="box damping gamma_L [N s/m] (eqs. 7-8)")
    box_mass: Optional[float] = Field(
        None, gt=0, le=1e9,
        description="box mass m_L [kg]; default 1e-3 of the total particle mass (the paper gives none)",
    )
    max_strain_rate: float = Field(
        5.0, ge=0, le=1e6,
        description="largest compression rate |Ldot|/L of the box [1/s]; 0: uncapped.  Without a cap the gas "
                    "collapses at its terminal rate p0/gamma_L (100/s at p0 = 1000 N/m) faster than the "
                    "contacts push back; 5/s prepared every tried seed from p0 = 1 to 1000 N/m",
    )
    gas_packing_fraction: float = Field(0.3, gt=0.01, le=0.5, description="packing fraction of the initial random gas")
    initial_speed: float = Field(0.0, ge=0, le=100.0, description="rms speed of the initial gas velocities [m/s]")
    pressure_rtol: float = Field(1e-3, gt=0, le=0.5, description="tolerance on |sigma_aa - p0|/p0 for each axis")
    kinetic_rtol: float = Field(1e-6, gt=0, le=1.0, description="tolerance on kinetic energy / elastic energy")
    check_every: int = Field(500, ge=1, le=10**7, description="steps between convergence checks")
    max_time: float = Field(30.0, gt=0, le=1e4, description="simulated time [s] after which the preparation fails")
    material: Material = Field(default_factory=Material)
    numerics: Numerics = Field(default_factory=Numerics)

    def model_post_init(self, __context) -> None:
        self.numerics.check(self.material)


class StrainLeg(_Frozen):
    """One leg of a diagonal deformation path.

    Each axis is either strain-controlled (``d_eps_xx`` given: the logarithmic
    strain increment, compression positive, following the profile) or
    stress-controlled (``sigma_xx`` given: target stress [N/m] for the box
    dynamics of eqs. 7-8) or held fixed (neither given).
    """

    d_eps_xx: Optional[float] = Field(None, ge=-2.0, le=2.0, description="strain increment of the x axis (compression positive)")
    d_eps_yy: Optional[float] = Field(None, ge=-2.0, le=2.0, description="strain increment of the y axis (compression positive)")
    sigma_xx: Optional[float] = Field(None, ge=0, le=1e9, description="target sigma_xx for a stress-controlled x axis [N/m]")
    sigma_yy: Optional[float] = Field(None, ge=0, le=1e9, description="target sigma_yy for a stress-controlled y axis [N/m]")
    duration: float = Field(..., gt=0, le=1e5, description="duration T of the leg [s]")
    profile: Literal["half_cosine", "linear"] = Field("half_cosine", description="strain profile: eps_max (1 - cos(pi t/T))/2 or linear")

    @model_validator(mode="after")
    def _one_control_per_axis(self):
        for axis in ("xx", "yy"):
            if getattr(self, f"d_eps_{axis}") is not None and getattr(self, f"sigma_{axis}") is not None:
                raise ValueError(f"axis {axis}: give either d_eps_{axis} or sigma_{axis}, not both")
        return self


#: The element tests (METHOD.md 3.2) and the strain each is plotted and
#: fitted against (METHOD.md section 5).  ``TestName`` is their type.
TEST_NAMES = ("isotropic", "pure_shear")
TestName = Literal["isotropic", "pure_shear"]
STRAIN_NAMES = {"isotropic": "eps_v", "pure_shear": "gamma"}
StrainName = Literal["eps_v", "gamma"]

#: The identified parameters of the Magnanimo-Luding model and their SI units.
PARAMETER_NAMES = ("B", "G", "s_max", "A_max", "beta_a", "A0")
PARAMETER_UNITS = {"B": "N/m", "G": "N/m", "s_max": "1", "A_max": "N/m", "beta_a": "1", "A0": "N/m"}

#: Snapshot bound: a snapshot costs about 90 bytes per particle plus 95 per
#: contact as JSON at full precision (measured: ~0.3 MB for 1000 disks), so at
#: most 50 * 0.3 = 15 MB per 1000-disk realization.
MAX_SNAPSHOTS = 50

#: Quasi-static defaults.  Inertial number I = gamma_dot d_mean sqrt(rho/p):
#: with the peak rate of the half cosine, pi/2 * strain/T, the pure shear
#: default gives I = 1.6e-4 at p = 100 N/m and the isotropic one 8e-5.
DEFAULT_STRAIN = {"isotropic": 0.01, "pure_shear": 0.1}
DEFAULT_DURATION = {"isotropic": 1.0, "pure_shear": 5.0}


class ValidationPath(_Frozen):
    """A strain path on which the identified model is validated against the
    DEM (``solver.paths``): a built-in ``name`` with optional ``amplitude``,
    ``secondary_amplitude`` and ``duration``, or any ``legs`` under a name of
    your own.  Runs on the identification's packings (realization r on
    packing r)."""

    name: str = Field(..., pattern=r"^[a-z][a-z0-9_]{0,39}$",
                      description="built-in path (shear_reversal, cyclic_shear, biaxial, iso_after_shear, "
                                  "iso_unloading) or, with legs, a name of your own (lower case, digits, _)")
    amplitude: Optional[float] = Field(None, gt=0, le=0.5, description="strain amplitude a of a built-in path [-]")
    secondary_amplitude: Optional[float] = Field(
        None, gt=0, le=0.5, description="second amplitude b (iso_after_shear: the isotropic eps_v) [-]")
    duration: Optional[float] = Field(None, gt=0, le=1e5, description="total duration of a built-in path [s]")
    legs: Optional[list[StrainLeg]] = Field(None, min_length=1, max_length=1000,
                                            description="explicit strain path (a custom path)")
    n_records: int = Field(200, ge=2, le=100_000, description="recorded points over the whole path")

    @model_validator(mode="after")
    def _builtin_or_custom(self):
        from .paths import BUILTIN_PATHS

        if self.legs is None and self.name not in BUILTIN_PATHS:
            raise ValueError(f"validation path {self.name!r} is not built in ({', '.join(BUILTIN_PATHS)}); "
                             "give its legs for a custom path")
        if self.legs is not None and self.name in BUILTIN_PATHS:
            raise ValueError(f"{self.name!r} is a built-in path: give amplitude/duration, or legs under another name")
        if self.legs is not None and any(v is not None for v in (self.amplitude, self.secondary_amplitude,
                                                                 self.duration)):
            raise ValueError("amplitude, secondary_amplitude and duration apply to built-in paths only")
        return self

    def resolved_legs(self, p0: float, time_scale: float = 1.0) -> list[StrainLeg]:
        """The path as legs (``p0``: the held stress of ``biaxial`` [N/m];
        ``time_scale`` multiplies the default duration of a built-in path)."""
        from .paths import BUILTIN_PATHS, path_legs

        if self.legs is not None:
            return list(self.legs)
        a, b, duration = BUILTIN_PATHS[self.name][:3]
        return path_legs(self.name, self.amplitude or a, self.secondary_amplitude or b,
                         self.duration or duration * time_scale, p0)

    @property
    def abscissa(self) -> str:
        """The curve this path is plotted against (``solver.paths.path_abscissa``)."""
        from .paths import path_abscissa

        return path_abscissa(self.name, self.legs or [])


class TestConfig(_Frozen):
    """A strain-controlled element test from a prepared packing (METHOD.md 3.2).

    ``isotropic``: eps_xx = eps_yy = eps_v(t); ``pure_shear``: eps_xx = -eps_yy
    = gamma(t) (horizontal compression, gamma > 0, constant area).  ``legs``,
    when given, replace the single leg: any sequence of diagonal legs
    (loading, unloading, cycles, mixed control).
    """

    __test__ = False  # not a pytest class

    test: TestName = Field("pure_shear", description="element test")
    strain: Optional[float] = Field(
        None, ge=-1.0, le=1.0,
        description="target eps_v (isotropic) or gamma (pure shear); default 0.01 / 0.1",
    )
    duration: Optional[float] = Field(
        None, gt=0, le=1e5,
        description="time T to reach the target strain [s]; default 1 s / 5 s (quasi-static)",
    )
    legs: Optional[list[StrainLeg]] = Field(None, min_length=1, max_length=1000, description="explicit strain path (overrides test/strain/duration)")
    n_records: int = Field(200, ge=1, le=100_000, description="number of recorded points over the whole path (evenly spaced in time)")
    snapshots: int = Field(
        0, ge=0, le=MAX_SNAPSHOTS,
        description="number of packing snapshots (positions, radii, contacts and forces), evenly spaced over the records",
    )
    box_mass: Optional[float] = Field(
        None, gt=0, le=1e9,
        description="box mass m_L for stress-controlled axes [kg]; default 1e-3 of the total particle mass, "
                    "as in the preparation (a box of the order of the particle mass oscillates by several %)",
    )
    gamma_L: float = Field(10.0, ge=0, le=1e9, description="box damping for stress-controlled axes [N s/m]")

    def steps(self, dt: float) -> list[int]:
        """Steps of each leg at time step ``dt`` (``leg_steps``)."""
        return leg_steps(self.resolved_legs(), dt)

    def resolved_legs(self) -> list[StrainLeg]:
        """The strain path as legs."""
        if self.legs is not None:
            return list(self.legs)
        strain = self.strain if self.strain is not None else DEFAULT_STRAIN[self.test]
        duration = self.duration if self.duration is not None else DEFAULT_DURATION[self.test]
        if self.test == "isotropic":
            return [StrainLeg(d_eps_xx=strain, d_eps_yy=strain, duration=duration)]
        return [StrainLeg(d_eps_xx=strain, d_eps_yy=-strain, duration=duration)]


def leg_steps(legs: list[StrainLeg], dt: float) -> list[int]:
    """Whole steps of each leg at time step ``dt`` [s]: durations are rounded
    to whole steps, at least one (the schedule the simulation runs)."""
    return [max(1, int(round(leg.duration / dt))) for leg in legs]


def validate(model_cls, **fields):
    """Build ``model_cls(**fields)``; pydantic errors become a ConfigError
    whose message names each field, the value and the allowed range."""
    from pydantic import ValidationError

    try:
        return model_cls(**fields)
    except ValidationError as exc:
        raise ConfigError.from_validation(exc, model_cls.__name__) from None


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

    @model_validator(mode="after")
    def _windows(self):
        for name in ("iso_window", "anisotropy_window"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo < hi <= 1.0:
                raise ValueError(f"{name} must satisfy 0 <= lo < hi <= 1, got ({lo}, {hi})")
        return self


#: Snapshots of realization 0 in the default experiment (module docstring:
#: about 0.3 MB each for 1000 disks, 5 MB for the 16).
DEFAULT_SNAPSHOTS = {"isotropic": 5, "pure_shear": 11}

class ExperimentConfig(_Frozen):
    """An ensemble experiment: packings, element tests and (optionally) the
    identification of the constitutive model (METHOD.md sections 3, 7).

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
        names = [path.name for path in self.validation]
        if len(set(names)) != len(names):
            raise ValueError(f"validation path names must be unique, got {names}")
        if set(names) & set(TEST_NAMES):
            raise ValueError("a validation path may not be named isotropic or pure_shear")
        if self.validation and self.kind != "identification":
            raise ValueError("validation paths need kind='identification' (the model must be identified first)")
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
